"""``llm_static``: VGRS without visual feedback (the paper's RQ4 ablation).

Reference: "Training Fast Robot Policies with Slow Foundation Models" (VGRS), IROS 2026,
RQ4: the LLM writes the high-level reward program once, from the instruction and the reward
API, and it is never refined; everything else is VGRS (two-level SAC, HER at the low level,
high-level transitions relabelled with the program at sampling time).
Deviations: none.
"""

from __future__ import annotations

from typing import Any

from benchmark.context import RunContext
from envs.base import TaskSpec
from methods.base import register_method
from methods.core.hierarchy import TwoLevelMethod
from methods.core.reward_synthesis import RewardSynthesizer, SynthesisConfig


@register_method("llm_static")
class LLMStatic(TwoLevelMethod):
    """VGRS with refinement off: one synthesized high-level reward, never updated."""

    Config = SynthesisConfig
    fm_roles = ("coder",)

    def __init__(self, task: TaskSpec, cfg: SynthesisConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.reward = RewardSynthesizer(task, ctx, cfg.max_repairs)
        self._build_learner(self.reward)

    def learn(self, env_steps: int) -> None:
        if self.reward.program is None:
            self.reward.initial()
        self.learner.learn_chunk(env_steps)

    def state_dict(self) -> dict[str, Any]:
        return {**super().state_dict(), "reward": self.reward.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.reward.load_state_dict(state["reward"])
