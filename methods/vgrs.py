"""``vgrs``: Visually-Grounded Reward Synthesis, the suite's reference method.

Reference: "Training Fast Robot Policies with Slow Foundation Models" (VGRS), IROS 2026.
DESIGN.md section 1: (1) an LLM writes the high-level reward program R_H(achieved, subgoal,
goal) from the instruction and the task's reward API; (2) two-level SAC, the low level
goal-conditioned with HER; (3) high-level transitions are relabelled with the current
program at sampling time; (4) when the moving average eta_w of training success stagnates
below a threshold, frames of the latest failed episode go to a VLM critic, whose diagnosis
goes to the LLM, which rewrites and densifies the program (version m -> m+1), and eta_w
resets; (5) deployment uses only the two MLPs.
Deviations: frames of the failed episode are rendered by replaying it (same seed, same
actions) when the trigger fires, not recorded during training; the number of refinements
is capped (``max_versions``) so a run's model spending is bounded.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.fm.prompts import cut_off_phrase
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.demos import DemoConfig
from methods.core.deploy import TwoLevelPolicy
from methods.core.hierarchy import (
    EpisodeLog,
    TwoLevelConfig,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.reward_synthesis import (
    FeedbackConfig,
    FeedbackLoop,
    Refinement,
    RewardSynthesizer,
    critic_diagnosis,
    failure_frames,
)
from methods.core.sac import AgentConfig


@dataclass(frozen=True)
class VGRSConfig:
    """Config of VGRS: two-level SAC, a synthesized high-level reward, refined on stagnation."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """SAC at both levels (methods/core/sac.py)."""
    two_level: TwoLevelConfig = field(default_factory=TwoLevelConfig)
    """Step 2, the two-level learner (methods/core/hierarchy.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    feedback: FeedbackConfig = field(default_factory=FeedbackConfig)
    """Step 4, the trigger and refinement (methods/core/reward_synthesis.py)."""
    max_repairs: Annotated[int, Range(ge=0)] = 2
    """Step 1: repairs asked for after a refused program before the previous version stays."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("vgrs")
class VGRS(Method):
    """Synthesized high-level reward, refined from a VLM critic's diagnosis of failures."""

    Config = VGRSConfig
    fm_roles = ("coder", "critic")

    def __init__(self, task: TaskSpec, cfg: VGRSConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        # Step 1: the coder's program (asked for when learning starts) rewards the high level.
        self.reward = RewardSynthesizer(task, ctx, cfg.max_repairs,
                                        space=task.subgoals(cfg.two_level.subgoals))
        # Steps 2 and 3: two-level SAC; each sampled high-level batch is rewarded by the
        # version in force, so old windows are relabelled as soon as a new one exists.
        self.learner = TwoLevelLearner(task, cfg.agent, cfg.two_level, ctx, self.reward,
                                       demos=cfg.demos)
        # Step 4: on stagnation, the critic diagnoses the latest failure, the coder rewrites.
        self.feedback = FeedbackLoop(cfg.feedback, ctx, self.reward, self._refine)

    def _refine(self, failure: EpisodeLog) -> Refinement:
        """Step 4: frames of the failed episode go to the critic, its diagnosis to the coder."""
        frames = failure_frames(self.task, failure, self.cfg.feedback.critic_frames)
        diagnosis = critic_diagnosis(self.task, self.ctx, frames)
        if diagnosis is None:  # half a diagnosis is not used
            phrase = cut_off_phrase(self.ctx.fm.cfg.max_tokens)
            return Refinement(False, skipped=f"the critic's answer was {phrase}; no refinement")
        return Refinement(self.reward.refine(diagnosis), diagnosis)

    def learn(self, env_steps: int) -> None:
        if self.reward.program is None:
            self.reward.initial()
        self.learner.learn_chunk(env_steps, self.feedback.after_episode)
        self.ctx.log("train/reward_version", self.reward.version)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Step 5: deployment uses the two MLPs only, a new subgoal every k calls."""
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self) -> TwoLevelPolicy | None:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return {**two_level_state(self.learner), "reward": self.reward.state_dict(),
                **self.feedback.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_two_level_state(self.learner, state)
        self.reward.load_state_dict(state["reward"])
        self.feedback.load_state_dict(state)
