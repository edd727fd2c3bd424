"""The budget study (issue 18): how far each task's learners get on a 2-core machine, and why.

One column per task; rows: evaluation success against environment steps, the same against
the CPU hours the run had spent training and evaluating (its ``timing`` events), the low
level's own success (share of windows ending within ``subgoal_eps`` of their subgoal; then
the same among the windows whose subgoal asked for a change) and the high level's mean
reward, for the two-level learners. A flat success curve is read
down the column: a low level that does not reach its subgoals, or a high-level reward that
does not move, says which level is stuck. Lines are means over seeds, bands +-1 std.
Reads stored results only; never trains.

Usage: python paper/fig_budget.py [--results results/runs] [--out paper/figures]
           [--profile budget] [--unfinished]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402
from _curves import save_figure  # noqa: E402
from _methods import STUDY_PROFILE, ordered, style, task_order  # noqa: E402
from matplotlib.ticker import FuncFormatter  # noqa: E402

from benchmark.harness.results import SUCCESS, load_results, load_timing  # noqa: E402
from benchmark.harness.run_folder import find_runs  # noqa: E402

ROWS = (  # (metric, x axis, y label)
    (SUCCESS, "step", "evaluation success"),
    (SUCCESS, "cpu_h", "evaluation success"),
    ("train/subgoal_reached", "step", "low level: subgoals reached"),
    ("train/asked_reached", "step", "low level: moving subgoals reached"),
    ("train/high_reward", "step", "high level: mean reward"),
)
XLABEL = {"step": "environment steps", "cpu_h": "CPU hours (training + evaluation)"}
SOLVED = 0.5
"""The success at which the summary says when a run first got there."""


def budget_table(results: Path, profile: str, unfinished: bool = False) -> pd.DataFrame:
    """The study's tidy rows with each row's CPU hours (``cpu_h``; NaN where the run
    recorded no timing at that step)."""
    runs = find_runs(results, profile=profile)  # only the study's runs are read in full
    df = load_results(runs, include_unfinished=unfinished)
    timing = load_timing(runs, include_unfinished=unfinished)[["run_id", "step", "cpu_s"]]
    df = df.merge(timing, on=["run_id", "step"], how="left")
    df["cpu_h"] = df["cpu_s"] / 3600.0
    return df.drop(columns="cpu_s")


def summary(df: pd.DataFrame, level: float = SOLVED) -> pd.DataFrame:
    """One row per run: its last step and success, the CPU minutes it took, and the first
    evaluation at or above ``level`` success with the CPU minutes spent by then (NaN: never)."""
    evals = df[df["metric"] == SUCCESS].sort_values("step")
    rows = []
    for (task, method, seed), run in evals.groupby(["task", "method", "seed"]):
        hit = run[run["value"] >= level]
        last = run.iloc[-1]
        rows.append({"task": task, "method": method, "seed": seed, "steps": int(last["step"]),
                     "final": last["value"], "peak": run["value"].max(),
                     "cpu_min": 60 * last["cpu_h"],
                     "first_step": hit["step"].iloc[0] if len(hit) else float("nan"),
                     "first_cpu_min": 60 * hit["cpu_h"].iloc[0] if len(hit) else float("nan")})
    return pd.DataFrame(rows)


def summary_text(table: pd.DataFrame, level: float = SOLVED) -> str:
    """The summary as a Markdown table."""
    head = ("| task | method | seed | steps | final success (%) | peak (%) | CPU min | "
            f"first eval >= {100 * level:.0f}% (step) | CPU min by then |")
    lines = [head, "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for r in table.itertuples():
        first = "never" if pd.isna(r.first_step) else f"{int(r.first_step):,}"
        by = "-" if pd.isna(r.first_cpu_min) else f"{r.first_cpu_min:.1f}"
        lines.append(f"| {r.task} | {r.method} | {r.seed} | {r.steps:,} | {100 * r.final:.0f} "
                     f"| {100 * r.peak:.0f} | {r.cpu_min:.1f} | {first} | {by} |")
    return "\n".join(lines)


def plot(results: Path, out: Path, profile: str = STUDY_PROFILE,
         unfinished: bool = False, rows: tuple[tuple[str, str, str], ...] = ROWS,
         name: str = "fig_budget.png", title: str = "Budget study") -> Path | None:
    """Draws the study's runs under ``results`` (one row per entry of ``rows``) and prints
    their summary (``summary``); returns the PNG path (None: no runs)."""
    df = budget_table(results, profile, unfinished)
    if df.empty:
        print(f"{name}: no {profile} runs under {results}; nothing drawn")
        return None
    print(summary_text(summary(df)))
    tasks = task_order(df["task"].unique())
    methods = ordered(df["method"].unique())
    fig, axes = plt.subplots(len(rows), len(tasks), figsize=(3.6 * len(tasks), 2.5 * len(rows)),
                             squeeze=False)
    for col, task in enumerate(tasks):
        for row, (metric, x, ylabel) in enumerate(rows):
            ax = axes[row][col]
            part = df[(df["task"] == task) & (df["metric"] == metric)].dropna(subset=[x])
            for method in methods:
                _draw(ax, part[part["method"] == method], method, x, methods,
                      clip=metric == SUCCESS or metric.endswith("_reached"))
            if row == 0:
                seeds = df[df["task"] == task].groupby("method")["seed"].nunique()
                counts = [f"{m}: {seeds[m]} seed" + ("s" if seeds[m] > 1 else "")
                          for m in methods if m in seeds]
                # Two methods a line, so four methods' counts fit over a column.
                lines = [", ".join(counts[i:i + 2]) for i in range(0, len(counts), 2)]
                ax.set_title("\n".join([task, *lines]), fontsize=9)
            if col == 0:
                ax.set_ylabel(ylabel, fontsize=8)
            ax.set_xlabel(XLABEL[x], fontsize=8)
            if x == "step":
                ax.xaxis.set_major_formatter(FuncFormatter(lambda v, _: f"{v / 1000:g}k"))
            ax.tick_params(labelsize=7)
            ax.grid(alpha=0.3)
            if part.empty:
                ax.text(0.5, 0.5, "not logged" if metric.startswith("train/") else "no runs",
                        ha="center", va="center", transform=ax.transAxes, fontsize=8)
                ax.set_xticks([])  # no data: no step axis to label
                ax.set_yticks([])
    handles, names = [], []
    for ax in axes.flat:
        for h, n in zip(*ax.get_legend_handles_labels()):
            if n not in names:
                handles.append(h)
                names.append(n)
    fig.legend(handles, names, loc="lower center", ncol=max(1, len(names)), fontsize=8,
               frameon=False)
    fig.suptitle(f"{title} ({profile} profile, FM roles answered by offline stand-ins)\n"
                 "line: mean over seeds; band: ±1 std", fontsize=10)
    return save_figure(fig, out, name, dpi=110, bottom=0.04)


def _draw(ax, rows: pd.DataFrame, method: str, x: str, methods: list[str], clip: bool) -> None:
    if rows.empty:
        return
    if x == "step":
        stats = rows.groupby("step")["value"].agg(["mean", "std"]).fillna(0.0)
        xs = stats.index
    else:  # seeds reach a step at different CPU times: the mean time at each step
        stats = rows.groupby("step").agg(mean=("value", "mean"), std=("value", "std"),
                                         at=(x, "mean")).fillna(0.0)
        xs = stats["at"]
    look = style(method, methods)
    ax.plot(xs, stats["mean"], color=look.color, linestyle=look.linestyle,
            label=method)
    lo, hi = stats["mean"] - stats["std"], stats["mean"] + stats["std"]
    if clip:
        lo, hi = lo.clip(0, 1), hi.clip(0, 1)
        ax.set_ylim(-0.02, 1.02)
    ax.fill_between(xs, lo, hi, alpha=0.15, color=look.color)


def main(argv: list[str] | None = None, profile: str = STUDY_PROFILE,
         rows: tuple[tuple[str, str, str], ...] = ROWS, name: str = "fig_budget.png",
         title: str = "Budget study", doc: str | None = __doc__) -> int:
    """The command line of a study's figure (this one's, and ``fig_learning``'s)."""
    parser = argparse.ArgumentParser(description=(doc or "").splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    parser.add_argument("--profile", default=profile,
                        help=f"the study's profile (default: {profile})")
    parser.add_argument("--unfinished", action="store_true",
                        help="also draw runs still in progress (to watch a study)")
    args = parser.parse_args(argv)
    plot(args.results, args.out, args.profile, args.unfinished, rows, name, title)
    return 0


if __name__ == "__main__":
    sys.exit(main())
