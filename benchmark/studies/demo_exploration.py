"""How much exploration the scripted demonstrations survive, per task (issue 29, lever 3).

Plays each task's scripted demo with the learners' exploration applied to its actions: with
probability ``random_eps`` an action is uniform in [-1, 1] (its finger entries too, or, with
fingers kept, the demo's own finger command), otherwise the demo's action plus Gaussian noise
of std ``noise_eps``. A setting under which the demo itself fails breaks what a learner
would have to find. It also reports how many steps the clean demo needs to grasp (the first
step the task's ``holding`` test passes) and to first change the subgoal space's object
entries by more than their tolerance, which bounds the window ``k`` a subgoal needs.

Usage: python -m benchmark.studies.demo_exploration [--tasks pick_place,bin,kitchen]
       [--episodes 40]
"""

from __future__ import annotations

import argparse
import json
from typing import Any

import numpy as np

SETTINGS = [(0.0, 0.0, True), (0.1, 0.05, True), (0.1, 0.05, False), (0.2, 0.05, True),
            (0.2, 0.05, False), (0.3, 0.2, True), (0.3, 0.2, False),
            (0.0, 0.1, True), (0.0, 0.2, True), (0.0, 0.3, True)]
"""(random_eps, noise_eps, random_fingers) settings played. The last three add noise alone,
as noisy demonstrations (``demos.noise``) execute their actions: a demonstration that fails
under its noise shows the learner no way to the goal."""


def play(task: Any, env: Any, seed: int, rng: np.random.Generator, random_eps: float,
         noise_eps: float, random_fingers: bool) -> tuple[bool, int, int]:
    """One demo episode under exploration; returns (success, first held step, first step
    the object entries moved past their tolerance), -1 for a step never reached."""
    obs, _ = env.reset(seed=seed)
    space = task.subgoal_space
    # The object entries: the paper's subgoal space (the block; the door and knob angles).
    objects = list(task.subgoals("paper").indices)
    tol = np.asarray(space.tolerances)[[space.indices.index(i) for i in objects]]
    start = np.asarray(obs["achieved_goal"])[objects]
    held_at, moved_at, info, done, t = -1, -1, {}, False, 0
    fingers = list(task.finger_actions)
    while not done:
        action = np.asarray(task.demo_policy(obs), dtype=np.float32)
        if rng.random() < random_eps:
            uniform = rng.uniform(-1.0, 1.0, len(action)).astype(np.float32)
            if not random_fingers:
                uniform[fingers] = action[fingers]
            action = uniform
        else:
            action = np.clip(action + noise_eps * rng.standard_normal(len(action)), -1, 1)
        obs, _, terminated, truncated, info = env.step(action.astype(np.float32))
        t += 1
        if held_at < 0 and task.holding is not None and task.holding(obs):
            held_at = t
        if moved_at < 0 and np.any(np.abs(np.asarray(obs["achieved_goal"])[objects] - start)
                                   > tol):
            moved_at = t
        done = terminated or truncated
    return bool(info.get("is_success", False)), held_at, moved_at


def main(argv: list[str] | None = None) -> None:
    """Prints, per task and setting, the demo's success over ``--episodes`` episodes."""
    from envs.base import get_task

    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--tasks", default="pick_place,bin,kitchen")
    parser.add_argument("--episodes", type=int, default=40)
    args = parser.parse_args(argv)
    out = {}
    for name in args.tasks.split(","):
        task = get_task(name)
        env = task.make_env()
        clean = [play(task, env, 10_000 + i, np.random.default_rng(i), 0.0, 0.0, True)
                 for i in range(min(args.episodes, 10))]
        held = [h for _, h, _ in clean if h >= 0]
        moved = [m for _, _, m in clean if m >= 0]
        print(f"{name}: clean demo holds at steps {min(held, default=-1)}-"
              f"{max(held, default=-1)}, first moves an object past its tolerance at "
              f"{min(moved, default=-1)}-{max(moved, default=-1)}")
        rows = []
        for random_eps, noise_eps, fingers in SETTINGS:
            rng = np.random.default_rng(0)
            wins = sum(play(task, env, 10_000 + i, rng, random_eps, noise_eps, fingers)[0]
                       for i in range(args.episodes))
            rows.append({"random_eps": random_eps, "noise_eps": noise_eps,
                         "random_fingers": fingers, "success": wins, "of": args.episodes})
            print(f"  random_eps {random_eps:.1f} noise {noise_eps:.2f} fingers "
                  f"{'random' if fingers else 'kept  '}: {wins}/{args.episodes}")
        out[name] = {"held_steps": held, "moved_steps": moved, "settings": rows}
        env.close()
    print(json.dumps(out))


if __name__ == "__main__":
    main()
