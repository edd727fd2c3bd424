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

from dataclasses import dataclass
from typing import Any

from benchmark.context import RunContext
from envs.base import TaskSpec
from methods.base import register_method
from methods.core.hierarchy import EpisodeLog, TwoLevelMethod
from methods.core.reward_synthesis import (
    RewardSynthesizer,
    SynthesisConfig,
    critic_diagnosis,
    failure_evidence,
)
from methods.core.stagnation import StagnationDetector


@dataclass(frozen=True)
class VGRSConfig(SynthesisConfig):
    """VGRS: a synthesized high-level reward, refined when training success stagnates."""

    window: int = 20
    """Episodes in the moving average eta_w of training success."""
    slope_eps: float = 0.002
    """|slope| of eta_w (per episode) under which training counts as stagnating."""
    level: float = 0.6
    """eta_w under which a stagnation triggers a refinement."""
    max_versions: int = 5
    """Most reward versions a run may reach (version 1 included)."""
    critic_frames: int = 4
    """Frames of the failed episode shown to the critic."""


@register_method("vgrs")
class VGRS(TwoLevelMethod):
    """Synthesized high-level reward, refined from a VLM critic's diagnosis of failures."""

    Config = VGRSConfig
    fm_roles = ("coder", "critic")

    def __init__(self, task: TaskSpec, cfg: VGRSConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.reward = RewardSynthesizer(task, ctx, cfg.max_repairs)
        self._build_learner(self.reward)
        self.stagnation = StagnationDetector(cfg.window, cfg.slope_eps, cfg.level)
        self.last_failure: EpisodeLog | None = None

    def _refine(self) -> None:
        """Step 4: critic diagnosis of the latest failure, then a rewritten program."""
        frames, summary = failure_evidence(self.task, self.last_failure, self.cfg.critic_frames)
        diagnosis = critic_diagnosis(self.task, self.ctx, frames, summary)
        accepted = self.reward.refine(diagnosis)
        self.ctx.event("stagnation", eta=self.stagnation.eta, diagnosis=diagnosis,
                       accepted=accepted, reward_version=self.reward.version,
                       failed_episode_seed=self.last_failure.seed)

    def _after_episode(self, episode: EpisodeLog) -> None:
        """Step 4's trigger: remember the latest failure; refine when success stagnates."""
        if not episode.success:
            self.last_failure = episode
        stagnant = self.stagnation.update(float(episode.success))
        if (stagnant and self.last_failure is not None
                and self.reward.version < self.cfg.max_versions):
            self._refine()

    def learn(self, env_steps: int) -> None:
        if self.reward.program is None:
            self.reward.initial()
        self.learner.learn_chunk(env_steps, self._after_episode)
        self.ctx.log("train/reward_version", self.reward.version)

    def state_dict(self) -> dict[str, Any]:
        failure = None if self.last_failure is None else vars(self.last_failure)
        return {**super().state_dict(), "reward": self.reward.state_dict(),
                "stagnation": self.stagnation.state_dict(), "last_failure": failure}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        super().load_state_dict(state)
        self.reward.load_state_dict(state["reward"])
        self.stagnation.load_state_dict(state["stagnation"])
        failure = state["last_failure"]
        self.last_failure = None if failure is None else EpisodeLog(**failure)
