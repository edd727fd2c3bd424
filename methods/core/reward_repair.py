"""The repair loop: compile a model's answer, send failures back, keep the previous version.

DESIGN.md section 4: a failed program's message goes back to the coder for a bounded number
of repairs; if none is accepted, the previous reward version stays. Every attempt, accepted
or not, is stored with the run:

- ``save_dir/v{version}_attempt{k}.py``: the extracted code (or, when nothing could be
  extracted, the answer as comments) under a header comment with the outcome;
- ``save_dir/attempts.jsonl``: one JSON line per attempt (version, attempt, category,
  message, accepted, file, answer text), appended in order.

Neither holds a measured time, since a replay must reproduce both byte for byte: the probe's
timings of an accepted attempt depend on the machine's load and go to the run's events as a
``probe_timing`` event.

An answer that was cut off at the length limit (``FMResponse.cut_off``) is never compiled,
though a cut can leave code that parses (``return -d * 1`` of ``return -d * 10.0 + ...``): it
is a refused attempt of category ``cut_off``, saved like the others, and the coder is asked
again, shorter, through the repair stage. Both calls go through the gateway and are recorded,
so a replay takes the same path.

``ask_repair`` errors (e.g. a replay-cache miss in the FM gateway) propagate: a repair that
could not be asked is not a failed attempt, and hiding it would make runs irreproducible.
"""

from __future__ import annotations

import json
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np

from benchmark.floor.fm.gateway import FMGateway, FMResponse
from benchmark.floor.fm.prompts import ask_stage, cut_off_phrase
from benchmark.floor.fm.stages import Example, ExampleInputs, declare_stage
from benchmark.floor.fm.standins import rewrite_program
from benchmark.floor.reward_code.extract import RewardCodeError, extract_code
from benchmark.floor.reward_code.probe import Limits
from benchmark.floor.reward_code.program import RewardProgram, compile_reward
from envs.base import TaskSpec


def example_refusal(inputs: ExampleInputs) -> Example:
    """The refusal ``rsbench fm ask`` sends back: a category and a message, as examples."""
    return Example({"category": "forbidden", "error": "(example) the checker's message"})


REPAIR = declare_stage("repair", "coder", rewrite_program, code=True, program=True,
                       values=("category", "error"), example=example_refusal)
"""A refused program sent back with the sandbox's message (DESIGN.md section 4)."""

CoderAnswer: TypeAlias = str | FMResponse
"""An answer to synthesize: the gateway's response, which says whether the model was cut off,
or plain text, which counts as complete (a program the suite composed, a test's answer)."""


@dataclass(frozen=True)
class Attempt:
    """One answer from the coder and what became of it."""

    index: int
    """0 for the initial answer, k for the k-th repair."""
    text: str
    """The model's answer."""
    code: str | None
    """The extracted code (None when extraction failed)."""
    category: str | None
    """Failure category, None when accepted."""
    message: str
    """The failure message sent back to the model, or a summary of the accepted program."""
    accepted: bool
    """Whether this attempt produced the program in use."""


@dataclass(frozen=True)
class SynthesisResult:
    """The outcome of one synthesis: the program to use and every attempt."""

    program: RewardProgram | None
    """The accepted program, or ``previous`` when every attempt failed."""
    attempts: list[Attempt]
    """Every attempt, in order."""

    @property
    def accepted(self) -> bool:
        """True when one of the attempts was accepted (so ``program`` is new)."""
        return any(a.accepted for a in self.attempts)

    @property
    def all_cut_off(self) -> bool:
        """True when every answer was cut off at the length limit (none could be used)."""
        return all(a.category == "cut_off" for a in self.attempts)


def _header(version: int, attempt: Attempt) -> str:
    outcome = "accepted" if attempt.accepted else f"refused [{attempt.category}]"
    lines = [f"# reward program v{version}, attempt {attempt.index}: {outcome}"]
    lines += [f"#   {line}" for line in attempt.message.splitlines()]
    return "\n".join(lines) + "\n\n"


def _save(save_dir: Path, version: int, attempt: Attempt) -> Path:
    save_dir.mkdir(parents=True, exist_ok=True)
    path = save_dir / f"v{version}_attempt{attempt.index}.py"
    if attempt.code is not None:
        body = attempt.code
    else:  # nothing extractable: keep the answer, commented so the file stays valid Python
        body = "".join(f"# {line}\n" for line in attempt.text.splitlines())
    path.write_text(_header(version, attempt) + body, encoding="utf-8")
    record = {"version": version, "file": path.name, **asdict(attempt)}
    with open(save_dir / "attempts.jsonl", "a", encoding="utf-8") as f:
        f.write(json.dumps(record, sort_keys=True) + "\n")
    return path


def cut_off_error(text: str, task: TaskSpec, max_tokens: int | None) -> RewardCodeError:
    """The refusal of an answer cut off at the length limit, with what code it has (to save)."""
    try:
        code: str | None = extract_code(text, task.reward_signature.function)
    except RewardCodeError:
        code = None
    return RewardCodeError(
        "cut_off", f"your answer was {cut_off_phrase(max_tokens)} before it ended; answer "
        "again, shorter: only the function, no explanation.", code=code)


def _attempt(index: int, answer: CoderAnswer, task: TaskSpec,
             states: dict[str, np.ndarray] | None, limits: Limits | None,
             max_tokens: int | None) -> tuple[Attempt, RewardProgram | None,
                                              RewardCodeError | None]:
    text = answer if isinstance(answer, str) else answer.text
    if not isinstance(answer, str) and answer.cut_off:  # never compiled: it may still parse
        cut = cut_off_error(text, task, max_tokens)
        return Attempt(index, text, cut.code, cut.category, cut.message, False), None, cut
    try:
        program = compile_reward(text, task, states=states, limits=limits)
    except RewardCodeError as exc:
        return Attempt(index, text, exc.code, exc.category, exc.message, False), None, exc
    mode = "batched" if program.batched else "per-sample"
    return Attempt(index, text, program.source, None, f"accepted ({mode})", True), program, None


def synthesize(
    initial: CoderAnswer | Callable[[], CoderAnswer],
    task: TaskSpec,
    ask_repair: Callable[[str, RewardCodeError], CoderAnswer],
    *,
    max_repairs: int = 2,
    previous: RewardProgram | None = None,
    version: int = 1,
    save_dir: Path | None = None,
    log_event: Callable[..., Any] | None = None,
    states: dict[str, np.ndarray] | None = None,
    limits: Limits | None = None,
    max_tokens: int | None = None,
) -> SynthesisResult:
    """Compiles the coder's answer, asking for up to ``max_repairs`` repairs on failure.

    Args:
        initial: the coder's first answer, or a callable that asks for it.
        task: the task the reward program is for.
        ask_repair: called with the failing code (the answer itself when no code could be
            extracted) and the error; returns the coder's next answer. A cut-off answer comes
            back here too, with category ``cut_off``.
        max_repairs: repairs asked for at most, after the initial answer.
        previous: the program in use so far, kept when every attempt fails.
        version: the reward version being synthesized (names the saved files).
        save_dir: where attempts are stored (module docstring); None stores nothing.
        log_event: called as ``log_event("reward_attempt", **fields)`` for each attempt,
            and as ``log_event("probe_timing", **fields)`` after the accepted one (e.g.
            ``RunContext.event``).
        states: recorded probe states (see ``compile_reward``).
        limits: probe and guard limits.
        max_tokens: the answers' length limit, named in the message on a cut-off answer.
    """
    answer = initial() if callable(initial) else initial
    attempts: list[Attempt] = []
    for index in range(max_repairs + 1):
        attempt, program, error = _attempt(index, answer, task, states, limits, max_tokens)
        attempts.append(attempt)
        saved = _save(Path(save_dir), version, attempt) if save_dir is not None else None
        if log_event is not None:
            log_event("reward_attempt", version=version, attempt=index,
                      category=attempt.category, message=attempt.message,
                      accepted=attempt.accepted, file=saved.name if saved else None)
            if program is not None:  # measured, so an event kind that run comparisons leave out
                log_event("probe_timing", version=version, attempt=index,
                          probe_s=program.probe.probe_s, median_ms=program.probe.median_ms)
        if program is not None:
            return SynthesisResult(program, attempts)
        if index == max_repairs:
            break
        assert error is not None  # a failed attempt always carries its error
        answer = ask_repair(error.code if error.code is not None else attempt.text, error)
    return SynthesisResult(previous, attempts)


def gateway_repairer(fm: FMGateway, task: TaskSpec, version: int,
                     role: str = "coder") -> Callable[[str, RewardCodeError], FMResponse]:
    """Returns an ``ask_repair`` that sends the checker's message to the model of ``role``
    (the coder, or a single VLM that writes programs) via the gateway.

    The request is the task's ``repair`` prompt; the offline stand-in coder reads the failing
    code from ``context`` (live models see it in the prompt).
    """
    def ask(code: str, error: RewardCodeError) -> FMResponse:
        context = {"code": code, "version": version, "category": error.category}
        return ask_stage(fm, REPAIR, task, role=role, context=context, code=code,
                         category=error.category, error=error.message)

    return ask
