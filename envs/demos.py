"""Scripted demonstrations: record them to a file, load them back, measure and picture them.

The paper gives pick-and-place and kitchen one demonstration each, imitated at the low level
(DESIGN.md section 1); ``record_demonstrations`` writes such episodes from a task's scripted
``demo_policy``. A file is one ``.npz`` archive: a JSON ``header`` (format, task, env id,
episode length, seeds) and, per episode ``k`` (``ep{k:04d}_...``), the observation dict's
arrays with one row per step plus the initial one (``observation``, ``achieved_goal``,
``desired_goal``: T+1 rows), the ``actions``, ``rewards``, ``terminated``/``truncated``
(T rows) and ``success`` (``info["is_success"]`` at the last step, the evaluation protocol).

Demonstration seeds start at ``DEMO_SEED_BASE``, away from the eval seeds (1_000_000 + i) so
that imitating a demonstration never means having seen an evaluation start state.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from benchmark.errors import RsbenchError
from envs.base import TaskSpec, get_task

FORMAT = "rsbench-demonstrations/1"
DEMO_SEED_BASE = 2_000_000
OBS_KEYS = ("observation", "achieved_goal", "desired_goal")


@dataclass(frozen=True)
class DemoEpisode:
    """One recorded episode."""

    seed: int
    """The env seed it was played from."""
    observations: dict[str, np.ndarray]
    """Observation dict entries, each with T+1 rows (the reset observation first)."""
    actions: np.ndarray
    """Actions taken, (T, action dim)."""
    rewards: np.ndarray
    """Env rewards, (T,)."""
    terminated: np.ndarray
    """Per-step termination flags, (T,)."""
    truncated: np.ndarray
    """Per-step truncation flags, (T,)."""
    success: bool
    """``info["is_success"]`` at the last step."""


@dataclass(frozen=True)
class Demonstrations:
    """A loaded demonstration file."""

    header: dict
    """The file's JSON header (format, task, env_id, episode_steps, seeds)."""
    episodes: list[DemoEpisode]

    @property
    def success_rate(self) -> float:
        """Returns the fraction of episodes that ended in success."""
        return float(np.mean([e.success for e in self.episodes])) if self.episodes else 0.0


def play_episode(task: TaskSpec, policy: Callable[[dict[str, np.ndarray]], np.ndarray],
                 seed: int, env=None) -> DemoEpisode:
    """Plays one episode of ``policy`` from ``seed`` and keeps every step."""
    own = env is None
    env = env or task.make_env()
    try:
        obs, info = env.reset(seed=seed)
        rows = {k: [np.asarray(obs[k])] for k in OBS_KEYS}
        actions, rewards, terms, truncs = [], [], [], []
        done = False
        while not done:
            action = np.asarray(policy(obs), dtype=env.action_space.dtype)
            obs, reward, terminated, truncated, info = env.step(action)
            for k in OBS_KEYS:
                rows[k].append(np.asarray(obs[k]))
            actions.append(action)
            rewards.append(float(reward))
            terms.append(bool(terminated))
            truncs.append(bool(truncated))
            done = terminated or truncated
    finally:
        if own:
            env.close()
    return DemoEpisode(seed, {k: np.stack(v) for k, v in rows.items()}, np.stack(actions),
                       np.asarray(rewards), np.asarray(terms), np.asarray(truncs),
                       bool(info.get("is_success", False)))


def record_demonstrations(task_name: str, episodes: int, path: str | Path,
                          seeds: Sequence[int] | None = None) -> Demonstrations:
    """Plays the task's scripted demonstration for ``episodes`` seeded episodes and saves them.

    Args:
        task_name: registered task name.
        episodes: number of episodes.
        path: output file; ``.npz`` is appended when missing.
        seeds: env seeds, one per episode (default ``DEMO_SEED_BASE + i``).
    """
    task = get_task(task_name)
    seeds = list(seeds) if seeds is not None else [DEMO_SEED_BASE + i for i in range(episodes)]
    if len(seeds) != episodes:
        raise RsbenchError(f"{len(seeds)} seeds given for {episodes} episodes; give one each")
    env = task.make_env()
    try:
        played = [play_episode(task, task.demo_policy, s, env) for s in seeds]
    finally:
        env.close()
    header = {"format": FORMAT, "task": task.name, "env_id": task.env_id,
              "episode_steps": task.episode_steps, "seeds": seeds,
              "successes": [e.success for e in played]}
    arrays: dict[str, np.ndarray] = {"header": np.array(json.dumps(header))}
    for k, e in enumerate(played):
        for key, value in e.observations.items():
            arrays[f"ep{k:04d}_{key}"] = value
        arrays.update({f"ep{k:04d}_actions": e.actions, f"ep{k:04d}_rewards": e.rewards,
                       f"ep{k:04d}_terminated": e.terminated,
                       f"ep{k:04d}_truncated": e.truncated,
                       f"ep{k:04d}_success": np.array(e.success)})
    path = Path(path)
    path = path if path.suffix == ".npz" else path.with_name(path.name + ".npz")
    path.parent.mkdir(parents=True, exist_ok=True)
    np.savez_compressed(path, **arrays)
    return Demonstrations(header, played)


def load_demonstrations(path: str | Path) -> Demonstrations:
    """Loads a file written by ``record_demonstrations``."""
    path = Path(path)
    if not path.is_file():
        raise RsbenchError(f"no demonstration file at {path}; record one with "
                           f"envs.demos.record_demonstrations")
    with np.load(path, allow_pickle=False) as data:
        header = json.loads(str(data["header"]))
        if header.get("format") != FORMAT:
            raise RsbenchError(f"{path} is not an rsbench demonstration file "
                               f"(format {header.get('format')!r}, expected {FORMAT!r})")
        episodes = []
        for k, seed in enumerate(header["seeds"]):
            get = lambda name, k=k: data[f"ep{k:04d}_{name}"]  # noqa: E731
            episodes.append(DemoEpisode(
                int(seed), {key: get(key) for key in OBS_KEYS}, get("actions"),
                get("rewards"), get("terminated"), get("truncated"), bool(get("success"))))
    return Demonstrations(header, episodes)


def demo_success(task_name: str, episodes: int) -> tuple[float, float]:
    """Returns (success rate, env steps per second) of the scripted demo on the eval seeds.

    Uses the evaluation protocol of every method (``benchmark.evaluation.evaluate``); the
    rate counts the policy's own time too.
    """
    from benchmark.evaluation import evaluate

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
