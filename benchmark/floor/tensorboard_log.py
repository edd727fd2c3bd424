"""A run folder's TensorBoard event file, rewritten from its logs (train.csv, evals.csv,
events.jsonl), so ``tensorboard --logdir results/runs`` shows every run.

The CSVs stay the record; the event file is derived from them and holds nothing else, so it
is the same bytes whenever the logs are: its wall times are the steps (seconds after the
epoch), never the clock, and its name is fixed. A run that was interrupted and resumed then
leaves the same folder as one that was not. TensorBoard keeps scalars as float32; the exact
values are the CSVs'.
"""

from __future__ import annotations

import csv
import io
import os
from pathlib import Path
from typing import NamedTuple

from tensorboard.compat.proto.event_pb2 import Event
from tensorboard.compat.proto.summary_pb2 import Summary
from tensorboard.compat.proto.tensor_pb2 import TensorProto
from tensorboard.compat.proto.tensor_shape_pb2 import TensorShapeProto
from tensorboard.compat.proto.types_pb2 import DT_STRING
from tensorboard.plugins.text.metadata import create_summary_metadata
from tensorboard.summary.writer.record_writer import RecordWriter

from benchmark.floor.errors import RunError
from benchmark.floor.runlog import EVALS, TRAIN, TRAIN_HEADER, read_events

TENSORBOARD = "tensorboard"
"""The folder of a run's TensorBoard event file."""
EVENT_FILE = "events.out.tfevents.rsbench"
"""The event file's name: fixed (TensorBoard's own writer puts the clock and host in it) and
holding "tfevents", which is how TensorBoard finds event files."""
REWARD_VERSION_TAG = "reward_version"
"""The text tag of each accepted reward program ("v2 (refine)")."""
EVAL_PREFIX = "eval/"
"""Tag prefix of an evals.csv column (train.csv names carry their own ``train/``)."""
FILE_VERSION = "brain.Event:2"
"""The event-file format version; with 2, TensorBoard's loader purges data only on a
restart marker, never because of a step that goes back."""


class Scalar(NamedTuple):
    """One scalar of a run's logs, as TensorBoard shows it."""

    step: int
    """Environment step of the row."""
    tag: str
    """``train/<name>`` or ``eval/<column>``."""
    value: float
    """The CSV's value."""


def _complete_rows(path: Path) -> list[list[str]]:
    """Returns a CSV's rows, header first; a partial last line (a run killed mid-write, whose
    resume writes it again) is left out, as ``read_events`` leaves one out. No file: none."""
    if not path.exists():
        return []
    text = path.read_text(encoding="utf-8")
    lines = text.split("\n")[:-1]  # what follows the last newline is not a complete row
    return list(csv.reader(lines))


def _scalar(path: Path, line: int, step: str, tag: str, value: str) -> Scalar:
    try:
        return Scalar(int(step), tag, float(value))
    except ValueError:
        raise RunError(f"{path} line {line}: step {step!r} or value {value!r} of {tag} is not "
                       "a number; the log is damaged: move the run folder aside and run it "
                       "again") from None


def read_scalars(run_dir: Path | str) -> list[Scalar]:
    """Returns every scalar of a run's train.csv, then of its evals.csv, in file order.

    Raises:
        RunError: a log's header or a row cannot be read (naming the file and line).
    """
    run_dir = Path(run_dir)
    scalars = []
    train = _complete_rows(run_dir / TRAIN)
    if train and tuple(train[0]) != TRAIN_HEADER:
        raise RunError(f"{run_dir / TRAIN} has header {train[0]}, not {list(TRAIN_HEADER)}; "
                       "it is not a train log of this benchmark")
    for line, row in enumerate(train[1:], start=2):
        if len(row) != len(TRAIN_HEADER):
            raise RunError(f"{run_dir / TRAIN} line {line} has {len(row)} fields, not 3; the "
                           "log is damaged: move the run folder aside and run it again")
        scalars.append(_scalar(run_dir / TRAIN, line, row[0], row[1], row[2]))
    evals = _complete_rows(run_dir / EVALS)
    if evals and evals[0][:1] != ["step"]:
        raise RunError(f"{run_dir / EVALS} has header {evals[0]}, whose first column is not "
                       "'step'; it is not an evaluation log of this benchmark")
    columns = evals[0][1:] if evals else []
    for line, row in enumerate(evals[1:], start=2):
        if len(row) != len(columns) + 1:
            raise RunError(f"{run_dir / EVALS} line {line} has {len(row)} fields, not "
                           f"{len(columns) + 1}; the log is damaged: move the run folder "
                           "aside and run it again")
        scalars += [_scalar(run_dir / EVALS, line, row[0], EVAL_PREFIX + column, value)
                    for column, value in zip(columns, row[1:])]
    return scalars


def read_reward_versions(run_dir: Path | str) -> list[tuple[int, str]]:
    """Returns (step, "v<version> (<reason>)") for each reward_version event of a run."""
    return [(int(e["step"]), f"v{e.get('version')} ({e.get('reason')})")
            for e in read_events(run_dir, REWARD_VERSION_TAG)]


class Written(NamedTuple):
    """What ``write_tensorboard`` wrote."""

    path: Path
    """The event file."""
    scalars: int
    """Scalars in it (one per train.csv row, one per evals.csv row and column)."""
    reward_versions: int
    """Reward-version texts in it."""


def _text_summary(tag: str, text: str) -> Summary:
    # The text plugin reads a scalar DT_STRING tensor under its own plugin metadata, as
    # tensorboard.plugins.text.summary_v2.text_pb writes it (that module loads tf2 compat).
    tensor = TensorProto(dtype=DT_STRING, tensor_shape=TensorShapeProto(),
                         string_val=[text.encode("utf-8")])
    metadata = create_summary_metadata(display_name=None, description=None)
    return Summary(value=[Summary.Value(tag=tag, tensor=tensor, metadata=metadata)])


def encode_events(scalars: list[Scalar], texts: list[tuple[int, str]]) -> bytes:
    """Returns the bytes of an event file holding ``scalars`` and the ``texts`` (step, text)
    under ``reward_version``, in step order (a stable sort: ties keep their order)."""
    events = [Event(step=s.step, wall_time=float(s.step),
                    summary=Summary(value=[Summary.Value(tag=s.tag, simple_value=s.value)]))
              for s in scalars]
    events += [Event(step=step, wall_time=float(step),
                     summary=_text_summary(REWARD_VERSION_TAG, text)) for step, text in texts]
    events.sort(key=lambda e: e.step)
    buf = io.BytesIO()
    records = RecordWriter(buf)  # TFRecord framing: length, masked CRC32C, data, CRC32C
    records.write(Event(wall_time=0.0, file_version=FILE_VERSION).SerializeToString())
    for event in events:
        records.write(event.SerializeToString())
    return buf.getvalue()


def _replace(path: Path, data: bytes) -> None:
    # benchmark/harness/run_folder.py's convention, <name>.tmp<pid> (the floor cannot import
    # the harness), so a resumed run's remove_leftovers deletes one a kill left behind; the
    # name lacks "tfevents", so TensorBoard never reads a half-written file.
    tmp = path.with_name(f"events.rsbench.tmp{os.getpid()}")
    try:
        with open(tmp, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def write_tensorboard(run_dir: Path | str) -> Written:
    """(Re)writes ``<run_dir>/tensorboard/events.out.tfevents.rsbench`` from the run's logs,
    atomically, and returns its path and what it holds.

    Call it after the logs are flushed (``RunLog.sync``): it reads them from disk.

    Raises:
        RunError: a log cannot be read (``read_scalars``).
    """
    run_dir = Path(run_dir)
    scalars, texts = read_scalars(run_dir), read_reward_versions(run_dir)
    folder = run_dir / TENSORBOARD
    folder.mkdir(exist_ok=True)
    path = folder / EVENT_FILE
    _replace(path, encode_events(scalars, texts))
    return Written(path, len(scalars), len(texts))
