"""Helpers for tests that compare run folders written in different places or times."""

import json
from pathlib import Path

from benchmark.harness.run_folder import EVENTS

MEASURED_EVENTS = ("timing", "probe_timing")
"""The event kinds that hold measured wall or CPU seconds, which depend on the machine's load:
the runner's ``timing`` (benchmark/harness/runner.py) and the reward probe's
``probe_timing`` (methods/core/reward_repair.py). No other event or file of a run holds one."""


def reproducible_events(run_dir: Path) -> list[dict]:
    """A run's events in order, less those of the MEASURED_EVENTS kinds."""
    events = [json.loads(line) for line in (run_dir / EVENTS).read_text().splitlines()]
    return [e for e in events if e["kind"] not in MEASURED_EVENTS]


