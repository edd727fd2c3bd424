"""Final success per task and method: mean +- std, and the interquartile mean with 95%
stratified-bootstrap confidence intervals, as Markdown and CSV. Reads stored results only.

The IQM is the mean of the middle 50% of runs (Agarwal et al., "Deep RL at the Edge of the
Statistical Precipice", NeurIPS 2021). Per-cell intervals resample the cell's seeds; the
per-method aggregate over tasks resamples seeds within each task (stratified). The bootstrap
uses its own seeded generator, so the same results give the same intervals (rliable's
``random_state`` argument is ignored by its bootstrap, which is why it is not used here).

Usage: python paper/table_aggregate.py [--results results/runs] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import sys
import warnings
from pathlib import Path

import numpy as np
import pandas as pd
from scipy.stats import trim_mean

from benchmark.harness.results import CELL, SUCCESS, load_manifests, load_results

MIN_SEEDS = 5
BOOTSTRAP = 2000


def iqm(values: np.ndarray) -> float:
    """Interquartile mean: the mean with the lowest and highest 25% of values cut."""
    return float(trim_mean(np.asarray(values, dtype=float), 0.25))


def bootstrap_ci(groups: list[np.ndarray], rng: np.random.Generator,
                 reps: int = BOOTSTRAP) -> tuple[float, float]:
    """95% interval of the IQM of the pooled groups, resampling within each group."""
    stats = np.empty(reps)
    for r in range(reps):
        stats[r] = iqm(np.concatenate([g[rng.integers(0, len(g), len(g))] for g in groups]))
    return float(np.percentile(stats, 2.5)), float(np.percentile(stats, 97.5))


def final_per_run(results: Path) -> pd.DataFrame:
    """Returns one row per run: profile, task, method, seed, final success (last evaluation)."""
    df = load_results(results)
    evals = df[df["metric"] == SUCCESS].sort_values("step")
    return evals.groupby([*CELL, "seed"]).tail(1)[[*CELL, "seed", "value"]]


def aggregate(runs: pd.DataFrame, seed: int = 0) -> pd.DataFrame:
    """Returns the per-cell table plus one 'all tasks' row per profile and method."""
    rng = np.random.default_rng(seed)
    rows = []
    for (profile, task, method), cell in runs.groupby(CELL):
        v = cell["value"].to_numpy()
        lo, hi = bootstrap_ci([v], rng)
        rows.append({"profile": profile, "task": task, "method": method, "n": len(v),
                     "mean": v.mean(),
                     "std": v.std(ddof=1) if len(v) > 1 else np.nan, "iqm": iqm(v),
                     "iqm_lo": lo, "iqm_hi": hi})
    for (profile, method), group in runs.groupby(["profile", "method"]):
        per_task = [g["value"].to_numpy() for _, g in group.groupby("task")]
        pooled = np.concatenate(per_task)
        lo, hi = bootstrap_ci(per_task, rng)
        rows.append({"profile": profile, "task": "all tasks", "method": method,
                     "n": len(pooled),
                     "mean": pooled.mean(), "std": pooled.std(ddof=1) if len(pooled) > 1
                     else np.nan, "iqm": iqm(pooled), "iqm_lo": lo, "iqm_hi": hi})
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame, models: dict[tuple[str, str, str], str]) -> str:
    """Formats the table in percent, naming the models behind each method."""
    lines = ["| profile | task | method | n | success mean +- std (%) | IQM [95% CI] (%) | "
             "models |", "|---|---|---|---:|---:|---:|---|"]
    for r in table.itertuples(index=False):
        std = "-" if np.isnan(r.std) else f"{100 * r.std:.1f}"
        few = " (fewer than 5 seeds)" if r.n < MIN_SEEDS and r.task != "all tasks" else ""
        who = models.get((r.profile, r.task, r.method), models.get((r.profile, "*", r.method), "?"))
        lines.append(f"| {r.profile} | {r.task} | {r.method} | {r.n}{few} | "
                     f"{100 * r.mean:.1f} +- {std} | "
                     f"{100 * r.iqm:.1f} [{100 * r.iqm_lo:.1f}, {100 * r.iqm_hi:.1f}] | {who} |")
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
    table = aggregate(runs, args.seed)
    for r in table[(table["n"] < MIN_SEEDS) & (table["task"] != "all tasks")].itertuples():
        warnings.warn(f"{r.profile}/{r.task}/{r.method}: only {r.n} seeds back this cell",
                      stacklevel=1)
    manifests = load_manifests(args.results)
    models = {cell: g["models"].iloc[0] for cell, g in manifests.groupby(CELL)}
    models.update({(p, "*", m): "; ".join(sorted(set(g["models"])))
                   for (p, m), g in manifests.groupby(["profile", "method"])})
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "table_aggregate.csv", index=False, float_format="%.4f")
    text = markdown(table, models)
    (args.out / "table_aggregate.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
