"""Running reward programs: calling conventions, and the probe in a confined child process.

The probe forks a child (``os.fork``: cheap even when the parent has torch loaded, and the
child inherits the compiled program and the reward API without pickling) that:

- moves into its own process group, so the parent can kill anything it might start, and asks
  to be killed if the parent dies (``PR_SET_PDEATHSIG``);
- points stdin/stdout/stderr at /dev/null, keeps only the result pipe (as fd 3), closes
  every other inherited descriptor and sets ``RLIMIT_NOFILE`` to 4: no file, socket or pipe
  can be opened at all;
- sets ``RLIMIT_FSIZE`` 0 (no file can grow), ``RLIMIT_CORE`` 0, ``RLIMIT_AS`` = its size at
  fork + the memory budget (a fork shares the parent's mappings, so the budget is measured
  from there), ``RLIMIT_CPU`` just above the wall-clock limit, and a recursion limit counted
  from the current stack depth;
- runs the checks below and writes one small JSON result to the pipe, then ``os._exit``.

The parent reads the pipe until the wall-clock deadline, then kills the child's process group
and reaps the child, so nothing is left running whatever the program did. A child that dies
without a result is classified by its signal (SIGKILL from the system -> ``memory``, SIGXCPU
-> ``timeout``, other signals -> ``runtime``).

Checks, in order (each failure names its category): the module runs; the function is called
on the probe batch, and if that fails or gives no shape-(N,) output it is called on one
sample (a per-sample program) and then row by row; outputs are finite and within the
magnitude bound (magnitude violations are reported as ``non_finite``, "too large"); a second
call on the same inputs gives identical rewards, and (batched programs) each half of the batch
evaluated alone gives the same rewards (``nondeterministic``: a sample's reward may not
depend on the other rows); the median time on a realistic batch is within the budget.
"""

from __future__ import annotations

import contextlib
import ctypes
import fcntl
import json
import math
import os
import resource
import select
import signal
import sys
import time
import types
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from types import FrameType
from typing import Any, NoReturn

import numpy as np

from benchmark.floor.reward_code.extract import RewardCodeError
from benchmark.floor.reward_code.facade import detect_mode, evaluate, load_function, program_failure
from benchmark.floor.reward_code.signature import RewardSignature

_RESULT_FD = 3
_MAX_RESULT_BYTES = 64 * 1024
_MAX_MESSAGE = 600  # characters of a failure message sent back from the child


@dataclass(frozen=True)
class Limits:
    """Limits and budgets applied to reward programs (probe and runtime guard)."""

    wall_time_s: float = 2.0
    """Wall-clock limit of the whole probe (all calls); the child is killed after it."""
    memory_mb: int = 1024
    """Address space the probe child may add to what it shares with the parent at fork."""
    recursion_depth: int = 200
    """Python frames a program may stack on top of the probe's own."""
    magnitude: float = 1e3
    """Largest |reward| accepted; larger values count as ``non_finite`` ("too large")."""
    probe_batch: int = 1024
    """N of the states drawn with ``task.sample_reward_inputs`` when none are recorded."""
    timing_batch: int = 1024
    """Batch size the time budget applies to (training batches are 1024 in the paper)."""
    timing_repeats: int = 3
    """Timed calls after one warm-up; the median is compared with the budget."""
    time_budget_ms: float = 50.0
    """Median CPU time allowed for one call on ``timing_batch`` rows (else ``too_slow``).
    Measured on a 2-core dev machine: a 3x256 MLP forward+backward at batch 1024 costs ~9 ms
    on one core, a simple per-sample program ~6 ms, a batched one ~0.05 ms. 50 ms refuses
    only programs that would dominate training, with a margin that keeps acceptance
    reproducible on slower or busier machines."""
    seed: int = 0
    """Seed of the generator that draws probe states, so probes are reproducible."""
    max_code_chars: int = 20_000
    """Longest program accepted (longer: ``forbidden``)."""
    call_timeout_s: float | None = 1.0
    """In-process guard: wall-clock limit per training call (None: no limit)."""
    max_consecutive_failures: int = 5
    """In-process guard: failed batches in a row after which the program is disabled."""


@dataclass(frozen=True)
class ProbeReport:
    """What the probe measured on an accepted program."""

    batched: bool
    """True when the program handles a whole batch; False when it is called row by row."""
    fallback: float
    """Lowest reward seen on the probe states; the runtime guard's replacement value."""
    first_call_ms: float
    """Time of the first call on the probe states (includes detection for per-sample code)."""
    median_ms: float
    """Median CPU time of one call on ``timing_batch`` rows."""
    timing_batch: int
    """Rows in the timed batch."""
    n_states: int
    """Rows in the probe states."""
    probe_s: float
    """Wall-clock time of the whole probe, fork to reap, seen from the parent."""


def _sample_text(arrays: list[np.ndarray], names: Sequence[str], i: int) -> str:
    return ", ".join(f"{name}={np.round(a[i], 3).tolist()}" for name, a in zip(names, arrays))


def _check_values(out: np.ndarray, arrays: list[np.ndarray], names: Sequence[str],
                  limits: Limits, code: str) -> None:
    bad = ~np.isfinite(out)
    if bad.any():
        i = int(np.flatnonzero(bad)[0])
        raise RewardCodeError(
            "non_finite",
            f"{int(bad.sum())} of {len(out)} rewards are NaN or infinite; the first is {out[i]} "
            f"for sample {i} ({_sample_text(arrays, names, i)}). Guard divisions, logs and "
            "square roots (e.g. np.maximum(x, 1e-6)).",
            code=code,
        )
    big = np.abs(out) > limits.magnitude
    if big.any():
        i = int(np.flatnonzero(big)[0])
        raise RewardCodeError(
            "non_finite",
            f"rewards are too large: {out[i]:.4g} for sample {i} ({_sample_text(arrays, names, i)}"
            f"); |reward| must stay within {limits.magnitude:g}. Scale the reward down.",
            code=code,
        )


def _check_determinism(fn: Callable[..., Any], arrays: list[np.ndarray], api: Any,
                       batched: bool, out: np.ndarray, code: str) -> None:
    again = evaluate(fn, arrays, api, batched)
    if not np.array_equal(out, again):
        i = int(np.flatnonzero(out != again)[0])
        raise RewardCodeError(
            "nondeterministic",
            f"two calls on the same inputs gave different rewards (sample {i}: {out[i]:.6g} then "
            f"{again[i]:.6g}); the reward must not keep state between calls (mutable default "
            "arguments, module-level lists) or depend on anything but its inputs.",
            code=code,
        )
    half = len(out) // 2
    if not batched or half < 1:
        return
    # Each half alone: whatever a batch statistic (max, mean, rank) picks up lies in one half,
    # so the other half's rewards change.
    for rows in (slice(0, half), slice(half, None)):
        part = evaluate(fn, [a[rows] for a in arrays], api, batched)
        # Not exact: BLAS kernels may round differently for another batch size.
        close = np.isclose(part, out[rows], rtol=1e-6, atol=1e-9)
        if not close.all():
            j = int(np.flatnonzero(~close)[0])
            i = j + (rows.start or 0)
            raise RewardCodeError(
                "nondeterministic",
                f"sample {i}'s reward changed from {out[i]:.6g} to {part[j]:.6g} when half of "
                "the batch was evaluated without the other half: each sample's reward must "
                "depend only on its own row (no normalising, ranking or averaging over the "
                "batch).",
                code=code,
            )


def _time_batch(fn: Callable[..., Any], arrays: list[np.ndarray], api: Any, batched: bool,
                limits: Limits) -> float:
    rows = np.arange(limits.timing_batch) % len(arrays[0])
    batch = [a[rows] for a in arrays]
    evaluate(fn, batch, api, batched)  # warm-up: first-call costs are not the steady state
    times = []
    for _ in range(max(1, limits.timing_repeats)):
        # CPU time, not wall time: a busy machine must not turn an acceptable program into
        # too_slow, or the accepted reward versions of two identical runs could differ
        # (DESIGN.md section 5). The child is alone in its process, so this is its own cost.
        start = time.process_time()
        evaluate(fn, batch, api, batched)
        times.append((time.process_time() - start) * 1e3)
    return float(np.median(times))  # numpy.ma is pre-imported (facade.py) for np.median


def probe_body(code_obj: types.CodeType, code: str, signature: RewardSignature, api: Any,
               states: dict[str, np.ndarray], limits: Limits) -> dict[str, Any]:
    """Runs every probe check in the current process (the child) and returns the result.

    Raises:
        RewardCodeError: the first check that fails.
    """
    try:
        fn = load_function(code_obj, signature)
    except RewardCodeError:
        raise
    except Exception as exc:
        raise program_failure(exc, code, "running the program's top level") from None
    names = signature.array_args
    arrays = [np.asarray(states[name]) for name in names]
    start = time.perf_counter()
    batched, out = detect_mode(fn, arrays, api, code)
    first_ms = (time.perf_counter() - start) * 1e3
    _check_values(out, arrays, names, limits, code)
    try:
        _check_determinism(fn, arrays, api, batched, out, code)
        median_ms = _time_batch(fn, arrays, api, batched, limits)
    except RewardCodeError:
        raise
    except Exception as exc:
        raise program_failure(exc, code, "on a repeated or resized batch") from None
    if median_ms > limits.time_budget_ms:
        how = ("It is called once per sample because it does not handle batches; make it work "
               "on whole (N, D) arrays" if not batched else "Vectorise it: no Python loops over "
               "rows; operate on whole arrays and reduce with axis=-1")
        # The message names the budget, not the measured time: it is saved with the run and
        # sent back to the coder, so a replay must write and ask it again word for word.
        raise RewardCodeError(
            "too_slow",
            f"one call on a batch of {limits.timing_batch} takes more than the budget of "
            f"{limits.time_budget_ms:g} ms of CPU (median). {how}.",
            code=code,
        )
    return {"batched": batched, "fallback": float(out.min()), "first_call_ms": first_ms,
            "median_ms": median_ms, "n_states": len(out)}


# ---------------------------------------------------------------- the confined child


def _vm_size_bytes() -> int:
    with open("/proc/self/status", encoding="ascii") as f:
        for line in f:
            if line.startswith("VmSize:"):
                return int(line.split()[1]) * 1024
    return 0


def _confine(write_fd: int, limits: Limits) -> None:
    """Applies the child's descriptors and limits (module docstring); fd 3 is the result pipe."""
    vm = _vm_size_bytes()
    high = fcntl.fcntl(write_fd, fcntl.F_DUPFD, 10)
    devnull = os.open(os.devnull, os.O_RDWR)
    for fd in (0, 1, 2):
        os.dup2(devnull, fd)
    os.dup2(high, _RESULT_FD)
    for name in os.listdir("/proc/self/fd"):  # every inherited descriptor but 0-3
        if int(name) > _RESULT_FD:
            with contextlib.suppress(OSError):  # e.g. the listing's own, already closed
                os.close(int(name))
    _die_with_parent()
    signal.signal(signal.SIGXFSZ, signal.SIG_IGN)  # a write past the limit fails, not kills
    resource.setrlimit(resource.RLIMIT_NOFILE, (_RESULT_FD + 1, _RESULT_FD + 1))
    resource.setrlimit(resource.RLIMIT_FSIZE, (0, 0))
    resource.setrlimit(resource.RLIMIT_CORE, (0, 0))
    cpu = math.ceil(limits.wall_time_s) + 1
    resource.setrlimit(resource.RLIMIT_CPU, (cpu, cpu + 1))
    budget = vm + limits.memory_mb * 1024 * 1024
    resource.setrlimit(resource.RLIMIT_AS, (budget, budget))
    sys.setrecursionlimit(_stack_depth() + limits.recursion_depth)
    np.seterr(all="ignore")  # NaN/inf are checked explicitly; warnings would only be noise
    warnings.simplefilter("ignore")


def _die_with_parent() -> None:
    """Asks the kernel to SIGKILL the child if the parent dies first (prctl PR_SET_PDEATHSIG),
    so a parent killed mid-probe cannot leave it running; RLIMIT_CPU is the second net."""
    pr_set_pdeathsig = 1  # <linux/prctl.h>
    parent = os.getppid()
    ctypes.CDLL(None, use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    if os.getppid() != parent:  # the parent died before the request took effect
        os._exit(1)


def _stack_depth() -> int:
    frame: FrameType | None = sys._getframe()
    depth = 0
    while frame is not None:
        frame, depth = frame.f_back, depth + 1
    return depth


def _child_main(write_fd: int, run: Callable[[], dict[str, Any]], limits: Limits) -> NoReturn:
    out_fd, status = write_fd, 0
    try:
        os.setpgid(0, 0)
        _confine(write_fd, limits)
        out_fd = _RESULT_FD
        result: dict[str, Any] = {"ok": True, **run()}
    except RewardCodeError as exc:
        result = {"ok": False, "category": exc.category, "message": exc.message}
    except BaseException as exc:  # noqa: BLE001  (the child reports everything, then exits)
        result = {"ok": False, "category": "runtime",
                  "message": f"the probe failed: {type(exc).__name__}: {exc}"}
    try:
        if len(result.get("message", "")) > _MAX_MESSAGE:
            result["message"] = result["message"][:_MAX_MESSAGE] + "..."
        data = memoryview(json.dumps(result).encode())
        while data:
            data = data[os.write(out_fd, data):]
    except BaseException:  # noqa: BLE001
        status = 1
    os._exit(status)


def _collect(pid: int, read_fd: int, deadline: float) -> tuple[bytes, bool]:
    """Reads the child's result until EOF or the deadline; returns (data, timed_out)."""
    chunks: list[bytes] = []
    size = 0
    while size <= _MAX_RESULT_BYTES:
        remaining = deadline - time.monotonic()
        if remaining <= 0:
            return b"".join(chunks), True
        ready, _, _ = select.select([read_fd], [], [], min(remaining, 0.05))
        if ready:
            chunk = os.read(read_fd, 65536)
            if not chunk:
                break  # EOF: the child exited (it never closes the pipe otherwise)
            chunks.append(chunk)
            size += len(chunk)
        elif _exited(pid):
            break  # the child is gone while something it started still holds the pipe
    # Give a child that closed the pipe a moment to finish exiting, so its status is its own.
    while time.monotonic() < deadline and not _exited(pid):
        time.sleep(0.0005)
    return b"".join(chunks), False


def _exited(pid: int) -> bool:
    """True once the child has exited; it stays unreaped (WNOWAIT) so its pid stays ours."""
    try:
        return os.waitid(os.P_PID, pid, os.WEXITED | os.WNOHANG | os.WNOWAIT) is not None
    except ChildProcessError:  # someone else reaped it (e.g. SIGCHLD set to SIG_IGN)
        return True


def _kill_and_reap(pid: int) -> int:
    """Kills the child's process group and the child, reaps it, and returns its wait status."""
    # The child is not reaped yet, so its pid (and so its group id) cannot have been reused.
    for kill in (os.killpg, os.kill):
        with contextlib.suppress(ProcessLookupError, PermissionError):
            kill(pid, signal.SIGKILL)
    try:
        _, status = os.waitpid(pid, 0)
    except ChildProcessError:  # already reaped elsewhere; its status is unknown
        status = 0
    return status


def _died_without_result(status: int, timed_out: bool, limits: Limits) -> RewardCodeError:
    if timed_out:
        return RewardCodeError("timeout", f"the program did not finish within "
                                          f"{limits.wall_time_s:g} s (an endless loop, or far "
                                          "too slow); it must return quickly.")
    if os.WIFSIGNALED(status):
        sig = os.WTERMSIG(status)
        name = signal.Signals(sig).name if sig in signal.Signals.__members__.values() else sig
        if sig == signal.SIGXCPU:
            return RewardCodeError("timeout", "the program used up its CPU time limit.")
        if sig == signal.SIGKILL:
            return RewardCodeError("memory", "the program was killed by the system (SIGKILL), "
                                             "most likely for using too much memory.")
        return RewardCodeError("runtime", f"the program crashed the interpreter ({name}).")
    return RewardCodeError("runtime", f"the probe process exited with code "
                                      f"{os.waitstatus_to_exitcode(status)} without a result.")


def run_probe(code_obj: types.CodeType, code: str, signature: RewardSignature, api: Any,
              states: dict[str, np.ndarray], limits: Limits) -> ProbeReport:
    """Probes a compiled program in a confined child process (module docstring).

    Raises:
        RewardCodeError: the category of the first failed check, or of the child's death.
    """
    started = time.monotonic()
    read_fd, write_fd = os.pipe()
    with warnings.catch_warnings():
        # Python 3.12 warns on fork in a multi-threaded parent (torch); the child only runs
        # numpy code and exits, which is the case fork remains safe for.
        warnings.simplefilter("ignore", DeprecationWarning)
        pid = os.fork()
    if pid == 0:  # the child: never returns into the caller's code
        try:
            _child_main(
                write_fd, lambda: probe_body(code_obj, code, signature, api, states, limits),
                limits,
            )
        finally:
            os._exit(70)
    os.close(write_fd)
    try:
        data, timed_out = _collect(pid, read_fd, started + limits.wall_time_s)
    finally:
        os.close(read_fd)
        status = _kill_and_reap(pid)
    try:
        result = json.loads(data) if data and not timed_out else None
    except ValueError:
        result = None
    if result is None:
        error = _died_without_result(status, timed_out, limits)
        raise RewardCodeError(error.category, error.message, code=code)
    if not result["ok"]:
        raise RewardCodeError(result["category"], result["message"], code=code)
    return ProbeReport(
        batched=bool(result["batched"]), fallback=float(result["fallback"]),
        first_call_ms=float(result["first_call_ms"]), median_ms=float(result["median_ms"]),
        timing_batch=limits.timing_batch, n_states=int(result["n_states"]),
        probe_s=time.monotonic() - started,
    )
