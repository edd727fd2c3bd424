"""``hac``: Hierarchical Actor-Critic, two levels.

Reference: Levy, Konidaris, Platt and Saenko, "Learning Multi-Level Hierarchies with
Hindsight", ICLR 2019. Its three mechanisms, on the shared two-level learner
(methods/core/hierarchy.py):

- hindsight action transitions (section 4.2): sampled windows take, as their action, the
  subgoal the low level actually reached (``hindsight_actions``);
- hindsight goal transitions (section 4.2): windows are relabelled with goals reached later
  in the episode, and the reward is recomputed for them (``high_future_p``);
- subgoal testing (section 4.3): a ``test_rate`` fraction of windows are tests, in which the
  low level acts without exploration; a tested subgoal it misses stores its proposed action
  with penalty -k (the window length, HAC's -H) and no bootstrap.

The high level's reward is HAC's: 0 when the window ends at the goal (the task's own sparse
reward on the window's last state), else -1.
Deviations: both levels are SAC rather than DDPG, as every method in the suite; hindsight
action transitions replace the proposed action on half of the sampled windows (HAC stores
both kinds), and the penalty applies to the other half of a missed test's samples; two levels
only; subgoals are relative to the window's start (``subgoal_reach``, the suite's default).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from benchmark.context import RunContext
from envs.base import TaskSpec
from methods.base import register_method
from methods.core.hierarchy import HierConfig, TwoLevelMethod


@dataclass(frozen=True)
class HACConfig(HierConfig):
    """HAC: hindsight actions and goals, and subgoal testing."""

    hindsight_actions: bool = True
    """Hindsight action transitions (HAC's own mechanism, on by default here)."""
    test_rate: float = 0.3
    """Fraction of training windows played as subgoal tests (paper: 0.3)."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if not 0.0 <= self.test_rate <= 1.0:
            raise ValueError(f"test_rate must be in [0, 1], got {self.test_rate}")


@register_method("hac")
class HAC(TwoLevelMethod):
    """Hierarchical Actor-Critic: hindsight actions and goals, subgoal testing (penalty -k)."""

    Config = HACConfig

    def __init__(self, task: TaskSpec, cfg: HACConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self._build_learner(self.high_reward)
        self.env_reward = self.learner.env_reward

    def high_reward(self, next_achieved: np.ndarray, subgoal: np.ndarray, goal: np.ndarray,
                    env_return: np.ndarray) -> np.ndarray:
        """0 if the window ends at the goal, else -1 (the task's sparse reward)."""
        return self.env_reward(next_achieved, goal, None)

    def learn(self, env_steps: int) -> None:
        self.learner.learn_chunk(env_steps)
