"""``llm_static``: VGRS without visual feedback (the paper's RQ4 ablation).

Reference: "Training Fast Robot Policies with Slow Foundation Models" (VGRS), IROS 2026,
RQ4: the LLM writes the high-level reward program once, from the instruction and the reward
API, and it is never refined; everything else is VGRS (two-level SAC, HER at the low level,
high-level transitions relabelled with the program at sampling time).
Deviations: none.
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
    TwoLevelConfig,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.reward_synthesis import RewardSynthesizer
from methods.core.sac import AgentConfig


@dataclass(frozen=True)
class LLMStaticConfig:
    """Config of llm_static: two-level SAC with one synthesized high-level reward."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """SAC at both levels (methods/core/sac.py)."""
    two_level: TwoLevelConfig = field(default_factory=TwoLevelConfig)
    """The two-level learner (methods/core/hierarchy.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    # The synthesized program.
    max_repairs: Annotated[int, Range(ge=0)] = 2
    """Repairs asked for after a refused program before the previous version stays."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("llm_static")
class LLMStatic(Method):
    """VGRS with refinement off: one synthesized high-level reward, never updated."""

    Config = LLMStaticConfig
    fm_roles = ("coder",)

    def __init__(self, task: TaskSpec, cfg: LLMStaticConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.reward = RewardSynthesizer(task, ctx, cfg.max_repairs,
                                        space=task.subgoals(cfg.two_level.subgoals))
        self.learner = TwoLevelLearner(task, cfg.agent, cfg.two_level, ctx, self.reward,
                                       demos=cfg.demos)

    def learn(self, env_steps: int) -> None:
        if self.reward.program is None:
            self.reward.initial()
        self.learner.learn_chunk(env_steps)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deployment: the two MLPs only, a new subgoal every k calls."""
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self) -> TwoLevelPolicy | None:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return {**two_level_state(self.learner), "reward": self.reward.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_two_level_state(self.learner, state)
        self.reward.load_state_dict(state["reward"])
