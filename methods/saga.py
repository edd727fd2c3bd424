"""``saga``: State-conditioned Adversarial subGoal generAtion, on the suite's HIER learner.

Reference: Wang, Pajarinen, Wang and Kämäräinen, "State-Conditioned Adversarial Subgoal
Generation", AAAI 2023 (arXiv 2201.09635). Off-policy HRL suffers from a non-stationary high
level: subgoals proposed in the past no longer produce the same low-level behaviour once the
low level has changed. SAGA trains a state-conditioned discriminator D(s, g) that tells
relabelled subgoals (compatible with the current low level) from the ones the high-level
policy generates, and adds an adversarial term to the high-level policy's loss, with the
high level as the generator, so it proposes subgoals the discriminator finds compatible.

Here, on the two-level learner of methods/core/hierarchy.py with HIER's high-level reward
(the window's summed environment reward, as methods/hier.py):

- positives: for a sampled high-level window, the state the low level actually reached at
  the window's end, written as a high-level action relative to the window's start;
- negatives: the current high-level actor's sampled proposals for the same inputs;
- D's input: the high level's normalised input [observation, goal] concatenated with the
  action (subgoals are relative to the window start, so state plus action fix the subgoal);
- D is a logistic classifier (methods/core/discriminator.py), ``disc_updates_per_episode``
  steps after every training episode once the buffer holds ``warmup_episodes`` episodes;
- the high-level actor's loss gains ``adv_weight * softplus(-D(x, pi(x)))``, i.e. -log of
  sigmoid(D): the non-saturating generator loss of Goodfellow et al. (2014). Its gradient
  reaches the actor only; D's parameters are frozen while it is evaluated.

Deviations from the paper: both levels are SAC (the paper's hierarchies are TD3-based), as
every method in the suite; two levels; subgoals are relative to the window's start
(``subgoal_reach``, the suite's default); the paper's implementation sits on a HIRO/HRAC/
HIGL-style hierarchy and inherits their machinery (off-policy correction, adjacency or
landmark terms), here it sits on the suite's HIER learner and has none of it. In particular
the paper's positives are subgoals relabelled by that hierarchy's correction; here they are
the achieved end-of-window states (one of HIRO's relabelling candidates and HAC's hindsight
action), the subgoals the current low level is known to have reached.

Design decisions made here, where the paper leaves a choice or its setting does not carry
over (the config fields below): the discriminator's loss (logistic, non-saturating generator
term) and its optional gradient penalty; its size (the agents'
``hidden``/``layers``/``activation``); its learning rate; its update schedule (per episode,
with the suite's ``batch_size``); the adversarial weight; negatives are *sampled* proposals
(the distribution the adversarial term acts on), their noise drawn from the method's own
generator; D's batches are sampled with ``high_future_p`` hindsight goals, as the high-level
updates that the adversarial term joins.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np
import torch
import torch.nn.functional as F

from benchmark.floor.context import RunContext
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.demos import DemoConfig
from methods.core.deploy import TwoLevelPolicy
from methods.core.discriminator import Discriminator
from methods.core.hierarchy import (
    EpisodeLog,
    TwoLevelConfig,
    TwoLevelHooks,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.nets import LOG_STD_MAX, LOG_STD_MIN
from methods.core.sac import AgentConfig


@dataclass(frozen=True)
class SAGAConfig:
    """SAGA: HIER plus a subgoal discriminator and an adversarial term on the high level."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """SAC at both levels (methods/core/sac.py)."""
    two_level: TwoLevelConfig = field(default_factory=TwoLevelConfig)
    """The two-level learner (methods/core/hierarchy.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    # SAGA's own.
    adv_weight: Annotated[float, Range(ge=0)] = 5.0
    """Weight of the adversarial term -log sigmoid D(x, pi(x)) in the high-level actor's
    loss (0: no term, D is still trained and logged). Measured after 3k steps of maze and
    pick_place with 2x128 nets, the term's gradient in the action is ~0.3-0.6 per sample
    against ~6-9 for the critic's: 5 makes it a regulariser of a third to half the critic's
    pull, not a negligible one."""
    disc_lr: Annotated[float, Range(gt=0)] = 1e-3
    """Adam learning rate of the discriminator (the suite's agents use 1e-3)."""
    disc_grad_penalty: Annotated[float, Range(ge=0)] = 1.0
    """Weight of the gradient penalty (||grad D|| - 1)^2 on inputs interpolated between the
    two classes (Gulrajani et al. 2017); keeps D smooth, so the generator's gradient stays
    informative. 0: none. Not DAC's 10: reached offsets lie within ~0.15 of the window start
    on maze, where a unit-norm gradient caps D's logit gap, and at 10 D stayed near chance
    after 200 steps (~0.87 accuracy at 1, ~0.95 at 0)."""
    disc_updates_per_episode: Annotated[int, Range(
        ge=1, note="an untrained discriminator would steer the high level; set adv_weight=0 "
        "to ablate the term")] = 10
    """Discriminator steps, of ``batch_size`` windows each, after every training episode."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("saga")
class SAGA(Method):
    """HIER with an adversarial subgoal discriminator: proposals pushed toward reachable ones."""

    Config = SAGAConfig

    def __init__(self, task: TaskSpec, cfg: SAGAConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        # The adversarial term joins every high-level actor loss (none at weight 0).
        hooks = TwoLevelHooks(actor_term=self.adversarial_term if cfg.adv_weight > 0 else None)
        self.learner = learner = TwoLevelLearner(task, cfg.agent, cfg.two_level, ctx,
                                                 self.high_reward, hooks, demos=cfg.demos)
        # Built after the learner, so both agents start from the same weights as HIER's.
        self.disc = Discriminator(learner.obs_dim + learner.goal_dim + learner.sub.dim,
                                  cfg.agent.hidden, cfg.agent.layers, cfg.agent.activation,
                                  cfg.disc_lr, cfg.disc_grad_penalty, ctx.device)
        # A stream of its own (D's batches, proposal noise, penalty interpolation), so the
        # learner's stream draws what it would draw in HIER.
        self.disc_rng = ctx.child_rng(2)
        self._disc_stats: list[dict[str, float]] = []
        self._adv_terms: list[torch.Tensor] = []

    @staticmethod
    def high_reward(next_achieved: np.ndarray, subgoal: np.ndarray, goal: np.ndarray,
                    env_return: np.ndarray) -> np.ndarray:
        """HIER's reward: the window's summed environment reward for the sampled goal."""
        return env_return

    def proposals(self, x: np.ndarray) -> np.ndarray:
        """Returns the high-level actor's sampled actions for normalised inputs ``x``.

        The same squashed Gaussian as SquashedGaussianActor.forward, with its noise drawn
        from ``disc_rng`` instead of torch's global generator (the method's randomness comes
        from its own generators, saved in its state).
        """
        actor = self.learner.high.actor
        with torch.no_grad():
            t = torch.as_tensor(x, dtype=torch.float32, device=self.ctx.device)
            mean, log_std = actor.body(t).split(actor.act_dim, dim=-1)
            std = log_std.clamp(LOG_STD_MIN, LOG_STD_MAX).exp()
            noise = torch.as_tensor(self.disc_rng.standard_normal(mean.shape),
                                    dtype=torch.float32, device=self.ctx.device)
            return torch.tanh(mean + std * noise).cpu().numpy()

    def discriminator_batch(self, batch: int) -> tuple[np.ndarray, np.ndarray]:
        """Returns (positive, negative) discriminator inputs for ``batch`` sampled windows.

        Both share the window's high-level input x; the positive action is the subgoal the
        low level reached (relative to the window's start), the negative is the actor's.
        """
        learner, sub = self.learner, self.learner.sub
        h = learner.high_buffer.sample(batch, self.disc_rng, self.cfg.two_level.high_future_p)
        x = learner.high_input(h.obs, h.goal)
        reached = sub.to_action(sub.project(h.next_achieved), sub.project(h.start_achieved))
        positive = np.concatenate([x, reached], -1).astype(np.float32)
        negative = np.concatenate([x, self.proposals(x)], -1).astype(np.float32)
        return positive, negative

    def train_discriminator(self) -> dict[str, float]:
        """One discriminator step: reached subgoals -> 1, the actor's proposals -> 0."""
        positive, negative = self.discriminator_batch(self.cfg.agent.batch_size)
        out = self.disc.update(positive, negative, self.disc_rng)
        self._disc_stats.append(out)
        return out

    def adversarial_term(self, x: torch.Tensor, pi_a: torch.Tensor) -> torch.Tensor:
        """adv_weight * mean softplus(-D(x, pi_a)) = -log sigmoid D, the non-saturating
        generator loss, added to the high-level actor's loss by SACAgent.update.

        D's parameters are frozen while the graph is built, so the actor loss's backward
        pass reaches ``pi_a`` (and the actor) but leaves no gradient on D, whose optimiser
        steps only in ``train_discriminator``.
        """
        self.disc.net.requires_grad_(False)
        logits = self.disc.logits(torch.cat([x, pi_a], -1))
        self.disc.net.requires_grad_(True)
        term = self.cfg.adv_weight * F.softplus(-logits).mean()
        self._adv_terms.append(term.detach())
        return term

    def _after_episode(self, episode: EpisodeLog) -> None:
        """Discriminator steps after each training episode, once the buffer is warm."""
        if self.learner.high_buffer.size >= self.cfg.agent.warmup_episodes:
            for _ in range(self.cfg.disc_updates_per_episode):
                self.train_discriminator()

    def learn(self, env_steps: int) -> None:
        self._disc_stats, self._adv_terms = [], []
        # on_episode runs before the episode's gradient steps, so D has been trained before
        # the adversarial term is first evaluated.
        self.learner.learn_chunk(env_steps, self._after_episode)
        if self._disc_stats:
            for name in ("disc_loss", "disc_acc"):
                self.ctx.log(f"train/{name}",
                             float(np.mean([s[name] for s in self._disc_stats])))
        if self._adv_terms:
            self.ctx.log("train/adv_term", float(torch.stack(self._adv_terms).mean()))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deployment: the two MLPs only, a new subgoal every k calls (D is not needed)."""
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self) -> TwoLevelPolicy | None:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return {**two_level_state(self.learner), "disc": self.disc.state_dict(),
                "disc_rng": self.disc_rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_two_level_state(self.learner, state)
        self.disc.load_state_dict(state["disc"])
        self.disc_rng.bit_generator.state = state["disc_rng"]
