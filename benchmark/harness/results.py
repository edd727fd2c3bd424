"""Loading run folders into one tidy table, and the final-success summary.

Tidy: one observation a row, columns ``profile, task, method, seed, run_id, step, metric,
value``. Evaluation metrics are named ``eval/success_rate`` and ``eval/return`` (and
``eval/latency_aware_success`` for a run with ``run.latency_aware`` whose method has a model in
the control loop); training scalars keep the name the method logged (``train/...``).
"""

from __future__ import annotations

from collections.abc import Iterable
from pathlib import Path

import numpy as np
import pandas as pd

from benchmark.floor.fm.backends import is_standin
from benchmark.floor.runlog import LATENCY_AWARE_SUCCESS, read_events
from benchmark.harness.run_folder import EVALS, TRAIN, find_runs, read_manifest
from benchmark.harness.seed_stats import mean_ci

COLUMNS = ["profile", "task", "method", "seed", "run_id", "step", "metric", "value"]
SUCCESS = "eval/success_rate"
LATENCY_AWARE = f"eval/{LATENCY_AWARE_SUCCESS}"
"""Success with the model's answers held for their latency (benchmark/harness/evaluation.py)."""
CONTROL_ROLES = ("policy", "planner")
"""FM roles in the control loop; their offline stand-ins are scripts of the task (the
controller, the route planner), so a result with them is a "scripted stand-in"'s."""
SCRIPTED = "scripted stand-in"
NATIVE = "native numerics"
"""Said of a cell with a run made with ``run.portable_numerics=false``: its floats are this
CPU's kind's only (benchmark/floor/numerics.py)."""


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
        values = ["success_rate", "return"] + (
            [LATENCY_AWARE_SUCCESS] if LATENCY_AWARE_SUCCESS in evals.columns else [])
        long = evals.melt(id_vars=["step"], value_vars=values,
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


TIMING_COLUMNS = ["profile", "task", "method", "seed", "run_id", "step", "cpu_s", "wall_s"]


def load_timing(paths: Iterable[Path | str] | Path | str,
                include_unfinished: bool = False) -> pd.DataFrame:
    """Returns what each evaluated step of each run had cost: one row per evaluation, with
    the process-CPU and wall seconds spent training and evaluating up to it, summed over
    the run's attempts (the runner's ``timing`` events; work lost to a stop after the last
    checkpoint is not counted, since it is redone). Runs without such events (written before
    they existed) give no rows."""
    rows = []
    for run_dir in find_runs(paths):
        manifest = read_manifest(run_dir)
        if manifest.get("status") != "finished" and not include_unfinished:
            continue
        cpu = wall = 0.0
        for event in read_events(run_dir, "timing"):
            cpu += event["train_cpu_s"] + event["eval_cpu_s"]
            wall += event["train_wall_s"] + event["eval_wall_s"]
            rows.append({**{k: manifest[k] for k in TIMING_COLUMNS[:5]}, "step": event["step"],
                         "cpu_s": cpu, "wall_s": wall})
    return pd.DataFrame(rows, columns=TIMING_COLUMNS)


def describe_models(fm_models: dict[str, str], error_rate: float = 0.0) -> str:
    """Returns "coder=..., critic=..." for a run's FM models, marking offline stand-ins.

    Stand-in model strings start with ``surrogate/``; they are named as stand-ins wherever
    results appear (DESIGN.md section 4). A run whose stand-in coder wrote failures into its
    programs on purpose (``fm.standin_error_rate``) says so.
    """
    if not fm_models:
        return "no foundation model"
    parts = []
    writer = "coder" if "coder" in fm_models else "critic"  # vlm_only's VLM writes programs
    for role, model in sorted(fm_models.items()):
        tag = " (offline stand-in)" if is_standin(model) else ""
        if tag and error_rate and role == writer:
            tag = f" (offline stand-in, failures injected into {100 * error_rate:g}% of programs)"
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
            "models": describe_models(m.get("fm_models", {}), float(
                m.get("config", {}).get("fm", {}).get("standin_error_rate", 0.0))),
            "final_success": m.get("final", {}).get("success_rate"),
            "scripted": any(is_standin(model) for role, model in m.get("fm_models", {}).items()
                            if role in CONTROL_ROLES),
            # Older manifests record no numerics: only a run that says so is native.
            "native": m.get("numerics", {}).get("portable") is False,
        })
    return pd.DataFrame(rows)


CELL = ["profile", "task", "method"]
"""What a table cell is: runs of one method on one task under one profile."""


def final_success(df: pd.DataFrame, runs: pd.DataFrame | None = None) -> pd.DataFrame:
    """Returns final success per (profile, task, method): mean, its 95% bootstrap interval
    over seeds (``ci_lo``, ``ci_hi``; ``seed_stats.mean_ci``), std over seeds, n, each seed's
    own (``seeds``: (seed, success) pairs in seed order), and the FM models (runs of
    different profiles are never pooled).

    A run's final success is its ``eval/success_rate`` at its last evaluated step. The std is
    the sample std (ddof=1); it and the interval are NaN for a single seed. ``runs`` (from
    ``load_manifests``) adds a ``models`` column naming the models behind each cell,
    stand-ins marked as such, a ``scripted`` one (a control-loop role answered by a stand-in,
    ``CONTROL_ROLES``) and a ``native`` one (a run made with portable numerics off,
    ``NATIVE``). Cells with latency-aware evaluations get their final
    ``eval/latency_aware_success`` in ``latency_aware`` (its mean over those seeds; NaN
    elsewhere).
    """
    evals = df[df["metric"] == SUCCESS]
    if evals.empty:
        return pd.DataFrame(columns=[*CELL, "mean", "ci_lo", "ci_hi", "std", "n"])
    last = evals.sort_values("step").groupby([*CELL, "seed"]).tail(1)
    cells = last.groupby(CELL)["value"]
    table = cells.agg(["mean", "std", "count"]).rename(columns={"count": "n"})
    intervals = cells.apply(lambda v: mean_ci(v.to_numpy()))
    table.insert(1, "ci_lo", intervals.str[0])
    table.insert(2, "ci_hi", intervals.str[1])
    table = table.reset_index()
    by_seed = last.sort_values("seed").groupby(CELL)[["seed", "value"]]
    table = table.merge(by_seed.apply(lambda g: list(zip(g["seed"], g["value"], strict=True)))
                        .rename("seeds").reset_index(), on=CELL)
    held = df[df["metric"] == LATENCY_AWARE]
    if not held.empty:
        held_last = held.sort_values("step").groupby([*CELL, "seed"]).tail(1)
        table = table.merge(held_last.groupby(CELL)["value"].mean().rename("latency_aware")
                            .reset_index(), on=CELL, how="left")
    if runs is not None and not runs.empty:
        models = (runs[runs["run_id"].isin(set(last["run_id"]))]
                  .groupby(CELL).agg(models=("models", lambda m: "; ".join(sorted(set(m)))),
                                     scripted=("scripted", "any"), native=("native", "any"))
                  .reset_index())
        table = table.merge(models, on=CELL, how="left")
    return table


def markdown_table(table: pd.DataFrame) -> str:
    """Formats the final-success table as Markdown (success in percent; the 95% interval is
    the seeds' bootstrap interval of the mean, "-" for one seed).

    Where a cell has latency-aware evaluations a column shows their success next to the
    ordinary one, and a method whose control-loop model was an offline stand-in is named
    "(scripted stand-in)" in that row; a cell with a run made with portable numerics off
    says "(native numerics)".
    """
    with_models = "models" in table.columns
    held = "latency_aware" in table.columns
    head = ("| profile | task | method | success (%) mean | 95% CI | std | n | per seed (%) |"
            + (" latency-aware success (%) |" if held else "")
            + (" models |" if with_models else ""))
    rule = ("|---|---|---|---:|---:|---:|---:|---|" + ("---:|" if held else "")
            + ("---|" if with_models else ""))
    lines = [head, rule]
    for row in table.to_dict("records"):
        std = "-" if np.isnan(row["std"]) else f"{100 * row['std']:.1f}"
        seeds = ", ".join(f"{seed}: {100 * value:.0f}" for seed, value in row["seeds"])
        ci = ("-" if np.isnan(row["ci_lo"])
              else f"[{100 * row['ci_lo']:.1f}, {100 * row['ci_hi']:.1f}]")
        method = row["method"]
        cells = [f"{100 * row['mean']:.1f}", ci, std, str(row["n"]), seeds]
        if held:
            value = row["latency_aware"]
            cells.append("-" if pd.isna(value) else f"{100 * value:.1f}")
            scripted = row.get("scripted", False)
            if not pd.isna(value) and pd.notna(scripted) and bool(scripted):
                method += f" ({SCRIPTED})"
        if pd.notna(row.get("native", False)) and bool(row.get("native", False)):
            method += f" ({NATIVE})"
        if with_models:
            cells.append(str(row["models"]))
        lines.append(f"| {row['profile']} | {row['task']} | {method} | " + " | ".join(cells)
                     + " |")
    return "\n".join(lines)
