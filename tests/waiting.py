"""Waiting in tests for what another process does: on the event, never on a tight deadline.

A loaded 2-core machine can stretch any step many times over (issue 28 item 7), so a test
waits for what it needs to see (a file appears, a process exits) for as long as that takes.
The one wall-clock limit left, ``HANG_GUARD_S``, is far above any loaded-machine time: it
only turns a hang into a failure that says what was being waited for.
"""

from __future__ import annotations

import subprocess
import time
from collections.abc import Callable, Sequence
from typing import Any

import pytest

HANG_GUARD_S = 600.0
"""Seconds after which a wait counts as a hang; a loaded machine stays far below it."""


def wait_for(condition: Callable[[], bool], what: str,
             alive: subprocess.Popen | Sequence[subprocess.Popen] = (),
             poll_s: float = 0.02) -> None:
    """Polls ``condition`` until it holds; fails when a process of ``alive`` exits first
    (with its stderr, when piped), or on a hang."""
    procs = [alive] if isinstance(alive, subprocess.Popen) else list(alive)
    guard = time.monotonic() + HANG_GUARD_S
    while not condition():
        for proc in procs:
            if proc.poll() is not None:
                err = proc.stderr.read() if proc.stderr else ""
                pytest.fail(f"waiting for {what}: a process exited first (exit "
                            f"{proc.returncode}); its stderr ends: {str(err)[-2000:]}")
        if time.monotonic() > guard:
            pytest.fail(f"waiting for {what}: still not after {HANG_GUARD_S:.0f} s, a hang "
                        "(the limit is a hang guard, far above a loaded machine's time)")
        time.sleep(poll_s)


def finish(proc: subprocess.Popen, what: str) -> tuple[Any, Any]:
    """Returns ``proc.communicate()``; kills it and fails, naming ``what``, on a hang."""
    try:
        return proc.communicate(timeout=HANG_GUARD_S)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"waiting for {what} to finish: still running after {HANG_GUARD_S:.0f} s, "
                    f"a hang (the limit is a hang guard); its stderr ends: {str(err)[-2000:]}")


def run_command(cmd: Sequence[str], what: str, **kwargs: Any) -> subprocess.CompletedProcess:
    """``subprocess.run(cmd, capture_output=True, text=True)``, failing as ``finish`` does."""
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            **kwargs)
    out, err = finish(proc, what)
    return subprocess.CompletedProcess(proc.args, proc.returncode, out, err)
