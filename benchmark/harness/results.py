"""Loading run folders into one tidy table, and the final-success summary.

Tidy: one observation a row, columns ``profile, task, method, seed, run_id, step, metric,
value``. Evaluation metrics are named ``eval/success_rate`` and ``eval/return``; training
scalars keep the name the method logged (``train/...``).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.fm.backends import is_standin
from benchmark.harness.run_folder import EVALS, TRAIN, find_runs, read_manifest

COLUMNS = ["profile", "task", "method", "seed", "run_id", "step", "metric", "value"]
SUCCESS = "eval/success_rate"


def _read_csv(path: Path) -> pd.DataFrame:
    if not path.exists() or path.stat().st_size == 0:
        return pd.DataFrame()
    # on_bad_lines="skip": a run killed mid-write may end in a partial row; it is rewritten
    # on resume, and a finished run never has one.
    return pd.read_csv(path, on_bad_lines="skip")


def load_run(run_dir: Path | str, include_unfinished: bool = False) -> pd.DataFrame:
    """Returns one run's evaluations and training scalars as a tidy DataFrame."""
    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir)
    if manifest.get("status") != "finished" and not include_unfinished:
        return pd.DataFrame(columns=COLUMNS)
    frames = []
    evals = _read_csv(run_dir / EVALS)
    if not evals.empty:
        long = evals.melt(id_vars=["step"], value_vars=["success_rate", "return"],
                          var_name="metric", value_name="value")
        long["metric"] = "eval/" + long["metric"]
        frames.append(long)
    train = _read_csv(run_dir / TRAIN)
    if not train.empty:
        frames.append(train.rename(columns={"name": "metric"}))
    if not frames:
        return pd.DataFrame(columns=COLUMNS)
    df = pd.concat(frames, ignore_index=True)
    for key in ("profile", "task", "method", "seed", "run_id"):
        df[key] = manifest[key]
    return df[COLUMNS]


def load_results(paths: Iterable[Path | str] | Path | str,
                 include_unfinished: bool = False) -> pd.DataFrame:
    """Loads any set of run folders (or roots holding them) into one tidy DataFrame."""
    frames = [load_run(d, include_unfinished) for d in find_runs(paths)]
    frames = [f for f in frames if not f.empty]
    if not frames:
        return pd.DataFrame(columns=COLUMNS)
    return pd.concat(frames, ignore_index=True)


def describe_models(fm_models: dict[str, str]) -> str:
    """Returns "coder=..., critic=..." for a run's FM models, marking offline stand-ins.

    Stand-in model strings start with ``surrogate/``; they are named as stand-ins wherever
    results appear (DESIGN.md section 4).
    """
    if not fm_models:
        return "no foundation model"
    parts = []
    for role, model in sorted(fm_models.items()):
        tag = " (offline stand-in)" if is_standin(model) else ""
        parts.append(f"{role}={model}{tag}")
    return ", ".join(parts)


def load_manifests(paths: Iterable[Path | str] | Path | str) -> pd.DataFrame:
    """Returns one row per run folder: identity, status, FM models and final success."""
    rows = []
    for run_dir in find_runs(paths):
        m = read_manifest(run_dir)
        rows.append({
            "profile": m["profile"], "task": m["task"], "method": m["method"], "seed": m["seed"],
            "run_id": m["run_id"], "status": m.get("status"), "run_dir": str(run_dir),
            "models": describe_models(m.get("fm_models", {})),
            "final_success": m.get("final", {}).get("success_rate"),
        })
    return pd.DataFrame(rows)


CELL = ["profile", "task", "method"]
"""What a table cell is: runs of one method on one task under one profile."""


def final_success(df: pd.DataFrame, runs: pd.DataFrame | None = None) -> pd.DataFrame:
    """Returns final success per (profile, task, method): mean, std over seeds, n, and the
    FM models (runs of different profiles are never pooled).

    A run's final success is its ``eval/success_rate`` at its last evaluated step. The std is
    the sample std (ddof=1) and is NaN for a single seed. ``runs`` (from ``load_manifests``)
    adds a ``models`` column naming the models behind each cell, stand-ins marked as such.
    """
    evals = df[df["metric"] == SUCCESS]
    if evals.empty:
        return pd.DataFrame(columns=[*CELL, "mean", "std", "n"])
    last = evals.sort_values("step").groupby([*CELL, "seed"]).tail(1)
    table = last.groupby(CELL)["value"].agg(["mean", "std", "count"])
    table = table.rename(columns={"count": "n"}).reset_index()
    if runs is not None and not runs.empty:
        models = (runs[runs["run_id"].isin(set(last["run_id"]))]
                  .groupby(CELL)["models"]
                  .agg(lambda m: "; ".join(sorted(set(m)))).reset_index())
        table = table.merge(models, on=CELL, how="left")
    return table


def markdown_table(table: pd.DataFrame) -> str:
    """Formats the final-success table as Markdown (success in percent)."""
    with_models = "models" in table.columns
    head = ("| profile | task | method | success (%) mean | std | n |"
            + (" models |" if with_models else ""))
    rule = "|---|---|---|---:|---:|---:|" + ("---|" if with_models else "")
    lines = [head, rule]
    for row in table.itertuples(index=False):
        std = "-" if np.isnan(row.std) else f"{100 * row.std:.1f}"
        line = (f"| {row.profile} | {row.task} | {row.method} | {100 * row.mean:.1f} | {std} "
                f"| {row.n} |")
        lines.append(line + (f" {row.models} |" if with_models else ""))
    return "\n".join(lines)
