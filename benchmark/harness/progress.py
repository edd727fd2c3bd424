"""Live progress of a sweep: a rich table on a terminal, one line per change elsewhere."""

from __future__ import annotations

import sys
import time
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from benchmark.harness.sweep import RunState


def _fmt_eta(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    seconds = int(seconds)
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def sweep_eta(states: list[RunState], workers: int) -> float | None:
    """Returns the seconds left for the whole sweep at the rates seen so far."""
    rates = [(s.step - (s.first_step or 0)) / max(time.monotonic() - s.started, 1e-9)
             for s in states if s.state == "running" and s.eta_s() is not None]
    if not rates:
        return None
    left = sum(s.total - s.step for s in states if s.state in ("pending", "running"))
    per_worker = sum(rates) / len(rates)
    return left / (per_worker * min(workers, max(len(rates), 1)))


class PlainDisplay:
    """Prints a line whenever a run changes state (for logs, CI and pipes)."""

    def __init__(self, workers: int, stream=None) -> None:
        self.workers = workers
        self.stream = stream or sys.stdout
        self._seen: dict[str, str] = {}

    def start(self, states: list[RunState]) -> None:
        todo = sum(s.state == "pending" for s in states)
        print(f"sweep: {len(states)} runs, {todo} to run, {len(states) - todo} already finished, "
              f"{self.workers} workers", file=self.stream, flush=True)
        self.update(states)

    def update(self, states: list[RunState]) -> None:
        done = sum(s.state in ("finished", "skipped", "failed") for s in states)
        for s in states:
            if self._seen.get(s.label) != s.state:
                self._seen[s.label] = s.state
                if s.state == "pending":
                    continue
                print(f"[{done}/{len(states)}] {s.label}: {s.state} ({s.step}/{s.total} steps)"
                      f" eta {_fmt_eta(sweep_eta(states, self.workers))}",
                      file=self.stream, flush=True)

    def stop(self, states: list[RunState]) -> None:
        self.update(states)


class RichDisplay:
    """A live table of every run: state, steps, ETA."""

    def __init__(self, workers: int) -> None:
        from rich.console import Console
        from rich.live import Live

        self.workers = workers
        self.console = Console()
        self.live = Live(console=self.console, refresh_per_second=4, transient=False)

    def _table(self, states: list[RunState]):
        from rich.table import Table

        done = sum(s.state in ("finished", "skipped", "failed") for s in states)
        table = Table(title=f"sweep: {done}/{len(states)} done, "
                            f"eta {_fmt_eta(sweep_eta(states, self.workers))}")
        for col in ("run", "state", "steps", "eta"):
            table.add_column(col)
        colours = {"running": "cyan", "finished": "green", "skipped": "dim", "failed": "red"}
        for s in states:
            style = colours.get(s.state, "")
            table.add_row(s.label, f"[{style}]{s.state}[/]" if style else s.state,
                          f"{s.step}/{s.total}", _fmt_eta(s.eta_s()))
        return table

    def start(self, states: list[RunState]) -> None:
        self.live.start()
        self.update(states)

    def update(self, states: list[RunState]) -> None:
        self.live.update(self._table(states))

    def stop(self, states: list[RunState]) -> None:
        self.update(states)
        self.live.stop()


def make_display(workers: int, plain: bool = False):
    """Returns a rich display on a terminal and a plain one otherwise (or when asked)."""
    if plain or not sys.stdout.isatty():
        return PlainDisplay(workers)
    return RichDisplay(workers)
