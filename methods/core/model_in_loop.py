"""A foundation model in the control loop: ask for a vector (an action, a waypoint) per state.

Shared by the methods that query a model while acting. The request is a policy or planner
stage's prompt with the observation as JSON, rounded so that prompts (and so cache keys) do
not depend on float noise below the precision a model could use; offline stand-ins read the
same rounded state from ``context``.
An answer is one fenced JSON list of numbers; anything else is a ``ModelAnswerError`` whose
message says what was wrong, for the caller to count and handle without losing the run. An
answer cut off at the length limit is one too, even when what came before the cut reads as a
list: the list may be missing entries, or digits of its last number.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from benchmark.context import RunContext
from benchmark.errors import RsbenchError
from benchmark.fm.prompts import PromptStage, ask_stage, cut_off_phrase
from benchmark.reward_code.extract import fenced_blocks
from envs.base import TaskSpec


class ModelAnswerError(RsbenchError):
    """A model's answer is not the vector that was asked for."""


@dataclass(frozen=True)
class ControlAnswer:
    """One parsed answer and what the call cost."""

    vector: np.ndarray
    latency_s: float
    """The original call's latency as the cache recorded it."""
    cached: bool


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
               frames: Sequence[np.ndarray] = ()) -> ControlAnswer:
    """Asks ``stage`` (a policy or planner stage) for a vector of one of the lengths ``sizes``,
    given the observation and frames.

    Raises:
        ModelAnswerError: the answer could not be read as such a vector, or was cut off.
    """
    state = state_payload(obs, decimals)
    answer = ask_stage(ctx.fm, stage, task, frames, context={"state": state},
                       state=json.dumps(state))
    if answer.cut_off:
        raise ModelAnswerError(f"the answer was {cut_off_phrase(ctx.fm.cfg.max_tokens)} "
                               f"before it ended: {answer.text[-80:]!r}")
    return ControlAnswer(parse_vector(answer.text, sizes), answer.latency_s, answer.cached)
