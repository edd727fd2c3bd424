"""Shared drawing for the curve figures: one panel per task, one line per method, a band of
+-1 standard deviation over seeds. Reads the tidy table from ``benchmark.harness.results`` only."""

from __future__ import annotations

import textwrap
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
from matplotlib.ticker import FuncFormatter, MaxNLocator  # noqa: E402
from matplotlib.transforms import offset_copy  # noqa: E402

from benchmark.harness.results import CELL, load_manifests  # noqa: E402


def draw_curves(df: pd.DataFrame, results: Path, out_file: Path, ylabel: str, title: str,
                clip: tuple[float, float] | None = None) -> Path:
    """Draws ``df`` (rows of one metric) and saves it to ``out_file``.

    A method keeps its colour and its family's line style (``_methods.style``) in every
    panel; each panel's legend sits under it, ordered by family. A method whose model was a
    task script says so in its label, and methods the offline stand-ins cannot tell apart
    (``_methods.coincidences``) carry a mark explained under the figure, with the models
    behind each method (stand-ins marked).
    """
    scripted, same = scripted_cells(results), coincidences(results)
    tasks = task_order(df["task"].unique())
    methods = ordered(df["method"].unique())
    lines = df.groupby("task")[["profile", "method"]].apply(lambda g: len(g.drop_duplicates()))
    ncol = 2 if int(lines.max()) > 6 else 1  # long legends in two columns
    legend_h = 0.14 * -(-int(lines.max()) // ncol)
    width = 4.0 * len(tasks)
    footer = _footer(df, load_manifests(results), methods, scripted, same, int(width * 24))
    footer_h = 0.11 * len(footer)
    height = 3.2 + legend_h + footer_h
    fig, axes = plt.subplots(1, len(tasks), figsize=(width, height), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        part = df[df["task"] == task]
        cells = sorted(part[["profile", "method"]].drop_duplicates().itertuples(index=False),
                       key=lambda c: (c.profile, methods.index(c.method)))
        for profile, method in cells:
            group = part[(part["profile"] == profile) & (part["method"] == method)]
            stats = group.groupby("step")["value"].agg(["mean", "std"]).fillna(0.0)
            look = style(method, methods)
            name = label(method, (profile, task, method) in scripted,
                         bool(same_as(same, profile, task, method, part["method"].unique())))
            ax.plot(stats.index, stats["mean"], color=look.color, linestyle=look.linestyle,
                    label=f"{name} [{profile}], n={group['seed'].nunique()}")
            lo, hi = stats["mean"] - stats["std"], stats["mean"] + stats["std"]
            if clip is not None:
                lo, hi = lo.clip(*clip), hi.clip(*clip)
            ax.fill_between(stats.index, lo, hi, alpha=0.15, color=look.color)
        ax.set_title(task_title(task))
        ax.set_xlabel("environment steps")
        ax.xaxis.set_major_locator(MaxNLocator(5))
        ax.xaxis.set_major_formatter(FuncFormatter(_steps))
        if clip is not None:
            ax.set_ylim(clip[0] - 0.02, clip[1] + 0.02)
        ax.grid(alpha=0.3)
        # A fixed offset under the axis label, in inches: one tight_layout pass then fits it
        # (an offset in axes units moves as the axes shrink, leaving a gap).
        below = offset_copy(ax.transAxes, fig, y=-0.45, units="inches")
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, 0.0),
                  bbox_transform=below, frameon=False, ncol=ncol, columnspacing=1.0,
                  handlelength=3.0)
    axes[0][0].set_ylabel(ylabel)
    fig.suptitle(title, fontsize=10)
    fig.text(0.01, 0.01, "\n".join(footer), fontsize=6, va="bottom")
    fig.tight_layout(rect=(0, (footer_h + 0.05) / height, 1, 1))
    out_file.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_file, dpi=120)
    plt.close(fig)
    return out_file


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
