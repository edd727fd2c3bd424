"""Deployment latency: control rate (log scale) of the deployed policies, with their success.

Bars: the deployed VGRS policy (two MLPs, both levels, batch 1, one core) as NumPy matrix
products and as PyTorch forward passes, from each run's ``latency.json`` (``rsbench latency``);
code-as-policies and the direct VLM planner from the per-call latencies their runs' caches
recorded (``model_calls`` in their ``latency.json``: one policy call per control step, one
planner call per k steps, the low level's compute left out, so an upper bound); and one
forward pass of a VLA-sized transformer (SmolVLA's dimensions, random weights: its rate is
measured, its success is not) from ``results/latency/vla.json``
(``python -m benchmark.studies.vla_latency``). One panel per task, in the paper's order, on
one log axis; the VLA-sized model, measured for no task, has its own.
Each bar is labelled with its median rate and the mean final success of the runs behind
it; where those runs were also evaluated latency-aware (``run.latency_aware``: the model's last
answer held while a call is in flight), the label gives that success too, with the latency
assumed for an offline stand-in. A method whose control-loop model is an offline stand-in is
named "(scripted stand-in)": its answers come from the task's controller or route planner.
Reads stored results only.

Usage: python paper/fig_latency.py [--results results/runs] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _curves import save_figure  # noqa: E402
from _methods import label, task_order, task_title  # noqa: E402

from benchmark.floor.fm.backends import is_standin  # noqa: E402
from benchmark.floor.runlog import LATENCY_AWARE_SUCCESS  # noqa: E402
from benchmark.harness.run_folder import LATENCY, find_runs, read_manifest  # noqa: E402

METHODS = ("vgrs", "cap", "direct_vlm")
FORMS = {"numpy": "NumPy", "torch": "PyTorch"}


def _final_success(run_dir: Path, record: dict) -> None:
    """Adds the run's final evaluation success to ``record`` (the figure's success is the
    run's own final value, as the tables give it, not that of the few episodes whose
    observations ``rsbench latency`` timed), and its latency-aware success (with the
    stand-in latency it assumed) where the run has one."""
    manifest = read_manifest(run_dir)
    record["final_success"] = float((manifest.get("final") or {})["success_rate"])
    held = (manifest.get("final") or {}).get(LATENCY_AWARE_SUCCESS)
    if held is not None:
        record["latency_aware_success"] = float(held)
        record["standin_latency_s"] = (manifest.get("config", {}).get("fm") or {}).get(
            "standin_latency_s")


def _success_text(b: dict) -> str:
    """The success label of a bar: ordinary, then latency-aware where measured."""
    if b["success"] is None:
        return "success not measured"
    text = f"success {100 * b['success']:.0f}% (n={b['n']})"
    if b.get("held") is not None:
        assumed = f", {b['assumed_s']:g} s a call" if b.get("assumed_s") is not None else ""
        text += f"\nlatency-aware {100 * b['held']:.0f}% (n={b['held_n']}{assumed})"
    return text


def _bars(results: Path) -> list[dict]:
    """One bar per (task, method, form) over the seeds measured, plus the VLA-sized model."""
    groups: dict[tuple[str, str, str], list[dict]] = {}
    for run_dir in find_runs(results):
        if not (run_dir / LATENCY).exists():
            continue
        record = json.loads((run_dir / LATENCY).read_text())
        if record.get("method") not in METHODS:
            continue
        _final_success(run_dir, record)
        for form in (*FORMS, "model_calls"):
            if form in record:
                groups.setdefault((record["task"], record["method"], form), []).append(record)
    bars = []
    for (task, method, form), records in sorted(groups.items()):
        models = records[0].get("fm_models") or {}
        standin = any(is_standin(m) for m in models.values())
        if form == "model_calls":  # the rate the recorded model latencies allow
            calls = records[0][form]
            how = (f"{calls['role']} call every step" if calls["steps_per_call"] == 1
                   else f"{calls['role']} call every {calls['steps_per_call']} steps")
            standin = calls["standin"]
            name = f"{label(method, scripted=standin)}\n{how}\n" + (
                "(no model inference)" if standin else ", ".join(calls["models"].values()))
            hz = float(np.mean([r[form]["control_hz"] for r in records]))
        else:
            name = (f"{method}\n{FORMS[form]}, batch 1"
                    + ("\n(offline stand-in models)" if standin else ""))
            hz = float(np.mean([r[form]["median_hz"] for r in records]))
        held = [r for r in records if "latency_aware_success" in r]
        assumed = {r.get("standin_latency_s") for r in held}
        bars.append({
            "task": task,
            "label": name,
            "hz": hz,
            # A stand-in's recorded latency is a function call, not a model's inference:
            # drawn hatched, so it is never read as a foundation model's rate.
            "standin_rate": form == "model_calls" and standin,
            "success": float(np.mean([r["final_success"] for r in records])),
            "n": len(records),
            "held": float(np.mean([r["latency_aware_success"] for r in held])) if held else None,
            "held_n": len(held),
            # The stand-in latency assumed, when it is one value and the model a stand-in.
            "assumed_s": assumed.pop() if standin and len(assumed) == 1 else None,
        })
    vla = results.parent / "latency" / "vla.json"
    if vla.exists():
        record = json.loads(vla.read_text())
        bars.append({"task": None,  # measured once, for no task
                     "label": f"VLA-sized transformer\n({record['parameters'] / 1e6:.0f}M, "
                              f"random weights)\none forward = {record['chunk_actions']} actions",
                     "hz": record["median_hz"], "success": None, "n": record["calls"]})
    return bars


def _draw_panel(ax: plt.Axes, bars: list[dict]) -> None:
    """Draws one panel's bars, each labelled with its rate and its success."""
    x = np.arange(len(bars))
    ax.bar(x, [b["hz"] for b in bars], color=["C0" if b["success"] is not None else "C7"
                                            for b in bars],
           hatch=["//" if b.get("standin_rate") else "" for b in bars], edgecolor="white")
    ax.set_yscale("log")
    for i, b in enumerate(bars):
        ax.text(i, b["hz"] * 1.15, f"{b['hz']:,.0f} Hz" if b["hz"] >= 1 else f"{b['hz']:.2f} Hz",
                ha="center", va="bottom", fontsize=8)
        ax.text(i, b["hz"] / 1.15, _success_text(b), ha="center", va="top", fontsize=7,
                color="white" if b["success"] is not None else "black")
    ax.set_xticks(x, [b["label"] for b in bars], fontsize=7)
    ax.grid(axis="y", alpha=0.3)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    args = parser.parse_args(argv)
    bars = _bars(args.results)
    if not bars:
        print(f"fig_latency: no {LATENCY} under {args.results}; nothing drawn "
              "(run `rsbench latency --run RUN_DIR`)")
        return 0
    # One panel per task (the VLA-sized model, measured once and for no task, last), the
    # panels sharing the log rate axis, each as wide as its bars.
    order = [*task_order(b["task"] for b in bars if b["task"] is not None), None]
    panels = {task: group for task in order
              if (group := [b for b in bars if b["task"] == task])}
    fig, axes = plt.subplots(
        1, len(panels), sharey=True, squeeze=False,
        figsize=(1.7 * len(bars) + 1.5, 4.4),
        gridspec_kw={"width_ratios": [len(group) for group in panels.values()]})
    for ax, (task, group) in zip(axes[0], panels.items(), strict=True):
        _draw_panel(ax, group)
        ax.set_title(task_title(task) if task is not None else "model size reference", fontsize=9)
    axes[0][0].set_ylim(min(b["hz"] for b in bars) / 10, max(b["hz"] for b in bars) * 10)
    axes[0][0].set_ylabel("control rate (Hz, median per call, log scale)")
    fig.suptitle("Deployment: control rate on one CPU core, and success")
    hatched = any(b.get("standin_rate") for b in bars)
    if hatched:
        fig.text(0.01, 0.005, "Hatched: rates from an offline stand-in's recorded call latency "
                 "(a function call, not a model's inference;\nwith a live model the same "
                 "command reads the model's latencies).", fontsize=7, ha="left", va="bottom")
    save_figure(fig, args.out, "fig_latency.png",
                bottom=0.07 if hatched else 0.0)
    return 0


if __name__ == "__main__":
    sys.exit(main())
