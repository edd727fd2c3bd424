"""Append-only run logs (train.csv, evals.csv, events.jsonl) that can be rolled back.

A checkpoint records each log's byte length; resuming truncates the logs to those lengths,
so rows written after the last checkpoint (or a half-written row from a SIGKILL) are dropped
and then written again, identically, by the resumed run.
"""

from __future__ import annotations

import csv
import io
import json
import os
from pathlib import Path
from typing import Any

# The files a run writes while it trains; benchmark/harness/run_folder.py names the rest of a
# run folder and imports these.
EVALS = "evals.csv"
"""One row per evaluation: step, episodes, success_rate, return."""
TRAIN = "train.csv"
"""One row per training scalar: step, name, value."""
EVENTS = "events.jsonl"
"""One JSON event a line (reward versions, FM calls, evaluation paths, resumes)."""
REWARD_VERSIONS = "reward_versions"
"""Folder of every reward-program attempt, accepted or not (``RunContext.reward_dir``)."""
CRITIC_FRAMES = "critic_frames"
"""Folder of the frames each refinement showed a model, as small PNGs ``<step>_<i>.png``
(``methods/core/reward_synthesis.py::keep_frames``), for ``rsbench report``."""

EVALS_HEADER = ("step", "episodes", "success_rate", "return")
LATENCY_AWARE_SUCCESS = "latency_aware_success"
"""The extra evals.csv column of a run with ``run.latency_aware`` whose method has a model in
the control loop: the success rate of the same episodes with the model's answers held for
their latency (benchmark/harness/evaluation.py). Other runs' evals.csv have no such column."""
TRAIN_HEADER = ("step", "name", "value")


def read_events(run_dir: Path | str, kind: str | None = None) -> list[dict[str, Any]]:
    """Returns a run folder's events in order (those of ``kind`` only, when given); a
    partial last line, left by a run killed mid-write, is skipped. A folder without the file
    has none."""
    path = Path(run_dir) / EVENTS
    events = []
    for line in path.read_text(encoding="utf-8").splitlines() if path.exists() else ():
        try:
            event = json.loads(line)
        except json.JSONDecodeError:
            continue
        if kind is None or event.get("kind") == kind:
            events.append(event)
    return events


class RunLog:
    """The three append-only logs of one run folder."""

    FILES = (EVALS, TRAIN, EVENTS)

    def __init__(self, run_dir: Path, extra_eval_columns: tuple[str, ...] = ()) -> None:
        self.run_dir = Path(run_dir)
        self.extra_eval_columns = extra_eval_columns
        """Columns after EVALS_HEADER, one value each in every ``eval_row``."""
        self._handles: dict[str, io.TextIOWrapper] = {}

    def open(self, sizes: dict[str, int] | None) -> None:
        """Opens the logs for appending after truncating them to ``sizes`` (None: empty)."""
        self.run_dir.mkdir(parents=True, exist_ok=True)
        for name in self.FILES:
            path = self.run_dir / name
            keep = (sizes or {}).get(name, 0)
            with open(path, "a+b") as f:
                f.truncate(keep)
            self._handles[name] = open(path, "a", newline="", encoding="utf-8")  # noqa: SIM115
        if not (sizes or {}).get(EVALS):
            self._write_csv(EVALS, EVALS_HEADER + self.extra_eval_columns)
        if not (sizes or {}).get(TRAIN):
            self._write_csv(TRAIN, TRAIN_HEADER)

    def _write_csv(self, name: str, row: tuple[Any, ...]) -> None:
        buf = io.StringIO()
        csv.writer(buf, lineterminator="\n").writerow(row)
        self._handles[name].write(buf.getvalue())

    def eval_row(self, step: int, episodes: int, success_rate: float, ret: float,
                 extra: tuple[float, ...] = ()) -> None:
        """Appends one evaluation to evals.csv (``extra``: the ``extra_eval_columns``)."""
        if len(extra) != len(self.extra_eval_columns):
            raise ValueError(f"evals.csv has columns {self.extra_eval_columns} after "
                             f"{EVALS_HEADER}, got {len(extra)} values for them")
        self._write_csv(EVALS, (step, episodes, repr(float(success_rate)), repr(float(ret)),
                                *(repr(float(x)) for x in extra)))

    def train_row(self, step: int, name: str, value: float) -> None:
        """Appends one training scalar to train.csv."""
        self._write_csv(TRAIN, (step, name, repr(float(value))))

    def event(self, step: int, kind: str, data: dict[str, Any]) -> None:
        """Appends one event to events.jsonl."""
        record = {"step": step, "kind": kind, **data}
        self._handles[EVENTS].write(json.dumps(record, sort_keys=True, default=str) + "\n")

    def sync(self) -> dict[str, int]:
        """Flushes every log to disk and returns their byte lengths (for the checkpoint)."""
        sizes = {}
        for name, handle in self._handles.items():
            handle.flush()
            os.fsync(handle.fileno())
            sizes[name] = handle.tell()
        return sizes

    def close(self) -> None:
        """Flushes and closes the logs."""
        for handle in self._handles.values():
            handle.flush()
            handle.close()
        self._handles.clear()
