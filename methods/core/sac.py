"""Soft actor-critic (Haarnoja et al. 2018) with twin critics, target networks and a fixed
or learned temperature. The update reads top to bottom: critic, actor, temperature, targets.
"""

from __future__ import annotations

import copy
from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, NamedTuple

import numpy as np
import torch

from benchmark.floor.ranges import Range, check_ranges
from methods.core.nets import SquashedGaussianActor, TwinQ

LEARNER_VERSION = 4
"""The version of the SAC update's numbers, part of every learning run's identity from 2 on
(``ResolvedConfig.identity``): a run made by another version has another run id, so a
sweep does not take it for finished and ``rsbench reproduce`` says why it cannot replay it.
Bump it when a change alters a learner's numbers for an unchanged config.

1. autograd's gradients (runs made before issue 17);
2. the gradients written out by hand: the same losses, equal to float rounding;
3. autograd's gradients again, the one form kept: the written-out form was no faster end to
   end at quick's schedule (docs/speed.md).
4. issue 29: the high-level critic's targets clipped to what its rewards allow, the
   reachable subgoal space and its per-entry reach test by default, demonstrations drawn
   from their own seeds (docs/learning-study.md).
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
    """Probability of a uniformly random action while training, for the agent that acts in
    the environment (a flat agent, a two-level method's low level; paper: 0.2)."""
    noise_eps: Annotated[float, Range(ge=0)] = 0.05
    """Std of Gaussian noise added to policy actions while training (paper: 0.05)."""
    random_fingers: bool = True
    """Whether a random action draws the finger entries too (paper: true); false leaves
    them to the policy, so a random action does not drop what the fingers hold (the task's
    ``finger_actions``)."""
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
                   target_clip: tuple[float, float] | None = None,
                   reward_bounds: bool = False) -> SACParams:
        """Returns the settings of one SAC agent built from this config."""
        return SACParams(self, learn_alpha, target_clip, reward_bounds)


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
    reward_bounds: bool = False
    """Clip the critic's targets to the returns the batch's rewards allow: from
    min(r, r / (1 - gamma)) to max(r, r / (1 - gamma)) over the batch's rewards r, for a
    level whose rewards have no range known in advance (a reward program's)."""


ActorTerm = Callable[[torch.Tensor, torch.Tensor], torch.Tensor]
"""An extra actor loss: (normalised inputs, sampled actions) -> scalar tensor."""


def explore(agent: SACAgent, x: np.ndarray, rng: np.random.Generator, random_eps: float,
            noise_eps: float, act_dim: int, warmup: bool = False,
            keep: tuple[int, ...] = ()) -> np.ndarray:
    """Returns a training action: uniform with probability ``random_eps`` (or while warming
    up), else a policy sample plus Gaussian noise of std ``noise_eps``, clipped to [-1, 1].
    A uniform action leaves the entries ``keep`` (the fingers) to the policy's sample."""
    if warmup or rng.random() < random_eps:
        uniform = rng.uniform(-1.0, 1.0, act_dim).astype(np.float32)
        if keep:
            uniform[list(keep)] = agent.act(x, False)[list(keep)]
        return uniform
    action = agent.act(x, False) + noise_eps * rng.standard_normal(act_dim)
    return np.clip(action, -1.0, 1.0).astype(np.float32)


class DemoTerm(NamedTuple):
    """The demonstration part of one actor update (Nair et al. 2018): a behaviour-cloning
    loss toward demonstrated actions, optionally kept only where the critic rates the
    demonstrated action above the actor's (the Q-filter)."""

    x: np.ndarray
    """Demonstration inputs (normalised), (D, in_dim)."""
    action: np.ndarray
    """Their demonstrated actions, (D, act_dim)."""
    weight: float
    """Weight of the cloning loss."""
    q_filter: bool
    """Clone only where min Q(s, a_demo) > min Q(s, actor's mean action)."""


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
        # The parameters, walked once (loading a state copies into these tensors).
        self._critic_params: list[torch.Tensor] = list(self.critic.parameters())
        self._target_params: list[torch.Tensor] = list(self.critic_target.parameters())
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
               demo: DemoTerm | None = None,
               actor_term: ActorTerm | None = None) -> dict[str, float]:
        """One gradient step on a batch, by autograd; returns the losses.

        Args:
            x, action, reward, next_x, done: the batch (inputs already normalised).
            demo: an optional behaviour-cloning term on the actor (its inputs may or may
                not also be rows of the batch); ``bc_kept`` is the share it cloned.
            actor_term: an extra actor loss on the batch's inputs and the actor's sampled
                actions; its value is returned as ``actor_term``.
        """
        net, clip = self.params.agent, self.params.target_clip
        xt, a, next_xt, r = (torch.as_tensor(v, dtype=torch.float32, device=self.device)
                             for v in (x, action, next_x, reward))
        alpha = self.alpha  # the temperature of this step's targets and actor loss
        with torch.no_grad():
            # Critic: soft Bellman target from the target critics' minimum.
            next_a, next_logp = self.actor(next_xt)
            soft_q = (self.critic_target(torch.cat([next_xt, next_a], -1)).min(0).values
                      - alpha * next_logp)
            if done is not None:
                not_done = 1.0 - torch.as_tensor(done, dtype=torch.float32, device=self.device)
                target = r + net.gamma * not_done * soft_q
            else:
                target = r + net.gamma * soft_q
            if clip is not None:  # HER: returns of -1/0 rewards lie in [-1/(1-g), 0]
                target = target.clamp(*clip)
            if self.params.reward_bounds:  # no return exceeds what its rewards allow
                low, high = r.min(), r.max()
                scale = 1.0 / (1.0 - net.gamma)
                target = target.clamp(torch.minimum(low, low * scale),
                                      torch.maximum(high, high * scale))
        q = self.critic(torch.cat([xt, a], -1))  # (2, B)
        critic_loss = (q - target).pow(2).mean(1).sum()  # both critics' mean squared errors
        self.critic_opt.zero_grad(set_to_none=True)
        critic_loss.backward()
        self.critic_opt.step()
        # Actor: maximise the stepped critics' minimum plus entropy; the critics are frozen
        # while its graph is built, so its backward pass steps the actor only.
        pi_a, logp = self.actor(xt)
        self.critic.requires_grad_(False)
        min_q = self.critic(torch.cat([xt, pi_a], -1)).min(0).values
        self.critic.requires_grad_(True)
        actor_loss = (alpha * logp - min_q).mean()
        out: dict[str, float] = {}
        if actor_term is not None:
            term = actor_term(xt, pi_a)
            actor_loss = actor_loss + term
            out["actor_term"] = term.item()
        if demo is not None and demo.weight > 0:
            demo_x, demo_a = (torch.as_tensor(v, dtype=torch.float32, device=self.device)
                              for v in (demo.x, demo.action))
            mean_a, _ = self.actor(demo_x, deterministic=True, with_log_prob=False)
            error = (mean_a - demo_a).pow(2).sum(-1)
            if demo.q_filter:  # clone only where the demonstration is rated better
                with torch.no_grad():
                    q_demo = self.critic(torch.cat([demo_x, demo_a], -1)).min(0).values
                    q_mean = self.critic(torch.cat([demo_x, mean_a], -1)).min(0).values
                    kept = (q_demo > q_mean).float()
                error = error * kept
                out["bc_kept"] = kept.mean().item()
            actor_loss = actor_loss + demo.weight * error.mean()
        self.actor_opt.zero_grad(set_to_none=True)
        actor_loss.backward()
        self.actor_opt.step()
        out.update(critic_loss=critic_loss.item(), actor_loss=actor_loss.item())
        if self.params.learn_alpha:  # toward the target entropy -|A|
            assert logp is not None
            alpha_loss = -(self.log_alpha * (logp.detach() + self.target_entropy)).mean()
            self.alpha_opt.zero_grad(set_to_none=True)
            alpha_loss.backward()
            self.alpha_opt.step()
            out["alpha"] = self.alpha.item()
        polyak_update(self._target_params, self._critic_params, net.tau)
        return out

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
