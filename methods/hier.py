"""``hier``: two-level SAC whose high level is rewarded with the environment's own reward.

Reference: the HIER baseline of the VGRS paper (IROS 2026), a two-level goal-conditioned
hierarchy in the style of Levy et al. (HAC, 2019) and Nachum et al. (HIRO, 2018) without
their corrections: the high level proposes a subgoal every ``k`` steps and is rewarded with
the sum of environment rewards over those steps; the low level is goal-conditioned SAC+HER.
Deviations: none beyond the shared learner's (methods/core/hierarchy.py).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from benchmark.floor.context import RunContext
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.demos import DemoConfig
from methods.core.deploy import TwoLevelPolicy
from methods.core.hierarchy import (
    TwoLevelConfig,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.sac import AgentConfig


@dataclass(frozen=True)
class HierConfig:
    """Config of HIER: the two-level learner with nothing added."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """SAC at both levels (methods/core/sac.py)."""
    two_level: TwoLevelConfig = field(default_factory=TwoLevelConfig)
    """The two-level learner (methods/core/hierarchy.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""


@register_method("hier")
class Hier(Method):
    """Two-level SAC; high-level reward = sum of environment rewards over k steps."""

    Config = HierConfig

    def __init__(self, task: TaskSpec, cfg: HierConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.learner = TwoLevelLearner(task, cfg.agent, cfg.two_level, ctx, self.high_reward,
                                       demos=cfg.demos)

    @staticmethod
    def high_reward(next_achieved: np.ndarray, subgoal: np.ndarray, goal: np.ndarray,
                    env_return: np.ndarray) -> np.ndarray:
        """The window's summed environment reward (for the sampled, possibly relabelled,
        goal)."""
        return env_return

    def learn(self, env_steps: int) -> None:
        self.learner.learn_chunk(env_steps)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deployment: the two MLPs only, a new subgoal every k calls."""
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self) -> TwoLevelPolicy | None:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return two_level_state(self.learner)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_two_level_state(self.learner, state)
