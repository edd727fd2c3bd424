"""Shared drawing for the curve figures: one panel per task, one line per method, a band of
+-1 standard deviation over seeds. Reads the tidy table from ``benchmark.harness.results`` only."""

from __future__ import annotations

import textwrap
from dataclasses import dataclass
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from _methods import (  # noqa: E402
    Cell,
    Coincidence,
    coincidences,
    label,
    ordered,
    same_as,
    scripted_cells,
    scripted_note,
    style,
    task_order,
    task_title,
)
from matplotlib.lines import Line2D  # noqa: E402
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402

from benchmark.harness.results import CELL, load_manifests  # noqa: E402


def draw_curves(df: pd.DataFrame, results: Path, out_file: Path, ylabel: str, title: str,
                clip: tuple[float, float] | None = None) -> Path:
    """Draws ``df`` (rows of one metric) and saves it to ``out_file``.

    A method keeps its colour and its family's line style (``_methods.style``) in every
    panel, and one legend under the panels names each line once, ordered by family, with
    its seeds (a range where the panels differ). A method whose model was a task script says
    so in its label, and methods the offline stand-ins cannot tell apart
    (``_methods.coincidences``) carry a mark explained under the figure, with the models
    behind each method (stand-ins marked).
    """
    scripted, same = scripted_cells(results), coincidences(results)
    tasks = task_order(df["task"].unique())
    methods = ordered(df["method"].unique())
    width = max(4.0 * len(tasks), MIN_WIDTH_IN)
    entries = _entries(df, methods, scripted, same)
    ncol = max(1, min(len(entries), int(width // LEGEND_COLUMN_IN)))
    legend_h = 0.15 * -(-len(entries) // ncol) + 0.1
    footer = _footer(df, load_manifests(results), methods, scripted, same, int(width * 24))
    footer_h = 0.11 * len(footer)
    height = 3.4 + legend_h + footer_h
    fig, axes = plt.subplots(1, len(tasks), figsize=(width, height), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        part = df[df["task"] == task]
        for (profile, method), entry in entries.items():
            group = part[(part["profile"] == profile) & (part["method"] == method)]
            if group.empty:
                continue
            stats = group.groupby("step")["value"].agg(["mean", "std"]).fillna(0.0)
            ax.plot(stats.index, stats["mean"], color=entry.color, linestyle=entry.linestyle)
            lo, hi = stats["mean"] - stats["std"], stats["mean"] + stats["std"]
            if clip is not None:
                lo, hi = lo.clip(*clip), hi.clip(*clip)
            ax.fill_between(stats.index, lo, hi, alpha=0.15, color=entry.color)
        ax.set_title(task_title(task))
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.xaxis.set_major_formatter(FuncFormatter(_steps))
        if clip is not None:
            ax.set_ylim(clip[0] - 0.02, clip[1] + 0.02)
        ax.grid(alpha=0.3)
    axes[0][0].set_ylabel(ylabel)
    fig.suptitle(title, fontsize=10)
    fig.text(0.01, 0.01, "\n".join(footer), fontsize=6, va="bottom")
    below = (footer_h + 0.05) / height
    fig.legend([Line2D([], [], color=e.color, linestyle=e.linestyle) for e in entries.values()],
               [e.label for e in entries.values()], loc="lower center",
               bbox_to_anchor=(0.5, below), fontsize=7, frameon=False, ncol=ncol,
               columnspacing=1.0, handlelength=3.0)
    fig.tight_layout(rect=(0, below + legend_h / height, 1, 1))
    out_file.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_file, dpi=120)
    plt.close(fig)
    return out_file


LEGEND_COLUMN_IN = 2.6
"""Inches a column of the figure's legend takes (a label as long as "cap (scripted stand-in)
[quick], n=3" at 7 pt, with its line)."""

MIN_WIDTH_IN = 6.0
"""Inches the figure takes at least: its title at 10 pt does not fit over one 4-inch panel."""


@dataclass(frozen=True)
class _Entry:
    """One line of the figure's legend: a (profile, method) drawn in one or more panels."""

    label: str
    color: str
    linestyle: str


def _entries(df: pd.DataFrame, methods: list[str], scripted: dict[Cell, str],
             same: list[Coincidence]) -> dict[tuple[str, str], _Entry]:
    """The legend's lines, by (profile, method), in family order: a label is marked as a
    scripted stand-in or coinciding where any panel's cell is (the footer names which)."""
    out = {}
    cells = df[["profile", "method"]].drop_duplicates().itertuples(index=False)
    for profile, method in sorted(cells, key=lambda c: (methods.index(c.method), c.profile)):
        rows = df[(df["profile"] == profile) & (df["method"] == method)]
        tasks = list(rows["task"].unique())
        seeds = sorted(rows.groupby("task")["seed"].nunique())
        name = label(method, any((profile, t, method) in scripted for t in tasks),
                     any(same_as(same, profile, t, method, df[df["task"] == t]["method"])
                         for t in tasks))
        n = str(seeds[0]) if seeds[0] == seeds[-1] else f"{seeds[0]}-{seeds[-1]}"
        look = style(method, methods)
        out[(profile, method)] = _Entry(f"{name} [{profile}], n={n}", look.color,
                                        look.linestyle)
    return out


def _steps(x: float, _pos: int) -> str:
    """An env-step tick in thousands ("50k"), so five ticks fit a 4-inch panel."""
    return f"{x / 1000:g}k" if x else "0"


def _footer(df: pd.DataFrame, runs: pd.DataFrame, methods: list[str],
            scripted: dict[Cell, str], same: list[Coincidence], chars: int) -> list[str]:
    """The lines under a figure, wrapped at ``chars``: the models behind each method, then a
    note per pair of coinciding methods drawn in one panel, then what a scripted stand-in is."""
    cells = set(_cells(df))
    notes = [c.note() for c in same if {(c.profile, c.task, m) for m in c.methods} <= cells]
    used = sorted({scripted[c] for c in cells if c in scripted})
    if used:
        notes.append(scripted_note(used))
    shown = runs[runs["method"].isin(methods)]
    models = shown.groupby("method")["models"].agg(lambda m: "; ".join(sorted(set(m))))
    head = "models: " + " | ".join(f"{m}: {models[m]}" for m in methods if m in models)
    return [part for line in (head, *notes) for part in textwrap.wrap(line, chars)]


def _cells(df: pd.DataFrame) -> list[tuple[str, str, str]]:
    """The (profile, task, method) cells ``df`` holds."""
    return [tuple(c) for c in df[CELL].drop_duplicates().itertuples(index=False)]


def save_figure(fig, out_dir: Path, name: str, dpi: int = 150, bottom: float = 0.0) -> Path:
    """Lays out ``fig`` (keeping the lowest ``bottom`` of its height for footnotes), writes it
    to ``out_dir/name`` and says so; returns the path."""
    fig.tight_layout(rect=(0, bottom, 1, 1))
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / name
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    print(f"{Path(name).stem}: wrote {path}")
    return path
