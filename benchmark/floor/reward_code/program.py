"""The entry point (``compile_reward``) and accepted programs with their runtime guard.

``compile_reward`` runs the whole pipeline of DESIGN.md section 4, "Reward programs":
extract -> parse -> static checks -> compile with restricted builtins and the facades as
globals -> signature check -> probe in a confined child -> ``RewardProgram``.

An accepted program then runs **in the training process** (a child per batch would cost more
than the reward itself). The runtime guard around each call:

- copies the inputs, so the program cannot edit the replay buffer's arrays;
- silences numpy floating-point warnings (bad values are counted instead);
- stops a call after ``Limits.call_timeout_s`` with a SIGALRM timer, when it is called from
  the main thread and nobody else uses SIGALRM (pure-Python endless loops; a single long
  numpy call finishes before the timer can interrupt it);
- replaces every NaN, inf or |r| > ``Limits.magnitude`` entry with the **fallback**, the
  lowest reward the program gave on the probe states. That value is fixed at compile time
  (rewards stay a deterministic function of the inputs), lies in the program's own scale,
  and never rewards an undefined state more than the worst state the probe saw. Replaced
  entries are counted in ``non_finite_count``;
- when the call raises, times out or returns the wrong shape, returns the fallback for the
  whole batch, counts it in ``failed_calls`` and keeps the message in ``last_error``. After
  ``Limits.max_consecutive_failures`` failed batches in a row the program is **disabled**
  (a RuntimeWarning says so): it returns the fallback without being called, so a broken
  program cannot slow training down; methods should check ``disabled`` and ask for a repair.
"""

from __future__ import annotations

import contextlib
import signal
import threading
import warnings
from collections.abc import Iterator
from pathlib import Path
from types import FrameType
from typing import Any

import numpy as np

from benchmark.floor.reward_code.checks import check_program, check_signature, parse_program
from benchmark.floor.reward_code.extract import RewardCodeError, extract_code
from benchmark.floor.reward_code.facade import (
    compile_program,
    describe_exception,
    evaluate,
    load_function,
)
from benchmark.floor.reward_code.probe import Limits, ProbeReport, run_probe
from benchmark.floor.reward_code.signature import RewardSignature, RewardTask

_ANSWER_TO_CODE = 5  # an answer may hold this many times the code limit (prose, drafts)


class _CallTimeout(Exception):
    """Raised inside a program call by the guard's timer."""


@contextlib.contextmanager
def _time_limit(seconds: float | None) -> Iterator[None]:
    """Interrupts the body after ``seconds`` when that can be done safely (module docstring)."""
    usable = (
        seconds is not None
        and seconds > 0
        and threading.current_thread() is threading.main_thread()
        and signal.getsignal(signal.SIGALRM) in (signal.SIG_DFL, signal.SIG_IGN, None)
    )
    if not usable or seconds is None:
        yield
        return

    def _expire(signum: int, frame: FrameType | None) -> None:
        raise _CallTimeout(f"the call took longer than {seconds:g} s")

    previous = signal.signal(signal.SIGALRM, _expire)
    signal.setitimer(signal.ITIMER_REAL, seconds)
    try:
        yield
    finally:
        signal.setitimer(signal.ITIMER_REAL, 0)
        signal.signal(signal.SIGALRM, previous)


class RewardProgram:
    """An accepted reward program, callable on batches: ``program(achieved, subgoal, goal)``.

    Attributes:
        text: the model's original answer.
        source: the extracted code that runs.
        signature: the task's reward signature.
        probe: what the probe measured (``batched``, timings, fallback).
        limits: the limits it was probed under (the guard uses them too).
        fallback: the value that replaces bad rewards (module docstring).
        calls: batches evaluated.
        non_finite_count: reward entries replaced because they were NaN, inf or too large.
        failed_calls: batches replaced whole because the call failed.
        last_error: the message of the latest failed call, or None.
        disabled: True once the program failed too many batches in a row.
    """

    def __init__(self, *, text: str, source: str, signature: RewardSignature, function: Any,
                 api: Any, probe: ProbeReport, limits: Limits) -> None:
        self.text = text
        self.source = source
        self.signature = signature
        self.probe = probe
        self.limits = limits
        self.fallback = float(np.clip(probe.fallback, -limits.magnitude, limits.magnitude))
        self.calls = 0
        self.non_finite_count = 0
        self.failed_calls = 0
        self.last_error: str | None = None
        self.disabled = False
        self._function = function
        self._api = api  # one API instance per program, bound in as the last argument
        self._failures_in_a_row = 0

    @property
    def batched(self) -> bool:
        """True when the program handles whole batches; False when it is called per row."""
        return self.probe.batched

    def __call__(self, *arrays: np.ndarray) -> np.ndarray:
        """Returns float64 rewards of shape (N,) for batches of the signature's array args."""
        names = self.signature.array_args
        if len(arrays) != len(names):
            raise TypeError(f"a reward program takes {len(names)} arrays ({', '.join(names)}), "
                            f"got {len(arrays)}")
        n = len(arrays[0])
        self.calls += 1
        if self.disabled or n == 0:
            return np.full(n, self.fallback)
        try:
            with _time_limit(self.limits.call_timeout_s), np.errstate(all="ignore"):
                rewards = evaluate(self._function, arrays, self._api, self.batched)
        except RewardCodeError as exc:
            return self._failed(n, exc.message)
        except Exception as exc:  # the program's own error: contained, counted, reported
            return self._failed(n, describe_exception(exc, self.source))
        self._failures_in_a_row = 0
        bad = ~np.isfinite(rewards) | (np.abs(rewards) > self.limits.magnitude)
        if bad.any():
            self.non_finite_count += int(bad.sum())
            rewards[bad] = self.fallback
        return rewards

    def _failed(self, n: int, message: str) -> np.ndarray:
        self.failed_calls += 1
        self._failures_in_a_row += 1
        self.last_error = message
        if self._failures_in_a_row >= self.limits.max_consecutive_failures:
            self.disabled = True
            warnings.warn(
                f"reward program disabled after {self._failures_in_a_row} failed batches in a "
                f"row; it now returns {self.fallback:g}. Last error: {message}",
                RuntimeWarning,
                stacklevel=3,
            )
        return np.full(n, self.fallback)

    def stats(self) -> dict[str, Any]:
        """Returns the guard's counters and the probe's measurements (for logs)."""
        return {
            "batched": self.batched, "calls": self.calls,
            "non_finite_count": self.non_finite_count, "failed_calls": self.failed_calls,
            "disabled": self.disabled, "fallback": self.fallback,
            "probe_s": self.probe.probe_s, "median_ms": self.probe.median_ms,
        }

    def __repr__(self) -> str:
        mode = "batched" if self.batched else "per-sample"
        return f"<RewardProgram {self.signature.function} ({mode}, {len(self.source)} chars)>"


def _probe_states(task: RewardTask, states: dict[str, np.ndarray] | None,
                  limits: Limits) -> dict[str, np.ndarray]:
    names = task.reward_signature.array_args
    if states is None:
        if task.sample_reward_inputs is None:
            raise ValueError(f"task '{task.name}' has no sample_reward_inputs; pass recorded "
                             "states to compile_reward")
        states = task.sample_reward_inputs(limits.probe_batch, np.random.default_rng(limits.seed))
    missing = [name for name in names if name not in states]
    if missing:
        raise ValueError(f"probe states lack {missing}; they need {list(names)}")
    arrays = {name: np.asarray(states[name]) for name in names}
    lengths = {len(a) if a.ndim else 0 for a in arrays.values()}
    if len(lengths) != 1 or 0 in lengths:
        raise ValueError(f"probe states need one leading dimension N >= 1, got {lengths}")
    return arrays


def compile_reward(text: str, task: RewardTask, states: dict[str, np.ndarray] | None = None,
                   limits: Limits | None = None) -> RewardProgram:
    """Turns a model's answer into an accepted, guarded reward program.

    Args:
        text: the model's answer (prose and fenced code, or bare code).
        task: the task whose ``reward_signature`` and ``reward_api`` the program uses.
        states: recorded probe inputs, one array per signature array arg with leading
            dimension N; None draws ``limits.probe_batch`` rows with
            ``task.sample_reward_inputs`` from a generator seeded with ``limits.seed``.
        limits: probe and guard limits (defaults: ``Limits()``).

    Raises:
        RewardCodeError: the program cannot be used; ``category`` says why and ``message``
            is written for the model that wrote it.
    """
    limits = limits or Limits()
    signature = task.reward_signature
    if len(text) > _ANSWER_TO_CODE * limits.max_code_chars:  # bounds extraction's parsing work
        raise RewardCodeError("forbidden", f"the answer is {len(text)} characters long; reward "
                                           f"code may be at most {limits.max_code_chars}.")
    code = extract_code(text, signature.function)
    tree = parse_program(code, limits.max_code_chars)
    api = task.reward_api()
    check_program(tree, code, api)
    check_signature(tree, signature, code)
    code_obj = compile_program(tree, code)
    report = run_probe(code_obj, code, signature, api, _probe_states(task, states, limits), limits)
    try:
        # The module body already ran in the probe child, within its limits; it has no inputs,
        # so it does the same here.
        function = load_function(code_obj, signature)
    except RewardCodeError as exc:
        raise RewardCodeError(exc.category, exc.message, code=code) from None
    except Exception as exc:
        raise RewardCodeError("runtime", describe_exception(exc, code), code=code) from None
    return RewardProgram(text=text, source=code, signature=signature, function=function,
                         api=api, probe=report, limits=limits)


def check_file(path: str | Path, task: RewardTask,
               limits: Limits | None = None) -> tuple[bool, str | None, str]:
    """Checks a reward program file (code or a saved model answer), for ``rsbench reward check``.

    Returns:
        ``(ok, category, message)``: category is None when the program is accepted; the
        message says what was wrong, or how the accepted program runs.
    """
    text = Path(path).read_text(encoding="utf-8")
    try:
        program = compile_reward(text, task, limits=limits)
    except RewardCodeError as exc:
        return False, exc.category, exc.message
    probe = program.probe
    mode = "batched" if program.batched else "per-sample (the harness calls it row by row)"
    return True, None, (
        f"accepted: {mode}; probe took {probe.probe_s * 1e3:.0f} ms; one call on "
        f"{probe.timing_batch} rows takes {probe.median_ms:.3f} ms (median)"
    )
