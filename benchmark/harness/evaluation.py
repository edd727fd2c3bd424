"""The evaluation protocol, the same for every method.

Each evaluation plays ``episodes`` episodes of the task on its fixed eval seeds with the
method's deterministic ``act``. An episode counts as a success when ``info["is_success"]`` is
true at its last step (termination or the time limit), the convention of Gymnasium-Robotics.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from envs.base import TaskSpec


@dataclass(frozen=True)
class EvalResult:
    """Outcome of one evaluation."""

    episodes: int
    success_rate: float
    mean_return: float
    first_path: list[list[float]] | None = None
    """The first episode's subgoal-space states (reset, then after every step), rounded to
    0.1 mm: what the case-study figure draws."""


def evaluate(
    task: TaskSpec,
    act: Callable[[dict[str, np.ndarray]], np.ndarray],
    episodes: int,
    env: gym.Env | None = None,
    reset: Callable[[], None] | None = None,
) -> EvalResult:
    """Plays ``episodes`` episodes on the task's fixed eval seeds and scores them.

    Args:
        task: the task.
        act: the deployment policy (observation dict -> action).
        episodes: number of episodes (seeds ``task.eval_seeds(episodes)``).
        env: an env of the task to reuse; one is created (and closed) when None.
        reset: called before each episode (``Method.reset_episode``).
    """
    own_env = env is None
    env = env or task.make_env()
    successes, returns, path = [], [], []
    idx = list(task.subgoal_space.indices)
    try:
        for i, seed in enumerate(task.eval_seeds(episodes)):
            obs, info = env.reset(seed=seed)
            if reset is not None:
                reset()
            total, done = 0.0, False
            while not done:
                if i == 0:
                    path.append(np.round(obs["achieved_goal"][idx], 4).tolist())
                obs, reward, terminated, truncated, info = env.step(act(obs))
                total += float(reward)
                done = terminated or truncated
            if i == 0:
                path.append(np.round(obs["achieved_goal"][idx], 4).tolist())
            successes.append(float(bool(info.get("is_success", False))))
            returns.append(total)
    finally:
        if own_env:
            env.close()
    return EvalResult(episodes, float(np.mean(successes)), float(np.mean(returns)), path)
