"""``llm_static``: VGRS without visual feedback (the paper's RQ4 ablation).

Reference: "Training Fast Robot Policies with Slow Foundation Models" (VGRS), IROS 2026,
RQ4: the LLM writes the high-level reward program once, from the instruction and the reward
API, and it is never refined; everything else is VGRS (two-level SAC, HER at the low level,
high-level transitions relabelled with the program at sampling time).
Deviations: none.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmark.context import RunContext
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.hierarchy import TwoLevelLearner
from methods.core.reward_synthesis import RewardSynthesizer, SynthesisConfig


@register_method("llm_static")
class LLMStatic(Method):
    """VGRS with refinement off: one synthesized high-level reward, never updated."""

    Config = SynthesisConfig
    fm_roles = ("coder",)

    def __init__(self, task: TaskSpec, cfg: SynthesisConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.rng = ctx.child_rng(0)
        self.reward = RewardSynthesizer(task, ctx, cfg.max_repairs)
        self.learner = TwoLevelLearner(task, cfg, ctx, self.rng, self.reward)
        if cfg.demo_episodes:
            self.learner.add_demonstrations(cfg.demo_episodes)

    def learn(self, env_steps: int) -> None:
        if self.reward.program is None:
            self.reward.initial()
        self.learner.learn_chunk(env_steps)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self):
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return {"learner": self.learner.state_dict(), "rng": self.rng.bit_generator.state,
                "reward": self.reward.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state["learner"])
        self.rng.bit_generator.state = state["rng"]
        self.reward.load_state_dict(state["reward"])
