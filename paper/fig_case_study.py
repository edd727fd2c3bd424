"""The maze_wall case study (the paper's RQ4): where the deployed policy goes under each
reward program.

Top-down view of the fixed layout (row 0 at the top, the wall in row 5 open only at the far
left). For each of ``llm_static``, ``eureka`` and ``vgrs``, one panel per reward version: the
path of the first evaluation episode at the last evaluation while that version was in force
(the runner records it as an ``eval_path`` event), with that evaluation's success rate. A
``llm_static`` run (the first program, never refined) gets one panel, its last evaluation.
The lowest seed of each method is drawn, the studies' runs left out. Reads stored results
only; never trains.

Usage: python paper/fig_case_study.py [--results results/runs] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import csv
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _curves import save_figure  # noqa: E402
from _methods import coincidences, label  # noqa: E402
from matplotlib.patches import Rectangle  # noqa: E402

from benchmark.floor.fm.backends import is_standin  # noqa: E402
from benchmark.floor.runlog import read_events  # noqa: E402
from benchmark.harness.run_folder import (  # noqa: E402
    EVALS,
    STUDY_PROFILES,
    find_runs,
    read_manifest,
)
from envs._maze_scene import CELL_M, GRID_N, GRID_X_MAX_M, GRID_Y_MAX_M  # noqa: E402
from envs.maze_wall import LAYOUT, OPENING_CELL  # noqa: E402

TASK = "maze_wall"
METHODS = ("llm_static", "eureka", "vgrs")


def _run_dirs(results: Path, method: str) -> list[Path]:
    """The runs of ``method`` on the case-study task under ``results``, lowest seed first,
    less the studies' (``STUDY_PROFILES``: the budget study ran ``vgrs`` on maze_wall for
    200,000 steps, and its seed 0 would stand in for the case study's)."""
    manifests = {d: read_manifest(d) for d in find_runs(results, task=TASK, method=method)}
    runs = [d for d, m in manifests.items() if m["profile"] not in STUDY_PROFILES]
    return sorted(runs, key=lambda d: manifests[d]["seed"])




def _success(run_dir: Path) -> dict[int, tuple[float, int]]:
    """Each evaluation's step -> (success rate, episodes)."""
    with open(run_dir / EVALS) as f:
        return {int(r["step"]): (float(r["success_rate"]), int(r["episodes"]))
                for r in csv.DictReader(f)}


def panels(run_dir: Path, method: str, mark: bool = False) -> list[dict]:
    """What to draw for one run: (title, path) of the last evaluation under each program;
    ``mark``: the method coincides with the other one drawn (``_methods.coincidences``)."""
    paths = [e for e in read_events(run_dir, "eval_path") if e.get("path")]
    if not paths:
        return []
    success = _success(run_dir)
    versions = [(e["step"], e["version"]) for e in read_events(run_dir, "reward_version")]
    seed = read_manifest(run_dir)["seed"]

    def version_at(step: int) -> int:
        return max((v for s, v in versions if s <= step), default=0)

    chosen: dict[int, dict] = {}
    for e in paths:
        chosen[version_at(e["step"])] = e  # the last one wins
    out = []
    for version, e in sorted(chosen.items()):
        program = (f"program v{version}" if len({v for _, v in versions}) > 1
                   else "first program, never refined")
        name = label(method, coincides=mark)
        rate, episodes = success.get(e["step"], (float("nan"), 0))
        out.append({"title": f"{name} seed {seed}, {program}\nstep {e['step']:,}: success "
                             f"{100 * rate:.0f}% ({episodes} episodes)",
                    "path": np.array(e["path"])})
    return out


def _grid(xy: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Table (x, y) -> (column, row) in cell units, row 0 at the top."""
    return (GRID_Y_MAX_M - xy[:, 1]) / CELL_M, (GRID_X_MAX_M - xy[:, 0]) / CELL_M


def draw(ax, panel: dict) -> None:
    for r, c in zip(*np.nonzero(LAYOUT.walls)):
        ax.add_patch(Rectangle((c, r), 1, 1, color="0.25"))
    r, c = OPENING_CELL
    ax.add_patch(Rectangle((c, r), 1, 1, fill=False, ls="--", ec="C2", lw=1.2))
    for (r, c), colour, name in ((LAYOUT.start, "C0", "start"), (LAYOUT.goal, "C3", "goal")):
        ax.add_patch(Rectangle((c, r), 1, 1, color=colour, alpha=0.3))
        ax.text(c + 0.5, r + 0.5, name, ha="center", va="center", fontsize=6)
    cols, rows = _grid(panel["path"])
    ax.plot(cols, rows, color="C1", lw=1.5)
    ax.plot(cols[-1], rows[-1], "o", color="C1", ms=4)
    ax.set_xlim(0, GRID_N)
    ax.set_ylim(GRID_N, 0)
    ax.set_aspect("equal")
    ax.set_xticks(range(0, GRID_N + 1, 2))
    ax.set_yticks(range(0, GRID_N + 1, 2))
    ax.tick_params(labelsize=6)
    ax.set_title(panel["title"], fontsize=7)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    args = parser.parse_args(argv)
    todo, models = [], set()
    found = [c for c in coincidences(args.results)
             if c.task == TASK and set(c.methods) <= set(METHODS)]
    for method in METHODS:
        runs = _run_dirs(args.results, method)
        if runs:
            todo += panels(runs[0], method, mark=any(method in c.methods for c in found))
            manifest = read_manifest(runs[0])
            models |= {f"{role}: {m}" + (" (offline stand-in)" if is_standin(m)
                                         else "")
                       for role, m in manifest.get("fm_models", {}).items()}
    if not todo:
        print(f"fig_case_study: no {TASK} runs with evaluation paths under {args.results}; "
              "nothing drawn")
        return 0
    fig, axes = plt.subplots(1, len(todo), figsize=(2.7 * len(todo), 3.4), squeeze=False)
    for ax, panel in zip(axes[0], todo):
        draw(ax, panel)
    axes[0][0].set_xlabel("column")
    axes[0][0].set_ylabel("row")
    fig.suptitle("maze_wall case study: wall in row 5, opening at the far left (dashed)\n"
                 + "; ".join(sorted(models)), fontsize=8)
    if found:
        fig.text(0.01, 0.01, "\n".join(c.note() for c in found), fontsize=6, va="bottom")
    save_figure(fig, args.out, "fig_case_study.png", bottom=0.05 * len(found))
    return 0


if __name__ == "__main__":
    sys.exit(main())
