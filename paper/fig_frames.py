"""Qualitative frames: a strip of frames from a successful episode of each task.

The episodes are played by each task's scripted demonstration policy (``envs/``), not by a
learned policy: checkpoints are not committed, so a fresh clone has no trained networks to
render, and this script never trains. Each row is one task on its first evaluation seed,
five frames evenly spaced over the episode; the row is drawn only if the episode succeeds.
Rendering is off-screen (``MUJOCO_GL=egl``).

Usage: python paper/fig_frames.py [--results results/runs] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from _curves import save_figure  # noqa: E402

from envs import get_task  # noqa: E402
from envs.base import record_episode  # noqa: E402

TASKS = ("maze", "pick_place", "bin", "kitchen", "maze_wall")
FRAMES = 5


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"),
                        help="unused: the frames come from scripted episodes")
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    args = parser.parse_args(argv)
    rows = []
    for name in TASKS:
        task = get_task(name)
        seed = task.eval_seeds(1)[0]
        episode = record_episode(task, task.demo_policy, seed, n_frames=FRAMES, size=192)
        if episode.success:
            rows.append((name, seed, episode.frames, len(episode.records)))
        else:
            print(f"fig_frames: the scripted {name} episode on seed {seed} failed; row left out")
    if not rows:
        print("fig_frames: no successful episode; nothing drawn")
        return 1
    fig, axes = plt.subplots(len(rows), FRAMES, figsize=(1.7 * FRAMES, 1.8 * len(rows)),
                             squeeze=False)
    for (name, seed, frames, steps), row in zip(rows, axes):
        for i, (ax, frame) in enumerate(zip(row, frames)):
            ax.imshow(frame)
            ax.set_xticks([])
            ax.set_yticks([])
            if i == 0:
                ax.set_ylabel(f"{name}\nseed {seed}, {steps} steps", fontsize=7)
    fig.suptitle("Successful episodes of the scripted demonstration policies (not learned "
                 "policies); frames evenly spaced in time, left to right", fontsize=8)
    save_figure(fig, args.out, "fig_frames.png", dpi=130)
    return 0


if __name__ == "__main__":
    sys.exit(main())
