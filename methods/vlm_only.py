"""``vlm_only``: the VGRS loop with one VLM that both reads the failure frames and writes code.

Reference: the VLM-only baseline of "Training Fast Robot Policies with Slow Foundation
Models" (VGRS), IROS 2026: everything is VGRS (methods/vgrs.py: two-level SAC, a synthesized
high-level reward relabelled at sampling time, refinement when training success stagnates),
except that no separate language model writes the programs. One vision-language model (the
``critic`` role) writes version 1 from the instruction and the reward API, and at each
stagnation it looks at the frames of the latest failed episode, says why it failed and
rewrites the program in the same answer (prompt stage ``vlm_only``). The comparison with
VGRS isolates the split into a critic that diagnoses and a coder that writes code.
Deviations: none beyond VGRS's (frames rendered by replaying the failed episode; at most
``max_versions`` versions). Version 1 uses the ``initial`` prompt, answered by the same VLM.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.fm.stages import declare_stage
from benchmark.floor.fm.standins import frame_diagnosis, refine_answer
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
    failure_frames,
)
from methods.core.sac import AgentConfig


def standin_single_vlm(task: TaskSpec, context: dict[str, Any], messages: list[dict]) -> str:
    """The offline stand-ins as one VLM: the stand-in critic's diagnosis of the frames, then
    the stand-in coder's rewrite for it, in one answer. Under the stand-ins this is the
    critic-then-coder of vgrs in one answer, so vlm_only and vgrs coincide (RQ3 needs live
    models); the results say so where they do."""
    diagnosis = frame_diagnosis(task, messages)
    return refine_answer(task, context, diagnosis, show_diagnosis=True)


SINGLE_VLM = declare_stage("vlm_only", "critic", standin_single_vlm, code=True, frames=True,
                           program=True)
"""The single VLM reads the failure frames, diagnoses them and rewrites the program."""


@dataclass(frozen=True)
class VLMOnlyConfig:
    """Config of vlm_only: VGRS's, with one VLM writing and refining the program."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """SAC at both levels (methods/core/sac.py)."""
    two_level: TwoLevelConfig = field(default_factory=TwoLevelConfig)
    """The two-level learner (methods/core/hierarchy.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    feedback: FeedbackConfig = field(default_factory=FeedbackConfig)
    """The trigger and refinement (methods/core/reward_synthesis.py)."""
    # The synthesized program.
    max_repairs: Annotated[int, Range(ge=0)] = 2
    """Repairs asked for after a refused program before the previous version stays."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("vlm_only")
class VLMOnly(Method):
    """VGRS with one VLM that diagnoses the failure frames and rewrites the reward itself."""

    Config = VLMOnlyConfig
    fm_roles = ("critic",)

    def __init__(self, task: TaskSpec, cfg: VLMOnlyConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.reward = RewardSynthesizer(task, ctx, cfg.max_repairs, role="critic",
                                        space=task.subgoals(cfg.two_level.subgoals))
        self.learner = TwoLevelLearner(task, cfg.agent, cfg.two_level, ctx, self.reward,
                                       demos=cfg.demos)
        self.feedback = FeedbackLoop(cfg.feedback, ctx, self.reward, self._refine)

    def _refine(self, failure: EpisodeLog) -> Refinement:
        """One VLM reads the failed episode's frames and writes the program in one answer
        (its diagnosis is in that answer, saved under reward_versions/)."""
        frames = failure_frames(self.task, failure, self.cfg.feedback.critic_frames)
        return Refinement(self.reward.refine("", frames, stage=SINGLE_VLM))

    def learn(self, env_steps: int) -> None:
        if self.reward.program is None:
            self.reward.initial()
        self.learner.learn_chunk(env_steps, self.feedback.after_episode)
        self.ctx.log("train/reward_version", self.reward.version)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deployment: the two MLPs only, a new subgoal every k calls."""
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
