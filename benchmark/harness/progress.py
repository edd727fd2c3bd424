"""Live progress of a sweep: a rich table on a terminal, one line per change elsewhere.

The ETA comes from measured step rates, per method: the steps/s of this sweep's runs of the
method (between their first and latest progress report, so a run's start-up is counted
apart), else of its runs found finished on disk (their manifests' timestamps), else the mean
of the measured methods. Each unfinished run needs its steps left at its method's rate (plus
the measured start-up if it has not started); the sweep needs their sum over the workers,
and at least its longest run.
"""

from __future__ import annotations

import statistics
import sys
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    from benchmark.harness.sweep import RunState

ENDED = ("finished", "skipped", "failed")
"""States counted as done (an interrupted run is not: the next sweep resumes it)."""
MAX_FAILED_ROWS = 10
"""Failed runs shown as rows of the live table; more are counted (all are listed at the end)."""
HEARTBEAT_S = 60.0
"""Seconds without a state change after which the plain display prints a progress line."""


def _fmt_eta(seconds: float | None) -> str:
    if seconds is None:
        return "-"
    seconds = int(seconds)
    return f"{seconds // 3600}:{seconds % 3600 // 60:02d}:{seconds % 60:02d}"


def _names(names: list[str], most: int = 4) -> str:
    return ", ".join(names) if len(names) <= most else f"{len(names)} methods"


@dataclass(frozen=True)
class Eta:
    """A sweep's estimated time left and what it rests on."""

    seconds: float | None
    """Seconds left for the sweep (None: no rate measured yet)."""
    per_run: dict[str, float]
    """Seconds left per unfinished run, by its key (the run folder)."""
    rates: dict[str, tuple[float, str]]
    """Measured steps/s by method, and where: "sweep" (this sweep) or "disk" (finished runs)."""
    guessed: tuple[str, ...]
    """Methods with runs left and no rate of their own (the mean of the others is used)."""
    startup_s: float
    """Measured start-up of a run (process start to first report), added to unstarted runs."""

    def basis(self, with_rates: bool = True) -> str:
        """Says what the estimate is based on, e.g. "steps/s of sac 120 (this sweep)"."""
        if not self.rates:
            return "no step rate measured yet"
        names = sorted(self.rates)
        measured = (", ".join(f"{m} {self.rates[m][0]:.3g}" for m in names)
                    if with_rates and len(names) <= 4 else _names(names))
        where = sorted({"this sweep" if w == "sweep" else "finished runs on disk"
                        for _, w in self.rates.values()}, reverse=True)
        text = f"steps/s of {measured} ({' and '.join(where)})"
        if self.guessed:
            text += f"; {_names(list(self.guessed))} not measured yet: their mean"
        return text


def method_rates(states: list[RunState]) -> dict[str, tuple[float, str]]:
    """Returns steps/s by method: this sweep's reports, else finished runs on disk."""
    steps: dict[str, float] = {}
    secs: dict[str, float] = {}
    for s in states:
        if s.first_step is not None and s.step > s.first_step and s.last_at > s.first_at:
            steps[s.method] = steps.get(s.method, 0.0) + s.step - s.first_step
            secs[s.method] = secs.get(s.method, 0.0) + s.last_at - s.first_at
    rates = {m: (steps[m] / secs[m], "sweep") for m in steps}
    disk: dict[str, list[float]] = {}
    for s in states:
        if s.disk_rate is not None and s.method not in rates:
            disk.setdefault(s.method, []).append(s.disk_rate)
    rates.update({m: (statistics.fmean(r), "disk") for m, r in disk.items()})
    return rates


def estimate_eta(states: list[RunState], workers: int, now: float | None = None) -> Eta:
    """Returns the sweep's ETA from measured per-method rates and every run's steps left."""
    now = time.monotonic() if now is None else now
    rates = method_rates(states)
    startups = [s.first_at - s.started for s in states if s.first_step is not None]
    startup = statistics.median(startups) if startups else 0.0
    left = [s for s in states if s.state in ("pending", "running")]
    guessed = tuple(sorted({s.method for s in left} - set(rates)))
    if not rates:
        return Eta(None, {}, {}, guessed, startup)
    mean = statistics.fmean(r for r, _ in rates.values())
    per_run = {}
    for s in left:
        rate = rates[s.method][0] if s.method in rates else mean
        if s.state == "pending":
            wait = startup
        elif s.first_step is None:  # started, not reported yet
            wait = max(startup - (now - s.started), 0.0)
        else:
            wait = 0.0
        per_run[s.key] = wait + max(s.total - s.step, 0) / rate
    total = sum(per_run.values()) / max(workers, 1)
    return Eta(max(total, *per_run.values()) if per_run else 0.0, per_run, rates, guessed,
               startup)


def table_rows(states: list[RunState], eta: Eta) -> list[tuple[str, str, str, str]]:
    """Returns the live table's rows (run, state, steps, eta).

    Running runs and failures always get a row of their own (failures past
    ``MAX_FAILED_ROWS`` are counted); finished, skipped and pending runs are counted.
    """
    rows = [(s.label, s.state, f"{s.step}/{s.total}", _fmt_eta(eta.per_run.get(s.key)))
            for s in states if s.state == "running"]
    failed = [s for s in states if s.state in ("failed", "interrupted")]
    rows += [(s.label, s.state, f"{s.step}/{s.total}", "") for s in failed[:MAX_FAILED_ROWS]]
    if len(failed) > MAX_FAILED_ROWS:
        rows.append((f"{len(failed) - MAX_FAILED_ROWS} more failed or interrupted", "", "", ""))
    done = [f"{n} {name}" for name in ("finished", "skipped")
            if (n := sum(s.state == name for s in states))]
    if done:
        rows.append((", ".join(done), "", "", ""))
    pending = sum(s.state == "pending" for s in states)
    if pending:
        rows.append((f"{pending} pending", "", "", ""))
    return rows


class PlainDisplay:
    """Prints a line whenever a run changes state (for logs, CI and pipes).

    ``describe`` adds text to the line of a run that has just finished or failed (reproduce
    adds its verdict); a minute without a change prints a line of the running runs.
    """

    def __init__(self, workers: int, stream=None, describe=None) -> None:
        self.workers = workers
        self.stream = stream or sys.stdout
        self.describe = describe
        self._seen: dict[str, str] = {}
        self._basis = ""
        self._printed = time.monotonic()

    def _print(self, text: str) -> None:
        print(text, file=self.stream, flush=True)
        self._printed = time.monotonic()

    def start(self, states: list[RunState]) -> None:
        todo = sum(s.state == "pending" for s in states)
        self._print(f"sweep: {len(states)} runs, {todo} to run, {len(states) - todo} already "
                    f"finished, {self.workers} workers")
        self.update(states)

    def update(self, states: list[RunState]) -> None:
        done = sum(s.state in ENDED for s in states)
        eta = estimate_eta(states, self.workers)
        changed = False
        for s in states:
            if self._seen.get(s.key) != s.state:
                self._seen[s.key] = s.state
                if s.state == "pending":
                    continue
                changed = True
                extra = self.describe(s) if self.describe and s.state != "running" else None
                self._print(f"[{done}/{len(states)}] {s.label}: {s.state} ({s.step}/{s.total} "
                            f"steps) eta {_fmt_eta(eta.seconds)}"
                            + (f": {extra}" if extra else ""))
        basis = eta.basis(with_rates=False)
        if changed and basis != self._basis and eta.seconds is not None:
            self._basis = basis
            self._print(f"  eta from {basis}")
        if time.monotonic() - self._printed >= HEARTBEAT_S:
            running = ", ".join(f"{s.label} {s.step}/{s.total}" for s in states
                                if s.state == "running")
            self._print(f"[{done}/{len(states)}] running: {running or 'none'}; eta "
                        f"{_fmt_eta(eta.seconds)}")

    def stop(self, states: list[RunState]) -> None:
        self.update(states)


class RichDisplay:
    """A live table: the running runs and failures, the others counted; state, steps, ETA."""

    def __init__(self, workers: int) -> None:
        from rich.console import Console
        from rich.live import Live

        self.workers = workers
        self.console = Console()
        self.live = Live(console=self.console, refresh_per_second=4, transient=False)

    def _table(self, states: list[RunState]):
        from rich.table import Table

        eta = estimate_eta(states, self.workers)
        done = sum(s.state in ENDED for s in states)
        table = Table(title=f"sweep: {done}/{len(states)} done, eta {_fmt_eta(eta.seconds)}",
                      caption=f"eta from {eta.basis()}", caption_justify="left")
        for col in ("run", "state", "steps", "eta"):
            table.add_column(col)
        colours = {"running": "cyan", "failed": "red", "interrupted": "yellow"}
        for label, state, steps, left in table_rows(states, eta):
            if not state:
                table.add_row(f"[dim]{label}[/]", "", "", "")
                continue
            style = colours.get(state, "")
            table.add_row(label, f"[{style}]{state}[/]" if style else state, steps, left)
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
