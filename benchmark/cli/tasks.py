"""``rsbench demo`` and ``rsbench render``: a task's scripted demonstration, its scene and
the frames of one episode (what a VLM critic is shown)."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import gymnasium as gym
import numpy as np

from benchmark.cli.parsers import Subparsers, add_tasks
from benchmark.floor.errors import FolderError, RsbenchError, path_problem
from benchmark.floor.fm.request import to_png
from benchmark.harness.evaluation import evaluate
from envs import get_task
from envs.base import render_frame


def demo_success(task_name: str, episodes: int) -> tuple[float, float]:
    """Returns (success rate, env steps per second) of the scripted demo on the eval seeds.

    Uses the evaluation protocol of every method (``evaluate``); the
    rate counts the policy's own time too.
    """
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
    task = get_task(task_name)
    env = gym.make(task.env_id, max_episode_steps=task.episode_steps, render_mode="rgb_array",
                   width=size, height=size)
    try:
        env.reset(seed=seed)
        frame = render_frame(env)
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


def _episode_policy(task, policy: str, seed: int, space):
    """Returns a fresh observation -> action function for one episode."""
    if policy == "demo":
        return task.demo_policy
    rng = np.random.default_rng(seed)
    return lambda obs: rng.uniform(space.low, space.high).astype(space.dtype)


def render_episode(task_name: str, seed: int, policy: str, n_frames: int,
                   size: int = 256) -> tuple[list[np.ndarray], int, bool]:
    """Plays one episode and returns ``n_frames`` evenly spaced frames of it.

    Frames are the states after reset and after each step, spaced over the episode's full
    length, first and last included. A task that ends early (Meta-World on success) is
    played again from the same seed with the frames spaced over the steps it took. Returns
    the frames, the episode's steps and whether it ended in success.
    """
    task = get_task(task_name)

    def play(length: int) -> tuple[list[np.ndarray], int, bool]:
        picks = np.linspace(0, length, n_frames).round().astype(int).tolist()
        env = task.make_env(render_mode="rgb_array", size=size)
        frames: list[np.ndarray] = []
        try:
            act = _episode_policy(task, policy, seed, env.action_space)
            obs, info = env.reset(seed=seed)
            steps, done = 0, False
            while True:
                if steps in picks:
                    frames += [render_frame(env)] * picks.count(steps)
                if done or steps == task.episode_steps:
                    break
                obs, _, terminated, truncated, info = env.step(act(obs))
                steps += 1
                done = terminated or truncated
        finally:
            env.close()
        return frames, steps, bool(info.get("is_success", False))

    frames, steps, success = play(task.episode_steps)
    if steps < task.episode_steps:  # ended early: space the frames over what was played
        frames, again, success = play(steps)
        if again != steps:
            raise RsbenchError(f"{task_name} did not replay the same episode from seed "
                               f"{seed} ({steps} then {again} steps); frames cannot be placed")
    return frames, steps, success


def write_frames(frames: list[np.ndarray], out_dir: str | Path) -> list[Path]:
    """Writes frames as ``frame_00.png`` ... into ``out_dir`` (created if needed).

    Refuses a folder that already holds frame files, so frames of two episodes never mix.
    """
    out = Path(out_dir)
    if out.exists() and not out.is_dir():
        raise FolderError(f"--out {out} is a file; give a folder for the frames")
    if out.is_dir() and any(out.glob("frame_*.png")):
        raise FolderError(f"--out {out} already holds frame files (frame_*.png); give a new "
                          f"or empty folder, or delete them first")
    width = max(2, len(str(len(frames) - 1)))
    paths = []
    try:
        out.mkdir(parents=True, exist_ok=True)
        for i, frame in enumerate(frames):
            path = out / f"frame_{i:0{width}d}.png"
            tmp = path.with_suffix(".png.part")
            tmp.write_bytes(to_png(frame))
            tmp.replace(path)
            paths.append(path)
    except OSError as exc:
        raise path_problem(exc, "--out folder") from exc
    return paths


def cmd_demo(args: argparse.Namespace) -> int:
    """Prints the scripted demo's success rate on the eval seeds."""
    if args.episodes < 1:
        raise RsbenchError(f"--episodes must be at least 1 (got {args.episodes})")
    rate, steps_per_s = demo_success(args.task, args.episodes)
    print(f"{args.task}: scripted demo success {rate:.3f} over {args.episodes} eval episodes "
          f"({steps_per_s:.0f} env steps/s, policy included)")
    return 0


def cmd_render(args: argparse.Namespace) -> int:
    """Writes a PNG of a task's initial scene, or ``--frames`` frames of one episode."""
    if args.size < 16:
        raise RsbenchError(f"--size must be at least 16 pixels (got {args.size})")
    if args.seed < 0:  # Gymnasium refuses negative seeds with a traceback
        raise RsbenchError(f"--seed must be 0 or more (got {args.seed})")
    if args.frames is not None or args.policy is not None:
        return _render_frames(args)
    out, frame_s = render_initial(args.task, args.seed, args.out, args.size, args.repeat)
    timing = f"; median render {frame_s * 1e3:.1f} ms over {args.repeat - 1} renders" \
        if args.repeat > 1 else ""
    print(f"wrote {out} ({args.size}x{args.size}, {args.task}, seed {args.seed}){timing}")
    return 0


def _render_frames(args: argparse.Namespace) -> int:
    """``rsbench render --frames N --policy P --out DIR``: an episode's frames."""
    if args.frames is None:
        raise RsbenchError("--policy needs --frames N (how many frames of the episode to "
                           "write)")
    task = get_task(args.task)  # an unknown task is named before anything is played
    if not 1 <= args.frames <= task.episode_steps + 1:
        raise RsbenchError(f"--frames must be between 1 and {task.episode_steps + 1} (the "
                           f"states of a {args.task} episode; got {args.frames})")
    if args.repeat != 1:
        raise RsbenchError("--repeat times the initial scene only; leave it out with --frames")
    out = Path(args.out)
    if out.exists() and not out.is_dir():
        raise FolderError(f"--out {out} is a file; give a folder for the frames")
    policy = args.policy or "demo"
    frames, steps, success = render_episode(args.task, args.seed, policy, args.frames,
                                            args.size)
    for path in write_frames(frames, out):
        print(path)
    print(f"{args.frames} frames of {args.task} seed {args.seed}, {policy} policy: "
          f"{steps} steps, {'success' if success else 'no success'} "
          f"({args.size}x{args.size})", file=sys.stderr)
    return 0



def add_parsers(sub: Subparsers) -> None:
    """Adds ``demo`` and ``render`` to a parser of one's own, each bound to its command as
    ``func`` (``rsbench`` itself finds them in ``benchmark.cli.main.COMMANDS``)."""
    add_tasks(sub)
    sub.choices["demo"].set_defaults(func=cmd_demo)
    sub.choices["render"].set_defaults(func=cmd_render)
