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

from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.demos import DemoConfig
from methods.core.deploy import TwoLevelPolicy
from methods.core.hierarchy import (
    HighBatch,
    HighTargets,
    RewardOf,
    TwoLevelConfig,
    TwoLevelHooks,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.sac import AgentConfig


@dataclass(frozen=True)
class HACConfig:
    """HAC: hindsight actions and goals, and subgoal testing."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """SAC at both levels (methods/core/sac.py)."""
    two_level: TwoLevelConfig = field(default_factory=TwoLevelConfig)
    """The two-level learner (methods/core/hierarchy.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    # HAC's own.
    hindsight_actions: bool = True
    """Hindsight action transitions (section 4.2): half the sampled windows take the subgoal
    the low level reached as their action."""
    test_rate: Annotated[float, Range(ge=0, le=1)] = 0.3
    """Fraction of training windows played as subgoal tests (paper: 0.3)."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("hac")
class HAC(Method):
    """Hierarchical Actor-Critic: hindsight actions and goals, subgoal testing (penalty -k)."""

    Config = HACConfig

    def __init__(self, task: TaskSpec, cfg: HACConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        hooks = TwoLevelHooks(test_window=self.test_window, high_targets=self.high_targets)
        self.learner = TwoLevelLearner(task, cfg.agent, cfg.two_level, ctx, self.high_reward, hooks,
                                       demos=cfg.demos)
        self.env_reward = self.learner.env_reward

    def high_reward(self, next_achieved: np.ndarray, subgoal: np.ndarray, goal: np.ndarray,
                    env_return: np.ndarray) -> np.ndarray:
        """0 if the window ends at the goal, else -1 (the task's sparse reward)."""
        return self.env_reward(next_achieved, goal, None)

    def test_window(self, warm: bool) -> bool:
        """Subgoal testing (section 4.3): a ``test_rate`` fraction of windows after warm-up.

        Drawn only when testing is on, so with ``test_rate`` 0 the learner's stream draws
        what it draws without the hook."""
        rate = self.cfg.test_rate
        return rate > 0 and not warm and self.learner.rng.random() < rate

    def high_targets(self, h: HighBatch, reward_of: RewardOf) -> HighTargets:
        """Hindsight actions on half the batch, then the missed tests' penalty."""
        # Hindsight action transitions (section 4.2): as if the high level had proposed the
        # state the low level reached, on half the batch.
        action, swap = self.learner.hindsight_actions(h, 0.5 if self.cfg.hindsight_actions
                                                      else 0.0)
        reward = reward_of(action)
        # Subgoal-testing transitions (section 4.3): a tested subgoal the low level missed,
        # with the action the high level proposed, is penalised -k and not bootstrapped.
        penalised = h.missed_test & ~swap
        reward = np.where(penalised, -float(self.cfg.two_level.k), reward).astype(np.float32)
        return HighTargets(action, reward, penalised)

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
