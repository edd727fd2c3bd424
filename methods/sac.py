"""``sac``: flat SAC with hindsight experience replay on the sparse task reward.

Reference: Haarnoja et al., "Soft Actor-Critic Algorithms and Applications", 2018, with HER
(Andrychowicz et al., "Hindsight Experience Replay", NeurIPS 2017, "future" strategy). The
sanity baseline of the suite: one goal-conditioned policy, no hierarchy, no reward synthesis.
Deviations: exploration mixes SAC's own sampling with the HER baselines' random_eps and
noise_eps (as the VGRS paper's table lists them); gradient steps are taken after each episode
(``update_ratio`` per environment step) rather than after every step, which gives the same
update count with fewer switches between acting and learning.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchmark.floor.context import RunContext
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.demos import DemoConfig
from methods.core.deploy import FlatPolicy
from methods.core.flat import FlatGoalLearner
from methods.core.sac import AgentConfig


@dataclass(frozen=True)
class SACConfig:
    """Config of flat SAC+HER."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """The SAC+HER learner (methods/core/sac.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    learn_alpha: bool = False
    """Learn the temperature toward entropy -|A|."""


@register_method("sac")
class SAC(Method):
    """Flat SAC+HER on the sparse task reward; the sanity baseline."""

    Config = SACConfig

    def __init__(self, task: TaskSpec, cfg: SACConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        # -1/0 rewards: returns lie in [-1/(1-gamma), 0], so targets are clipped there.
        clip = (-1.0 / (1.0 - cfg.agent.gamma), 0.0)
        self.learner = FlatGoalLearner(task, cfg.agent, ctx, None, clip, cfg.learn_alpha,
                                       cfg.demos)

    def learn(self, env_steps: int) -> None:
        """Plays whole episodes, updating after each, until ``env_steps`` steps are taken."""
        self.learner.learn_chunk(env_steps)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deterministic policy's action (tanh of the Gaussian mean)."""
        return self.learner.act(obs)

    def deployed(self) -> FlatPolicy:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return self.learner.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state)
