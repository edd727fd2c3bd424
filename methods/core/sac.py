"""Soft actor-critic (Haarnoja et al. 2018) with twin critics, target networks and a fixed
or learned temperature. The update reads top to bottom: critic, actor, temperature, targets.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
import torch

from benchmark.floor.ranges import Range, check_ranges
from methods.core.nets import (
    Dense,
    SquashedGaussianActor,
    SquashedSample,
    Trace,
    TwinQ,
    backward,
    dense_layers,
    squash,
    squash_backward,
    traced,
)

LEARNER_VERSION = 2
"""The version of the SAC update's numbers, part of every learning run's identity from 2 on
(``ResolvedConfig.identity``): a run made by another version has another run id, so a
sweep does not take it for finished and ``rsbench reproduce`` says why it cannot replay it.
Bump it when a change alters a learner's numbers for an unchanged config.

1. autograd's gradients (runs made before issue 17);
2. the gradients written out (``nets.backward``): the same losses, equal to float rounding.
"""


@dataclass(frozen=True)
class AgentConfig:
    """The ``agent`` part of a learning method's config: a goal-conditioned SAC+HER learner's
    networks, optimisation, exploration and replay (at both levels of a two-level method)."""

    hidden: Annotated[int, Range(ge=1)] = 256
    """Units per hidden layer (paper: 512)."""
    layers: Annotated[int, Range(ge=1)] = 3
    """Hidden layers of actors and critics (paper: 3)."""
    activation: str = "relu"
    """Hidden activation: relu, tanh or elu (paper: tanh)."""
    lr: Annotated[float, Range(gt=0)] = 1e-3
    """Adam learning rate (paper: 1e-3)."""
    batch_size: Annotated[int, Range(ge=1)] = 256
    """Transitions per gradient step (paper: 1024)."""
    gamma: Annotated[float, Range(ge=0, lt=1)] = 0.98
    """Discount factor."""
    tau: Annotated[float, Range(gt=0, le=1)] = 0.05
    """Polyak rate of the target critics."""
    alpha: Annotated[float, Range(gt=0)] = 0.05
    """Entropy temperature (initial value when learned; paper: 0.05 fixed)."""
    future_p: Annotated[float, Range(ge=0, le=1)] = 0.8
    """HER: fraction of sampled transitions relabelled with a future achieved goal (k=4)."""
    random_eps: Annotated[float, Range(ge=0, le=1)] = 0.2
    """Probability of a uniformly random action while training (paper: 0.2)."""
    noise_eps: Annotated[float, Range(ge=0)] = 0.05
    """Std of Gaussian noise added to policy actions while training (paper: 0.05)."""
    update_ratio: Annotated[float, Range(gt=0)] = 1.0
    """Gradient steps per environment step."""
    buffer_episodes: Annotated[int, Range(ge=1)] = 5_000
    """Replay capacity in episodes."""
    warmup_episodes: Annotated[int, Range(ge=0)] = 2
    """Episodes of random actions before learning starts."""

    def __post_init__(self) -> None:
        if self.activation not in ("relu", "tanh", "elu"):
            raise ValueError(f"activation must be relu, tanh or elu, got '{self.activation}'")
        check_ranges(self)

    def sac_params(self, learn_alpha: bool = False,
                   target_clip: tuple[float, float] | None = None) -> SACParams:
        """Returns the settings of one SAC agent built from this config."""
        return SACParams(self, learn_alpha, target_clip)


@dataclass(frozen=True)
class SACParams:
    """One SAC agent's settings: a config's network and optimiser fields, plus the two
    choices a learner makes per agent."""

    agent: AgentConfig
    """Networks (hidden, layers, activation) and optimisation (lr, gamma, tau, alpha)."""
    learn_alpha: bool = False
    """Learn the temperature toward entropy -|A| (else it stays ``agent.alpha``)."""
    target_clip: tuple[float, float] | None = None
    """Bounds of the critic's targets (None: unclipped)."""


ActorTerm = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""An extra actor loss: (normalised inputs, sampled actions) -> scalar tensor."""


def explore(agent: SACAgent, x: np.ndarray, rng: np.random.Generator, random_eps: float,
            noise_eps: float, act_dim: int, warmup: bool = False) -> np.ndarray:
    """Returns a training action: uniform with probability ``random_eps`` (or while warming
    up), else a policy sample plus Gaussian noise of std ``noise_eps``, clipped to [-1, 1]."""
    if warmup or rng.random() < random_eps:
        return rng.uniform(-1.0, 1.0, act_dim).astype(np.float32)
    action = agent.act(x, False) + noise_eps * rng.standard_normal(act_dim)
    return np.clip(action, -1.0, 1.0).astype(np.float32)


def polyak_update(target: torch.nn.Module | list[torch.Tensor],
                  source: torch.nn.Module | list[torch.Tensor], tau: float) -> None:
    """target <- (1 - tau) * target + tau * source, in place, for two modules or two lists of
    their parameters (a learner keeps the lists, saving two module walks per update)."""
    targets: list[torch.Tensor] = (target if isinstance(target, list)
                                   else list(target.parameters()))
    sources: list[torch.Tensor] = (source if isinstance(source, list)
                                   else list(source.parameters()))
    with torch.no_grad():
        # One fused call over all tensors instead of two kernels per parameter.
        torch._foreach_lerp_(targets, sources, tau)


def _step(optimizer: torch.optim.Optimizer, params: list[torch.Tensor],
          grads: list[torch.Tensor]) -> None:
    """One optimiser step with the given gradients."""
    for p, g in zip(params, grads):
        p.grad = g
    optimizer.step()


def _term_and_gradient(term_of: ActorTerm, x: torch.Tensor,
                       action: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
    """Returns an extra actor loss on (x, action) and its gradient on the action, by autograd
    (the one place the update uses it: a method's term is any differentiable function)."""
    with torch.enable_grad():
        leaf = action.detach().requires_grad_(True)
        term = term_of(x, leaf)
        (gradient,) = torch.autograd.grad(term, leaf)
    return term.detach(), gradient


class SACAgent:
    """An actor, twin critics with their targets, and their optimisers.

    Args:
        in_dim: size of the (normalised) input vector, e.g. [observation, goal].
        act_dim: action size; actions live in [-1, 1].
        params: hyperparameters.
        device: torch device.
    """

    def __init__(self, in_dim: int, act_dim: int, params: SACParams,
                 device: torch.device | str = "cpu") -> None:
        self.params, self.device = params, torch.device(device)
        net = params.agent
        self.actor = SquashedGaussianActor(in_dim, act_dim, net.hidden, net.layers,
                                           net.activation).to(self.device)
        self.critic = TwinQ(in_dim + act_dim, net.hidden, net.layers,
                            net.activation).to(self.device)
        self.critic_target = copy.deepcopy(self.critic).requires_grad_(False)
        self.act_dim = act_dim
        # The parameters and layers, walked once (loading a state copies into these tensors).
        self._critic_params: list[torch.Tensor] = list(self.critic.parameters())
        self._target_params: list[torch.Tensor] = list(self.critic_target.parameters())
        self._actor_params: list[torch.Tensor] = list(self.actor.parameters())
        self._actor_layers = dense_layers(self.actor.body)
        self._critic_layers = dense_layers(self.critic)
        self._target_layers = dense_layers(self.critic_target)
        # fused Adam: one kernel per step for all parameters (the per-tensor loop was a
        # fifth of an update's time on a CPU).
        self.actor_opt = torch.optim.Adam(self.actor.parameters(), lr=net.lr, fused=True)
        self.critic_opt = torch.optim.Adam(self.critic.parameters(), lr=net.lr, fused=True)
        self.log_alpha = torch.tensor(float(np.log(net.alpha)), device=self.device,
                                      requires_grad=True)
        self.alpha_opt = torch.optim.Adam([self.log_alpha], lr=net.lr)
        self.target_entropy = -float(act_dim)

    @property
    def alpha(self) -> torch.Tensor:
        return self.log_alpha.detach().exp()

    @torch.no_grad()
    def act(self, x: np.ndarray, deterministic: bool) -> np.ndarray:
        """Returns actions for inputs (B, in_dim) or (in_dim,)."""
        t = torch.as_tensor(x, dtype=torch.float32, device=self.device)
        action, _ = self.actor(t, deterministic=deterministic, with_log_prob=False)
        return action.cpu().numpy()

    def update(self, x: np.ndarray, action: np.ndarray, reward: np.ndarray,
               next_x: np.ndarray, done: np.ndarray | None = None,
               bc: tuple[np.ndarray, np.ndarray] | None = None,
               bc_weight: float = 0.0,
               actor_term: ActorTerm | None = None) -> dict[str, float]:
        """One gradient step on a batch; returns the losses.

        The gradients are written out (``nets.traced`` and ``nets.backward``), not taken by
        autograd: the same losses and gradients to float rounding (a test checks them against
        autograd's), 1.2x faster at quick's sizes on a CPU (issue 17).

        Args:
            x, action, reward, next_x, done: the batch (inputs already normalised).
            bc: optional demonstration (inputs, actions) for a behaviour-cloning term on the
                actor (Nair et al. 2018), weighted by ``bc_weight``.
            actor_term: an extra actor loss on the batch's inputs and the actor's sampled
                actions; its value is returned as ``actor_term`` (autograd differentiates
                it, with respect to the actions only).
        """
        net, clip = self.params.agent, self.params.target_clip
        xt, a, next_xt, r = (torch.as_tensor(v, dtype=torch.float32, device=self.device)
                             for v in (x, action, next_x, reward))
        n = len(r)
        alpha = self.alpha  # the temperature of this step's targets and actor loss
        with torch.no_grad():
            # Critic: soft Bellman target from the target critics' minimum.
            _, next_pi = self._policy(next_xt)
            next_q = self._q(self._target_layers, next_xt, next_pi.action).out
            soft_q = next_q.squeeze(-1).min(0).values - alpha * next_pi.log_prob
            if done is not None:
                not_done = 1.0 - torch.as_tensor(done, dtype=torch.float32, device=self.device)
                target = r + net.gamma * not_done * soft_q
            else:  # gamma * 1.0 is gamma exactly: the same numbers, two kernels fewer
                target = r + net.gamma * soft_q
            if clip is not None:  # HER: returns of -1/0 rewards lie in [-1/(1-g), 0]
                target = target.clamp(*clip)
            q = self._q(self._critic_layers, xt, a)
            error = q.out - target.unsqueeze(-1)  # (2, B, 1)
            critic_loss = error.pow(2).mean(1).sum()  # both critics' mean squared errors
            grads, _ = backward(self._critic_layers, net.activation, q, error * (2.0 / n))
            _step(self.critic_opt, self._critic_params, grads)
            # Actor: maximise the critics' minimum plus entropy, through the stepped critics
            # (their own gradients are not taken here).
            pi, sample = self._policy(xt)
            pi_q = self._q(self._critic_layers, xt, sample.action)
            both = pi_q.out.squeeze(-1)
            min_q = both.min(0).values
            # The minimum's gradient goes to the critic that gave it (the first on a tie, as
            # torch.min picks); written as a product, not a scatter (a scatter from a tensor
            # is among the ops deterministic mode refuses on CUDA).
            first = both[0] <= both[1]
            d_q = torch.stack([first, ~first]).unsqueeze(-1) * (-1.0 / n)
            _, d_in = backward(self._critic_layers, net.activation, pi_q, d_q, weights=False,
                               input_grad=True)
            assert d_in is not None
            d_action = d_in[..., -self.act_dim:].sum(0)
            actor_loss = (alpha * sample.log_prob - min_q).mean()
            out: dict[str, float] = {}
            if actor_term is not None:
                term, d_term = _term_and_gradient(actor_term, xt, sample.action)
                actor_loss = actor_loss + term
                d_action = d_action + d_term
                out["actor_term"] = term.item()
            d_out = squash_backward(sample, d_action, (alpha / n).expand(n))
            grads, _ = backward(self._actor_layers, net.activation, pi, d_out)
            if bc is not None and bc_weight > 0:
                bc_loss, bc_grads = self._bc_gradients(bc, bc_weight)
                actor_loss = actor_loss + bc_loss
                grads = [g + h for g, h in zip(grads, bc_grads)]
            _step(self.actor_opt, self._actor_params, grads)
            out.update(critic_loss=critic_loss.item(), actor_loss=actor_loss.item())
            if self.params.learn_alpha:  # d/dlog_alpha of -(log_alpha * (logp + H)).mean()
                entropy_gap = (sample.log_prob + self.target_entropy).mean()
                self.log_alpha.grad = -entropy_gap.reshape(self.log_alpha.shape)
                self.alpha_opt.step()
                out["alpha"] = self.alpha.item()
            polyak_update(self._target_params, self._critic_params, net.tau)
        return out

    def _policy(self, x: torch.Tensor) -> tuple[Trace, SquashedSample]:
        """The actor's pass on inputs x, kept, and the actions it samples."""
        trace = traced(self._actor_layers, self.params.agent.activation, x)
        return trace, squash(*trace.out.split(self.act_dim, dim=-1))

    def _q(self, layers: list[Dense], x: torch.Tensor, action: torch.Tensor) -> Trace:
        """Both critics' pass on [x, action] (``TwinQ.forward``, kept), output (2, B, 1)."""
        joined = torch.cat([x, action], -1).unsqueeze(0).expand(2, -1, -1)
        return traced(layers, self.params.agent.activation, joined)

    def _bc_gradients(self, bc: tuple[np.ndarray, np.ndarray],
                      weight: float) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """The behaviour-cloning term weight * mean ||tanh(mean(demo_x)) - demo_a||^2 and its
        gradients on the actor's parameters (the log-std half gets none)."""
        demo_x, demo_a = (torch.as_tensor(v, dtype=torch.float32, device=self.device)
                          for v in bc)
        trace = traced(self._actor_layers, self.params.agent.activation, demo_x)
        mean_a = torch.tanh(trace.out[:, : self.act_dim])
        gap = mean_a - demo_a
        loss = weight * gap.pow(2).sum(-1).mean()
        d_mean = gap * (1 - mean_a * mean_a) * (2.0 * weight / len(gap))
        d_out = torch.cat([d_mean, torch.zeros_like(d_mean)], -1)
        return loss, backward(self._actor_layers, self.params.agent.activation, trace, d_out)[0]

    def state_dict(self) -> dict[str, Any]:
        return {"actor": self.actor.state_dict(), "critic": self.critic.state_dict(),
                "critic_target": self.critic_target.state_dict(),
                "actor_opt": self.actor_opt.state_dict(),
                "critic_opt": self.critic_opt.state_dict(),
                "alpha_opt": self.alpha_opt.state_dict(), "log_alpha": self.log_alpha.detach()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.actor.load_state_dict(state["actor"])
        self.critic.load_state_dict(state["critic"])
        self.critic_target.load_state_dict(state["critic_target"])
        self.actor_opt.load_state_dict(state["actor_opt"])
        self.critic_opt.load_state_dict(state["critic_opt"])
        self.alpha_opt.load_state_dict(state["alpha_opt"])
        with torch.no_grad():
            self.log_alpha.copy_(state["log_alpha"])
