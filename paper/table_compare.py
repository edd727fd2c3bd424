"""The reference method against each other method, task by task: the difference of their
mean final success with its 95% bootstrap interval, and what it shows, as Markdown and CSV.
Reads stored results only.

A row's verdict reads the interval of ``mean(reference) - mean(other)`` over seeds
(``benchmark.harness.seed_stats.difference_ci``, each method's seeds resampled within
themselves): "ahead" when it lies above zero, "behind" when below, "not separated" when it
holds zero. Two methods that coincide under the offline stand-ins (``_methods.coincidences``)
are "not tested" whatever their numbers, since telling them apart needs live models; a
method whose model was a task script is labelled so (its result measures the script); a row
with a side under ``MIN_SEEDS`` seeds is flagged, and one with a single seed on a side has no
interval. The results page (docs/results.md) quotes this table.

Usage: python paper/table_compare.py [--results results/runs] [--out paper/figures]
       [--reference vgrs]
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np
import pandas as pd
from _methods import (
    FEW_SEEDS_MARK,
    MIN_SEEDS,
    SAME_MARK,
    Coincidence,
    coincidences,
    label,
    ordered,
    same_as,
    scripted_cells,
    scripted_note,
    task_order,
)
from table_aggregate import final_per_run

from benchmark.harness.seed_stats import BOOTSTRAP, difference_ci

REFERENCE = "vgrs"
"""The method the paper is built around (DESIGN.md), which every row compares."""

AHEAD, BEHIND, OPEN, UNTESTED, ONE_SEED = (
    "ahead", "behind", "not separated", f"not tested {SAME_MARK}", "one seed: no interval")
"""The verdicts, read from the reference's side."""


def compare(runs: pd.DataFrame, reference: str = REFERENCE, seed: int = 0,
            found: Sequence[Coincidence] = ()) -> pd.DataFrame:
    """Returns one row per (profile, task, other method) where both have runs: each side's
    mean and seeds, the difference and its interval, and the verdict.

    ``runs`` is ``final_per_run``'s table; ``found`` the coincidences among the stored runs
    (``_methods.coincidences``), which make a pair "not tested". Rows come by profile, then
    in the figures' task order, then in legend order.
    """
    rows = []
    for profile, by_profile in runs.groupby("profile"):
        for task in task_order(by_profile["task"]):
            cell = by_profile[by_profile["task"] == task]
            ref = cell[cell["method"] == reference]["value"].to_numpy()
            if not len(ref):
                continue
            tied = set(same_as(found, str(profile), task, reference))
            for method in ordered(set(cell["method"]) - {reference}):
                other = cell[cell["method"] == method]["value"].to_numpy()
                lo, hi = difference_ci(ref, other, seed)
                verdict = (UNTESTED if method in tied else ONE_SEED if np.isnan(lo)
                           else AHEAD if lo > 0 else BEHIND if hi < 0 else OPEN)
                rows.append({"profile": profile, "task": task, "method": method,
                             "reference_mean": ref.mean(), "reference_n": len(ref),
                             "mean": other.mean(), "n": len(other),
                             "difference": ref.mean() - other.mean(), "lo": lo, "hi": hi,
                             "verdict": verdict,
                             "few_seeds": min(len(ref), len(other)) < MIN_SEEDS})
    return pd.DataFrame(rows)


def markdown(table: pd.DataFrame, reference: str, scripted: dict, notes: list[str]) -> str:
    """Formats ``compare``'s table in percent and percentage points."""
    lines = [f"| profile | task | {reference} (%) | method | method (%) | n | "
             f"{reference} - method [95% CI] (pp) | {reference} is |",
             "|---|---|---:|---|---:|---|---:|---|"]
    for r in table.itertuples(index=False):
        name = label(r.method, (r.profile, r.task, r.method) in scripted,
                     r.verdict == UNTESTED)
        few = f" {FEW_SEEDS_MARK}" if r.few_seeds else ""
        interval = "" if np.isnan(r.lo) else f" [{100 * r.lo:+.1f}, {100 * r.hi:+.1f}]"
        lines.append(f"| {r.profile} | {r.task} | {100 * r.reference_mean:.1f} | {name} | "
                     f"{100 * r.mean:.1f} | {r.reference_n} vs {r.n}{few} | "
                     f"{100 * r.difference:+.1f}{interval} | {r.verdict} |")
    return "\n".join([*lines, "", *(f"- {n}" for n in notes)])


def footnotes(table: pd.DataFrame, reference: str, scripted: dict,
              found: Sequence[Coincidence]) -> list[str]:
    """What the marks and verdicts mean, once each, for the rows shown."""
    out = [f"n: seeds of {reference} vs seeds of the method; the interval resamples each "
           f"method's seeds within themselves ({BOOTSTRAP} resamples, seeded); 'ahead' and "
           "'behind' mean the interval excludes zero."]
    if table["few_seeds"].any():
        out.append(f"{FEW_SEEDS_MARK} a side has fewer than {MIN_SEEDS} seeds: an indication, "
                   "not a comparison.")
    shown = {(r.profile, r.task, r.method) for r in table.itertuples(index=False)}
    out += [c.note() + "." for c in found
            if reference in c.methods
            and (c.profile, c.task, next(m for m in c.methods if m != reference)) in shown]
    used = [w for cell, w in scripted.items() if cell in shown]
    if used:
        out.append(scripted_note(used) + ".")
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    parser.add_argument("--reference", default=REFERENCE,
                        help=f"the method every row compares (default {REFERENCE})")
    parser.add_argument("--seed", type=int, default=0, help="seed of the bootstrap")
    args = parser.parse_args(argv)
    runs = final_per_run(args.results)
    if runs.empty or args.reference not in set(runs["method"]):
        print(f"table_compare: no finished runs of {args.reference} under {args.results}; "
              "nothing written")
        return 0
    scripted, found = scripted_cells(args.results), coincidences(args.results)
    table = compare(runs, args.reference, args.seed, found)
    if table.empty:
        print(f"table_compare: no task has runs of {args.reference} and another method; "
              "nothing written")
        return 0
    args.out.mkdir(parents=True, exist_ok=True)
    table.to_csv(args.out / "table_compare.csv", index=False, float_format="%.4f")
    text = markdown(table, args.reference, scripted,
                    footnotes(table, args.reference, scripted, found))
    (args.out / "table_compare.md").write_text(text + "\n")
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
