"""``rsbench demo`` and ``rsbench render``: a task's scripted demonstration and its scene.

The tasks, Gymnasium and MuJoCo are imported by the commands, not by this module, so that
building the CLI's parser (every ``rsbench`` command) does not import them.
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path

import numpy as np

from benchmark.errors import RsbenchError


def demo_success(task_name: str, episodes: int) -> tuple[float, float]:
    """Returns (success rate, env steps per second) of the scripted demo on the eval seeds.

    Uses the evaluation protocol of every method (``evaluate``); the
    rate counts the policy's own time too.
    """
    from benchmark.harness.evaluation import evaluate
    from envs import get_task

    task = get_task(task_name)
    steps = 0

    def act(obs: dict[str, np.ndarray]) -> np.ndarray:
        nonlocal steps
        steps += 1
        return task.demo_policy(obs)

    start = time.perf_counter()
    result = evaluate(task, act, episodes)
    return result.success_rate, steps / max(time.perf_counter() - start, 1e-9)


def render_initial(task_name: str, seed: int, out_path: str | Path, size: int = 256,
                   repeat: int = 1) -> tuple[Path, float]:
    """Writes a PNG of the task's scene right after ``reset(seed=seed)``.

    Returns the path and the median time (s) of ``repeat`` renders of the frame (the first,
    which builds the GL context, not counted when ``repeat`` > 1).
    """
    import gymnasium as gym

    from benchmark.fm.request import to_png
    from envs import get_task

    task = get_task(task_name)
    env = gym.make(task.env_id, max_episode_steps=task.episode_steps, render_mode="rgb_array",
                   width=size, height=size)
    try:
        env.reset(seed=seed)
        frame = np.asarray(env.render())
        times = []
        for _ in range(repeat - 1 if repeat > 1 else 0):
            start = time.perf_counter()
            env.render()
            times.append(time.perf_counter() - start)
    finally:
        env.close()
    out = Path(out_path)
    out.parent.mkdir(parents=True, exist_ok=True)
    out.write_bytes(to_png(frame))
    return out, float(np.median(times)) if times else float("nan")


def cmd_demo(args: argparse.Namespace) -> int:
    """Prints the scripted demo's success rate on the eval seeds."""
    if args.episodes < 1:
        raise RsbenchError(f"--episodes must be at least 1 (got {args.episodes})")
    rate, steps_per_s = demo_success(args.task, args.episodes)
    print(f"{args.task}: scripted demo success {rate:.3f} over {args.episodes} eval episodes "
          f"({steps_per_s:.0f} env steps/s, policy included)")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """Writes a PNG of a task's initial scene."""
    if args.size < 16:
        raise RsbenchError(f"--size must be at least 16 pixels (got {args.size})")
    out, frame_s = render_initial(args.task, args.seed, args.out, args.size, args.repeat)
    timing = f"; median render {frame_s * 1e3:.1f} ms over {args.repeat - 1} renders" \
        if args.repeat > 1 else ""
    print(f"wrote {out} ({args.size}x{args.size}, {args.task}, seed {args.seed}){timing}")
    return 0


def add_parsers(sub) -> None:
    """Registers ``demo`` and ``render`` under the main parser's subcommands."""
    p = sub.add_parser("demo", help="run a task's scripted demonstration and print its "
                                    "success rate")
    p.add_argument("--task", required=True, help="task name (see `rsbench list`)")
    p.add_argument("--episodes", type=int, default=50,
                   help="evaluation episodes, played on the task's fixed eval seeds "
                        "(default: 50)")
    p.set_defaults(func=cmd_demo)

    p = sub.add_parser("render", help="write a PNG of a task's initial scene")
    p.add_argument("--task", required=True, help="task name (see `rsbench list`)")
    p.add_argument("--seed", type=int, default=0, help="env seed of the reset (default: 0)")
    p.add_argument("--out", required=True, metavar="FILE.png", help="output PNG file")
    p.add_argument("--size", type=int, default=256,
                   help="frame width and height in pixels (default: 256)")
    p.add_argument("--repeat", type=int, default=1,
                   help="render the frame this many times and print the median render time "
                        "(the first render, which sets up the GL context, is not timed)")
    p.set_defaults(func=cmd_render)
