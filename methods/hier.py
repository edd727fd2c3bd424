"""``hier``: two-level SAC whose high level is rewarded with the environment's own reward.

Reference: the HIER baseline of the VGRS paper (IROS 2026), a two-level goal-conditioned
hierarchy in the style of Levy et al. (HAC, 2019) and Nachum et al. (HIRO, 2018) without
their corrections: the high level proposes a subgoal every ``k`` steps and is rewarded with
the sum of environment rewards over those steps; the low level is goal-conditioned SAC+HER.
Deviations: none beyond the shared learner's (methods/core/hierarchy.py).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmark.context import RunContext
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.hierarchy import HierConfig, TwoLevelLearner


@register_method("hier")
class Hier(Method):
    """Two-level SAC; high-level reward = sum of environment rewards over k steps."""

    Config = HierConfig

    def __init__(self, task: TaskSpec, cfg: HierConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.rng = ctx.child_rng(0)
        self.learner = TwoLevelLearner(task, cfg, ctx, self.rng, self.high_reward)
        if cfg.demo_episodes:
            self.learner.add_demonstrations(cfg.demo_episodes)

    @staticmethod
    def high_reward(next_achieved: np.ndarray, subgoal: np.ndarray, goal: np.ndarray,
                    env_return: np.ndarray) -> np.ndarray:
        """The window's summed environment reward, as stored."""
        return env_return

    def learn(self, env_steps: int) -> None:
        self.learner.learn_chunk(env_steps)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self):
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "rng": self.rng.bit_generator.state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.rng.bit_generator.state = state["rng"]
