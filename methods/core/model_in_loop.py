"""A foundation model in the control loop: ask for a vector (an action, a waypoint) per state.

Shared by the methods that query a model while acting. The request is a policy or planner
stage's prompt with the observation as JSON, rounded so that prompts (and so cache keys) do
not depend on float noise below the precision a model could use; offline stand-ins read the
same rounded state from ``context``.
An answer is one fenced JSON list of numbers; anything else is a ``ModelAnswerError`` whose
message says what was wrong, for the caller to count and handle without losing the run. An
answer cut off at the length limit is one too, even when what came before the cut reads as a
list: the list may be missing entries, or digits of its last number.

Latency-aware acting (``run.latency_aware``, issue 16) is ``HeldAnswers``: a call's answer
arrives ceil(latency / control period) env steps after it was asked, and until then the last
answer is held, as on a robot whose model is slower than its control loop. The latency is the
call's recorded one (``FMResponse.latency_s``), or ``fm.standin_latency_s`` for an offline
stand-in, whose recorded latency is a Python function's. Answers stay cached by prompt hash,
so a latency-aware evaluation replays as deterministically as the ordinary one.
"""

from __future__ import annotations

import json
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.errors import RsbenchError
from benchmark.floor.fm.backends import is_standin
from benchmark.floor.fm.prompts import ask_stage, cut_off_phrase
from benchmark.floor.fm.request import Image
from benchmark.floor.fm.stages import PromptStage
from benchmark.floor.reward_code.extract import fenced_blocks
from envs.base import SubgoalSpace, TaskSpec


class ModelAnswerError(RsbenchError):
    """A model's answer is not the vector that was asked for."""

    latency_s: float = 0.0
    """The call's recorded latency (set by ``ask_vector``): an unreadable answer took time too."""
    standin: bool = False
    """Whether an offline stand-in gave the answer."""


@dataclass(frozen=True)
class ControlAnswer:
    """One parsed answer and what the call cost."""

    vector: np.ndarray
    latency_s: float
    """The original call's latency as the cache recorded it."""
    cached: bool
    standin: bool = False
    """Whether an offline stand-in answered (its recorded latency is not a model's)."""


def state_payload(obs: dict[str, np.ndarray], decimals: int) -> dict[str, list[float]]:
    """Returns the observation dict as lists of floats rounded to ``decimals`` digits."""
    return {k: np.round(np.asarray(v, dtype=float), decimals).tolist() for k, v in obs.items()}


def parse_vector(text: str, sizes: tuple[int, ...]) -> np.ndarray:
    """Returns the JSON list of finite numbers, of one of the lengths ``sizes``, in
    ``text``'s last fenced block (or the whole text when it has none); raises
    ModelAnswerError otherwise."""
    blocks = fenced_blocks(text)
    body = (blocks[-1][1] if blocks else text).strip()
    try:
        value = json.loads(body)
    except json.JSONDecodeError as exc:
        raise ModelAnswerError(f"the answer is not JSON ({exc.msg} at char {exc.pos}): "
                               f"{body[:80]!r}") from None
    if not isinstance(value, list) or not all(isinstance(v, (int, float))
                                              and not isinstance(v, bool) for v in value):
        raise ModelAnswerError(f"expected a JSON list of numbers, got {body[:80]!r}")
    if len(value) not in sizes:
        want = " or ".join(str(n) for n in sizes)
        raise ModelAnswerError(f"expected {want} numbers, got {len(value)}: {body[:80]!r}")
    vector = np.asarray(value, dtype=float)
    if not np.all(np.isfinite(vector)):
        raise ModelAnswerError(f"the answer has non-finite numbers: {body[:80]!r}")
    return vector


def ask_vector(ctx: RunContext, task: TaskSpec, stage: PromptStage, obs: dict[str, np.ndarray],
               sizes: tuple[int, ...], decimals: int,
               frames: Sequence[Image] = (),
               space: SubgoalSpace | None = None) -> ControlAnswer:
    """Asks ``stage`` (a policy or planner stage) for a vector of one of the lengths ``sizes``,
    given the observation and frames; ``space`` is the learner's subgoal space, which the
    prompt describes (None: the task's).

    Raises:
        ModelAnswerError: the answer could not be read as such a vector, or was cut off.
    """
    state = state_payload(obs, decimals)
    answer = ask_stage(ctx.fm, stage, task, frames, context={"state": state},
                       space=space, state=json.dumps(state))
    standin = is_standin(answer.model)
    try:
        if answer.cut_off:
            raise ModelAnswerError(f"the answer was {cut_off_phrase(ctx.fm.cfg.max_tokens)} "
                                   f"before it ended: {answer.text[-80:]!r}")
        vector = parse_vector(answer.text, sizes)
    except ModelAnswerError as exc:
        exc.latency_s, exc.standin = answer.latency_s, standin
        raise
    return ControlAnswer(vector, answer.latency_s, answer.cached, standin)


@dataclass(frozen=True)
class LatencyClock:
    """What latency-aware acting needs to know besides the answers (set by the harness)."""

    control_period_s: float
    """Seconds one env step stands for (benchmark/harness/evaluation.py ``control_period_s``)."""
    standin_latency_s: float
    """Latency an offline stand-in's call is taken to have (``fm.standin_latency_s``)."""

    def held_steps(self, answer: ControlAnswer) -> int:
        """Returns the env steps ``answer``'s call is in flight: ceil(latency / control
        period), with ``standin_latency_s`` for a stand-in's answer."""
        latency = self.standin_latency_s if answer.standin else answer.latency_s
        # Rounded first, so that float noise (1.0 / 0.04 = 25.000000000000004 in some
        # orders) does not add a step.
        return math.ceil(round(latency / self.control_period_s, 9))


class HeldAnswers:
    """A model in the control loop as a robot runs it: the last answer is held while a call
    is in flight.

    A call is asked for the current state every ``every`` steps (1: cap's policy, every
    step; k: direct_vlm's planner, once a window), or as soon as the call before it returns
    when that took longer. It is in flight for ``clock.held_steps`` env steps, during which
    ``step`` returns the last answer that arrived (before any has in an episode, ``idle`` of
    the episode's first state: holding still); from the step it returns, its answer, for the
    state at which it was asked, is the one applied. With zero latency this is the ordinary
    protocol.
    """

    def __init__(self, clock: LatencyClock, every: int,
                 idle: Callable[[dict[str, np.ndarray]], np.ndarray]) -> None:
        self.clock, self.every, self.idle = clock, every, idle
        self.held: list[int] = []
        """Steps each call was in flight, in order (over every episode)."""
        self.reset()

    def reset(self) -> None:
        """Forgets the episode's answers and any call in flight (a new episode starts)."""
        self.current: np.ndarray | None = None
        self.pending: np.ndarray | None = None
        self.left = 0  # steps until the pending answer arrives
        self.since: int | None = None  # steps since the last call was asked

    def step(self, obs: dict[str, np.ndarray],
             ask: Callable[[dict[str, np.ndarray]], ControlAnswer]) -> np.ndarray:
        """Returns the vector applied at this step, asking ``ask`` when a call is due."""
        if self.current is None:
            self.current = self.idle(obs)
        if self.pending is None and (self.since is None or self.since >= self.every):
            answer = ask(obs)
            steps = self.clock.held_steps(answer)
            self.held.append(steps)
            self.since = 0
            if steps == 0:
                self.current = answer.vector
            else:
                self.pending, self.left = answer.vector, steps
        applied = self.current
        if self.pending is not None:
            self.left -= 1
            if self.left == 0:  # it arrives: applied from the next step on
                self.current, self.pending = self.pending, None
        self.since = (self.since or 0) + 1
        return applied
