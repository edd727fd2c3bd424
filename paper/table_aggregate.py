"""Final success per task and method: mean +- std, the mean's 95% bootstrap interval, each
seed's value, and the interquartile mean with its 95% stratified-bootstrap interval, as
Markdown and CSV. Reads stored results only.

The IQM is the mean of the middle 50% of runs (Agarwal et al., "Deep RL at the Edge of the
Statistical Precipice", NeurIPS 2021). Per-cell intervals resample the cell's seeds; the
per-method aggregate over tasks resamples seeds within each task (stratified). The bootstrap
(``benchmark.harness.seed_stats``, which ``rsbench results`` uses too) has its own
generator, seeded per row, so the same results give the same intervals in both tables
(rliable's ``random_state`` argument is ignored by its bootstrap, which is why it is not
used here).

``n`` counts seeds, and every cell under ``MIN_SEEDS`` seeds is flagged; the 'all tasks'
rows pool only the tasks every method of the profile has, so no method's aggregate leans on
a task the others lack. Methods whose model was a task script, and methods the offline
stand-ins cannot tell apart, are marked as ``_methods`` finds them, with a footnote each.

Usage: python paper/table_aggregate.py [--results results/runs] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from _methods import (
    FEW_SEEDS_MARK,
    MIN_SEEDS,
    Cell,
    Coincidence,
    coincidences,
    label,
    same_as,
    scripted_cells,
    scripted_note,
)

from benchmark.harness.results import CELL, SUCCESS, load_manifests, load_results
from benchmark.harness.run_folder import STUDY_PROFILES
from benchmark.harness.seed_stats import bootstrap_ci, iqm

ALL_TASKS = "all tasks"


def final_per_run(results: Path) -> pd.DataFrame:
    """Returns one row per run: profile, task, method, seed, final success (last evaluation);
    the budget study's runs are left out (fig_budget draws them)."""
    df = load_results(results)
    df = df[~df["profile"].isin(STUDY_PROFILES)]
    evals = df[df["metric"] == SUCCESS].sort_values("step")
    return evals.groupby([*CELL, "seed"]).tail(1)[[*CELL, "seed", "value"]]


def shared_tasks(runs: pd.DataFrame) -> dict[str, list[str]]:
    """The tasks every method of a profile has runs on, per profile: what 'all tasks' pools
    (a task only some methods ran would tilt their aggregate toward its difficulty)."""
    out = {}
    for profile, group in runs.groupby("profile"):
        per_method = [set(g["task"]) for _, g in group.groupby("method")]
        out[str(profile)] = sorted(set.intersection(*per_method))
    return out


def _row(profile: str, task: str, method: str, per_task: list[np.ndarray], seed: int,
         seeds: tuple[tuple[int, float], ...] = ()) -> dict:
    pooled = np.concatenate(per_task)
    (lo, hi), (iqm_lo, iqm_hi) = bootstrap_ci(per_task, [np.mean, iqm], seed)
    return {"profile": profile, "task": task, "method": method,
            "n": min(len(v) for v in per_task), "runs": len(pooled), "mean": pooled.mean(),
            "mean_lo": lo, "mean_hi": hi,
            "std": pooled.std(ddof=1) if len(pooled) > 1 else np.nan, "iqm": iqm(pooled),
            "iqm_lo": iqm_lo, "iqm_hi": iqm_hi, "seeds": seeds}


def _seeds(cell: pd.DataFrame) -> tuple[tuple[int, float], ...]:
    """A cell's (seed, final success) pairs, in seed order."""
    cell = cell.sort_values("seed")
    return tuple(zip(cell["seed"].astype(int), cell["value"].astype(float), strict=True))


def _interval(lo: float, hi: float) -> str:
    return "-" if np.isnan(lo) else f"[{100 * lo:.1f}, {100 * hi:.1f}]"


def aggregate(runs: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """Returns the per-cell table plus one 'all tasks' row per profile and method.

    ``n`` counts seeds: a cell's runs, and for 'all tasks' the fewest seeds of any pooled
    task (``runs`` is the number of runs pooled). 'all tasks' pools only ``shared_tasks``;
    a profile whose methods share no task gets no such rows. Each row's intervals (of the
    mean and of the IQM) come from the same bootstrap resamples, drawn with ``seed``.
    """
    rows = [_row(profile, task, method, [cell["value"].to_numpy()], seed, _seeds(cell))
            for (profile, task, method), cell in runs.groupby(CELL)]
    for profile, tasks in shared_tasks(runs).items():
        if not tasks:
            continue
        shared = runs[(runs["profile"] == profile) & runs["task"].isin(tasks)]
        for method, group in shared.groupby("method"):
            per_task = [g["value"].to_numpy() for _, g in group.groupby("task")]
            rows.append(_row(profile, ALL_TASKS, str(method), per_task, seed))
    return pd.DataFrame(rows)


def mark(table: pd.DataFrame, runs: pd.DataFrame, scripted: dict[Cell, str],
         found: list[Coincidence]) -> pd.DataFrame:
    """Adds what the Markdown flags: ``scripted`` (a cell of ``scripted_cells``), ``same_as``
    (the methods of ``found`` this one coincides with on every task the row covers) and
    ``few_seeds`` (n under MIN_SEEDS)."""
    tasks = shared_tasks(runs)
    out = table.copy()
    cover = [tasks[r.profile] if r.task == ALL_TASKS else [r.task]
             for r in out.itertuples(index=False)]
    out["scripted"] = [any((r.profile, t, r.method) in scripted for t in ts)
                       for r, ts in zip(out.itertuples(index=False), cover)]
    out["same_as"] = [" ".join(sorted(set.intersection(*(
        set(same_as(found, r.profile, t, r.method)) for t in ts))))
        for r, ts in zip(out.itertuples(index=False), cover)]
    out["few_seeds"] = out["n"] < MIN_SEEDS
    return out


def notes(table: pd.DataFrame, runs: pd.DataFrame, scripted: dict[Cell, str],
          found: list[Coincidence]) -> list[str]:
    """The footnotes under the Markdown table, one per flag the table uses."""
    out = []
    if table["few_seeds"].any():
        out.append(f"{FEW_SEEDS_MARK} fewer than {MIN_SEEDS} seeds back this cell (n counts "
                   "seeds; for 'all tasks', the fewest seeds of any task it pools): read its "
                   "mean and interval as an indication, not a comparison.")
    for profile, tasks in shared_tasks(runs).items():
        left = sorted(set(runs[runs["profile"] == profile]["task"]) - set(tasks))
        out.append(f"'all tasks' [{profile}] pools only the tasks every method has: "
                   + (", ".join(tasks) or "none, so no such rows")
                   + (f" (left out: {', '.join(left)})" if left else "") + ".")
    shown = set(zip(table["profile"], table["task"], table["method"]))
    out += [c.note() + "." for c in found
            if {(c.profile, c.task, m) for m in c.methods} <= shown]
    used = [w for cell, w in scripted.items() if cell in shown]
    if used:
        out.append(scripted_note(used) + ".")
    return out


def markdown(table: pd.DataFrame, models: dict[tuple[str, str, str], str],
             footnotes: Sequence[str] = ()) -> str:
    """Formats the table (from ``mark``) in percent, naming the models behind each method."""
    lines = ["| profile | task | method | n | success mean +- std (%) | mean 95% CI (%) | "
             "per seed (%) | IQM [95% CI] (%) | models |",
             "|---|---|---|---:|---:|---:|---|---:|---|"]
    for r in table.itertuples(index=False):
        std = "-" if np.isnan(r.std) else f"{100 * r.std:.1f}"
        few = f" {FEW_SEEDS_MARK}" if r.few_seeds else ""
        seeds = ", ".join(f"{s}: {100 * v:.0f}" for s, v in r.seeds) or "-"
        iqm_interval = "" if np.isnan(r.iqm_lo) else f" {_interval(r.iqm_lo, r.iqm_hi)}"
        who = models.get((r.profile, r.task, r.method), models.get((r.profile, "*", r.method), "?"))
        name = label(r.method, r.scripted, bool(r.same_as))
        lines.append(f"| {r.profile} | {r.task} | {name} | {r.n}{few} | "
                     f"{100 * r.mean:.1f} +- {std} | "
                     f"{_interval(r.mean_lo, r.mean_hi)} | {seeds} | "
                     f"{100 * r.iqm:.1f}{iqm_interval} | {who} |")
    if footnotes:
        lines += ["", *(f"- {note}" for note in footnotes)]
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    args = parser.parse_args(argv)
    runs = final_per_run(args.results)
    if runs.empty:
        print(f"table_aggregate: no finished runs under {args.results}; nothing written")
        return 0
    scripted, found = scripted_cells(args.results), coincidences(args.results)
    table = mark(aggregate(runs, args.seed), runs, scripted, found)
    for r in table[table["few_seeds"] & (table["task"] != ALL_TASKS)].itertuples():
        warnings.warn(f"{r.profile}/{r.task}/{r.method}: only {r.n} seeds back this cell",
                      stacklevel=1)
    manifests = load_manifests(args.results)
    models = {cell: g["models"].iloc[0] for cell, g in manifests.groupby(CELL)}
    models.update({(p, "*", m): "; ".join(sorted(set(g["models"])))
                   for (p, m), g in manifests.groupby(["profile", "method"])})
    args.out.mkdir(parents=True, exist_ok=True)
    csv = table.assign(seeds=[" ".join(f"{s}:{v:.4f}" for s, v in pairs)
                              for pairs in table["seeds"]])
    csv.to_csv(args.out / "table_aggregate.csv", index=False, float_format="%.4f")
    text = markdown(table, models, notes(table, runs, scripted, found))
    (args.out / "table_aggregate.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
