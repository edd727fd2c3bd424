"""The high level's synthesized reward program: asked for, checked, versioned, refined.

Every model call goes through the run's FM gateway (``ctx.fm``) and every program through
the sandbox (benchmark/reward_code), with up to ``max_repairs`` repairs; each attempt is saved
under the run's ``reward_versions/``. Shared by the methods that synthesize high-level
rewards; ``FeedbackLoop`` is the event trigger and refinement of DESIGN.md section 1, step 4.

An answer cut off at the length limit is never used as a complete one: a program's goes back
to the model through the repair stage (methods/core/reward_repair.py), and a cut-off critic
diagnosis is dropped, so that stagnation asks for no refinement (the event says why).
"""

from __future__ import annotations

import ast
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np
from PIL import Image as PILImage

from benchmark.floor.context import RunContext
from benchmark.floor.errors import RunError
from benchmark.floor.fm.prompts import all_cut_off_message, ask_stage
from benchmark.floor.fm.request import Frame, Image
from benchmark.floor.fm.stages import Example, ExampleInputs, PromptStage, declare_stage
from benchmark.floor.fm.standins import describe_frames, refine_program, write_first_program
from benchmark.floor.ranges import Range, check_ranges
from benchmark.floor.reward_code import RewardCodeError, compile_reward, extract_code
from benchmark.floor.runlog import CRITIC_FRAMES
from envs.base import SubgoalSpace, TaskSpec, record_episode
from methods.core.hierarchy import EpisodeLog
from methods.core.reward_repair import CoderAnswer, SynthesisResult, gateway_repairer, synthesize
from methods.core.stagnation import StagnationDetector


def example_diagnosis(inputs: ExampleInputs) -> Example:
    """The diagnosis ``rsbench fm ask`` sends for a refinement: the user's, else the critic's
    answer about the frames."""
    diagnosis = inputs.diagnosis or inputs.answer(
        CRITIC, "the critic's diagnosis the refine prompt needs")
    return Example({"diagnosis": diagnosis}, {"diagnosis": diagnosis})


INITIAL = declare_stage("initial", "coder", write_first_program, code=True, version_one=True)
"""Version 1 of the program, from the instruction and the reward API (DESIGN.md step 1)."""
REFINE = declare_stage("refine", "coder", refine_program, code=True, program=True,
                       values=("diagnosis",), example=example_diagnosis)
"""Version m+1, from the current program and the critic's diagnosis (step 4)."""
CRITIC = declare_stage("critic", "critic", describe_frames, frames=True)
"""The critic's diagnosis of a failed episode's frames (step 4)."""


@dataclass(frozen=True)
class FeedbackConfig:
    """The ``feedback`` part of a refining method's config: the event trigger and refinement
    (``FeedbackLoop``)."""

    window: Annotated[int, Range(ge=2, note="a slope needs two averages")] = 20
    """Episodes in the moving average eta_w of training success."""
    slope_eps: Annotated[float, Range(ge=0)] = 0.002
    """|slope| of eta_w (per episode) under which training counts as stagnating."""
    level: Annotated[float, Range(ge=0, le=1)] = 0.6
    """eta_w under which a stagnation triggers a refinement."""
    max_versions: Annotated[int, Range(ge=1)] = 5
    """Most reward versions a run may reach (version 1 included)."""
    critic_frames: Annotated[int, Range(ge=1)] = 4
    """Frames of the failed episode shown to the critic."""

    def __post_init__(self) -> None:
        check_ranges(self)


def _program_shape(code: str) -> str | None:
    """The program as Python parses it, docstrings and comments left out (two programs that
    differ only there compute the same reward); None where it does not parse."""
    try:
        tree = ast.parse(code)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return None
    for node in ast.walk(tree):
        body = getattr(node, "body", None)
        if not isinstance(body, list) or not body:
            continue
        first = body[0]
        if (isinstance(first, ast.Expr) and isinstance(first.value, ast.Constant)
                and isinstance(first.value.value, str)):
            node.body = body[1:] or [ast.Pass()]  # type: ignore[attr-defined]
    return ast.dump(tree)


def _repeats(text: str, current: str, task: TaskSpec) -> bool:
    """Whether an answer's program is the current one again (up to docstrings and comments)."""
    try:
        code = extract_code(text, task.reward_signature.function)
    except RewardCodeError:
        return False
    shape = _program_shape(code)
    return shape is not None and shape == _program_shape(current)


class RewardSynthesizer:
    """The current reward program and its versions (1, 2, ...)."""

    def __init__(self, task: TaskSpec, ctx: RunContext, max_repairs: int,
                 role: str = "coder", space: SubgoalSpace | None = None) -> None:
        self.task, self.ctx, self.max_repairs = task, ctx, max_repairs
        self.role = role
        """The FM role that writes and repairs programs (``critic``: the single VLM)."""
        self.space = space
        """The learner's subgoal space, which the prompts describe (None: the task's)."""
        self.program: Any = None
        self.version = 0
        self.sources: list[str] = []

    def _synthesize(self, answer: CoderAnswer, version: int) -> SynthesisResult:
        repairer = gateway_repairer(self.ctx.fm, self.task, version, self.role)
        return synthesize(answer, self.task, repairer,
                          max_repairs=self.max_repairs, previous=self.program, version=version,
                          save_dir=self.ctx.reward_dir,
                          log_event=self.ctx.event, max_tokens=self.ctx.fm.cfg.max_tokens)

    def _accept(self, program: Any, reason: str) -> None:
        self.program, self.version = program, self.version + 1
        self.sources.append(program.source)
        self.ctx.event("reward_version", version=self.version, reason=reason,
                       batched=program.batched)

    def initial(self) -> None:
        """Asks the coder for version 1 from the instruction and the reward API."""
        answer = ask_stage(self.ctx.fm, INITIAL, self.task, role=self.role,
                           context={"version": 1}, space=self.space)
        result = self._synthesize(answer, 1)
        if result.program is None and result.all_cut_off:
            why = all_cut_off_message(len(result.attempts), self.ctx.fm.cfg.max_tokens)
            raise RunError(f"no initial reward program: {why}; see {self.ctx.reward_dir}")
        if result.program is None:
            raise RunError(f"no initial reward program was accepted after {self.max_repairs} "
                           f"repairs; see {self.ctx.reward_dir}")
        self._accept(result.program, "initial")

    def refine(self, diagnosis: str, frames: Sequence[Image] = (),
               stage: PromptStage | None = None, **values: Any) -> bool:
        """Asks for version m+1 answering ``diagnosis``; returns whether it was accepted.

        A ``stage`` other than ``refine`` (a single VLM's, see ``FeedbackLoop``) sends the
        frames to the model of ``role``, which diagnoses and writes the program in one answer;
        ``diagnosis`` is then unused. ``values`` fill that stage's own placeholders (eureka's
        ``statistics``). An answer that repeats the current program is no new version:
        version m stays, and a ``reward_kept`` event says so.
        """
        stage = stage or REFINE
        current, nxt = self.sources[-1], self.version + 1
        # Only values the prompt states, for the offline stand-ins to read.
        context: dict[str, Any] = {"version": nxt, "program": current, "diagnosis": diagnosis}
        if stage.frames:
            keep_frames(self.ctx, frames)
        answer = ask_stage(self.ctx.fm, stage, self.task, frames if stage.frames else (),
                           role=self.role, context=context, space=self.space,
                           program=current.strip(),
                           version=self.version, next_version=nxt, diagnosis=diagnosis,
                           n_frames=len(frames), **values)
        if not answer.cut_off and _repeats(answer.text, current, self.task):
            self.ctx.event("reward_kept", version=self.version,
                           reason=f"the answer repeats version {self.version}")
            return False
        result = self._synthesize(answer, nxt)
        if (result.accepted and result.program is not None
                and _program_shape(result.program.source) == _program_shape(current)):
            # A repair that wrote the current program again: still no new version.
            self.ctx.event("reward_kept", version=self.version,
                           reason=f"the repaired answer repeats version {self.version}")
            return False
        if result.accepted:
            self._accept(result.program, stage.name)
        elif result.all_cut_off:  # version m stays; say why in one place
            self.ctx.event("reward_kept", version=self.version, reason=all_cut_off_message(
                len(result.attempts), self.ctx.fm.cfg.max_tokens))
        return result.accepted

    def __call__(self, next_achieved: np.ndarray, subgoal: np.ndarray, goal: np.ndarray,
                 env_return: np.ndarray) -> np.ndarray:
        """High-level rewards of a batch under the current version (runtime-guarded)."""
        return np.asarray(self.program(next_achieved, subgoal, goal), dtype=np.float32)

    def state_dict(self) -> dict[str, Any]:
        return {"sources": list(self.sources)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Recompiles the version in force (compilation and probing are deterministic)."""
        self.sources = list(state["sources"])
        self.version = len(self.sources)
        self.program = compile_reward(self.sources[-1], self.task) if self.sources else None


def failure_frames(task: TaskSpec, episode: EpisodeLog, n_frames: int) -> list[Frame]:
    """Replays a training episode (same seed, same actions) with rendering, for the critic;
    the frames are keyed by that seed and those actions, not by their pixels.

    Rendering only the episodes the critic sees keeps training free of rendering cost.
    """
    actions = iter(episode.actions)
    return record_episode(task, lambda obs: next(actions), episode.seed,
                          n_frames=n_frames).keyed_frames()


KEPT_FRAME_PX = 128
"""Width and height of the frames a run keeps of each refinement (for its report)."""


def keep_frames(ctx: RunContext, frames: Sequence[Image]) -> None:
    """Writes the frames a model is about to be shown as small PNGs under the run folder's
    ``critic_frames/`` (``<step>_<i>.png``), so the run's report shows what it saw."""
    folder = ctx.run_dir / CRITIC_FRAMES
    folder.mkdir(parents=True, exist_ok=True)
    for i, frame in enumerate(frames):
        pixels = frame.pixels if isinstance(frame, Frame) else frame
        if isinstance(pixels, (bytes, bytearray)):
            (folder / f"{ctx.env_steps}_{i}.png").write_bytes(bytes(pixels))
            continue
        small = PILImage.fromarray(np.asarray(pixels, dtype=np.uint8)).resize(
            (KEPT_FRAME_PX, KEPT_FRAME_PX), PILImage.Resampling.BILINEAR)
        small.save(folder / f"{ctx.env_steps}_{i}.png", format="PNG")


def critic_diagnosis(task: TaskSpec, ctx: RunContext,
                     frames: Sequence[Image]) -> str | None:
    """Asks the critic (a VLM, or the stand-in) why the episode in the frames failed, from the
    frames and the prompt alone; None when its answer was cut off at the length limit (half
    a diagnosis is not used)."""
    keep_frames(ctx, frames)
    answer = ask_stage(ctx.fm, CRITIC, task, frames, n_frames=len(frames))
    return None if answer.cut_off else answer.text.strip()


@dataclass(frozen=True)
class Refinement:
    """What a method's refinement did at one trigger; the ``stagnation`` event records it."""

    accepted: bool
    """Whether a new reward version was accepted."""
    diagnosis: str | None = None
    """The critic's diagnosis the program answered (None: no separate diagnosis)."""
    skipped: str | None = None
    """Why no refinement was asked for (None: one was)."""


Refine = Callable[[EpisodeLog], Refinement]
"""A method's refinement: the latest failed episode -> what came of it (vgrs: a critic's
diagnosis of its frames, then the coder; vlm_only: one VLM; eureka: reward reflection)."""


class FeedbackLoop:
    """The event trigger of DESIGN.md section 1, step 4.

    It remembers the latest failed training episode; when the moving average of training
    success stagnates below the level, the method's own refinement is called with that
    episode (it may rewrite the program, version m -> m+1), and a ``stagnation`` event
    records what came of it.

    Args:
        cfg: the ``feedback`` part of the method's config.
        ctx: the run context.
        reward: the program being refined (its version caps the refinements).
        refine: the method's refinement (see ``Refine``).
    """

    def __init__(self, cfg: FeedbackConfig, ctx: RunContext, reward: RewardSynthesizer,
                 refine: Refine) -> None:
        self.cfg, self.ctx, self.reward, self.refine = cfg, ctx, reward, refine
        self.stagnation = StagnationDetector(cfg.window, cfg.slope_eps, cfg.level)
        self.last_failure: EpisodeLog | None = None

    def _refine(self) -> None:
        """The method's refinement of the latest failure, and its event."""
        assert self.last_failure is not None
        outcome = self.refine(self.last_failure)
        # ``skipped`` only for a skipped refinement, so other events keep their bytes.
        why = {} if outcome.skipped is None else {"skipped": outcome.skipped}
        self.ctx.event("stagnation", eta=self.stagnation.fired_eta,
                       diagnosis=outcome.diagnosis, accepted=outcome.accepted,
                       reward_version=self.reward.version,
                       failed_episode_seed=self.last_failure.seed, **why)

    def after_episode(self, episode: EpisodeLog) -> None:
        """The trigger: remember the latest failure; refine when success stagnates."""
        if not episode.success:
            self.last_failure = episode
        stagnant = self.stagnation.update(float(episode.success))
        if (stagnant and self.last_failure is not None
                and self.reward.version < self.cfg.max_versions):
            self._refine()

    def state_dict(self) -> dict[str, Any]:
        failure = None if self.last_failure is None else vars(self.last_failure)
        return {"stagnation": self.stagnation.state_dict(), "last_failure": failure}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.stagnation.load_state_dict(state["stagnation"])
        failure = state["last_failure"]
        self.last_failure = None if failure is None else EpisodeLog(**failure)
