"""``hier``: two-level SAC whose high level is rewarded with the environment's own reward.

Reference: the HIER baseline of the VGRS paper (IROS 2026), a two-level goal-conditioned
hierarchy in the style of Levy et al. (HAC, 2019) and Nachum et al. (HIRO, 2018) without
their corrections: the high level proposes a subgoal every ``k`` steps and is rewarded with
the sum of environment rewards over those steps; the low level is goal-conditioned SAC+HER.
Deviations: none beyond the shared learner's (methods/core/hierarchy.py).
"""

from __future__ import annotations

import numpy as np

from benchmark.context import RunContext
from envs.base import TaskSpec
from methods.base import register_method
from methods.core.hierarchy import HierConfig, TwoLevelMethod


@register_method("hier")
class Hier(TwoLevelMethod):
    """Two-level SAC; high-level reward = sum of environment rewards over k steps."""

    Config = HierConfig

    def __init__(self, task: TaskSpec, cfg: HierConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self._build_learner(self.high_reward)

    @staticmethod
    def high_reward(next_achieved: np.ndarray, subgoal: np.ndarray, goal: np.ndarray,
                    env_return: np.ndarray) -> np.ndarray:
        """The window's summed environment reward (for the sampled, possibly relabelled,
        goal)."""
        return env_return

    def learn(self, env_steps: int) -> None:
        self.learner.learn_chunk(env_steps)
