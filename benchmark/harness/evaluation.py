"""The evaluation protocol, the same for every method.

Each evaluation plays ``episodes`` episodes of the task on its fixed eval seeds with the
method's deterministic ``act``. An episode counts as a success when ``info["is_success"]`` is
true at its last step (termination or the time limit), the convention of Gymnasium-Robotics.

Latency-aware evaluation (``run.latency_aware``, issue 16) plays the same episodes a second
time for a method with a model in the control loop (``Method.model_in_loop``: cap, direct_vlm),
with the method told to hold its model's last answer while a call is in flight
(``Method.hold_for_latency``), for ceil(latency / control period) env steps. The ordinary
evaluation is unchanged, and a method without a model in the loop is evaluated once, as
without the setting.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass

import gymnasium as gym
import numpy as np

from benchmark.floor.errors import ConfigError
from envs.base import TaskSpec
from methods.base import Method
from methods.core.model_in_loop import HeldAnswers, LatencyClock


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


def control_period_s(env: gym.Env) -> float:
    """Returns the seconds one step of ``env`` stands for: the first positive ``dt`` of the
    unwrapped env or of a Gymnasium env it holds, two levels deep.

    Fetch tasks have it on the unwrapped env (MuJoCo robot envs: n_substeps x timestep, 0.04
    s); the kitchen holds Gymnasium-Robotics' KitchenEnv, whose ``robot_env`` has it (0.08
    s); Meta-World tasks hold the Sawyer env (0.0125 s). Fallback: 1 / ``render_fps`` of the
    env's metadata (Gymnasium's MuJoCo envs set it to 1 / dt); an env with neither is refused.
    """
    layer = [env.unwrapped]
    for _depth in range(3):
        for obj in layer:
            dt = getattr(obj, "dt", None)
            if isinstance(dt, (int, float)) and math.isfinite(dt) and dt > 0:
                return float(dt)
        layer = [v for obj in layer for v in vars(obj).values() if isinstance(v, gym.Env)]
    fps = env.unwrapped.metadata.get("render_fps")
    if isinstance(fps, (int, float)) and fps > 0:
        return 1.0 / float(fps)
    raise ConfigError(f"run.latency_aware: cannot tell the control period of "
                      f"{type(env.unwrapped).__name__} (no dt, no render_fps in its metadata); "
                      "evaluate this task without latency-aware evaluation")


def evaluate_latency_aware(task: TaskSpec, method: Method, episodes: int, env: gym.Env,
                           standin_latency_s: float) -> tuple[EvalResult, HeldAnswers] | None:
    """Plays the evaluation episodes with the method's model answers held for their latency
    (module docstring); returns the result and the method's record of its calls, or None for
    a method without a model in the loop.

    Args:
        standin_latency_s: latency of an offline stand-in's call (``fm.standin_latency_s``).
    """
    if not method.model_in_loop:
        return None
    held = method.hold_for_latency(LatencyClock(control_period_s(env), standin_latency_s))
    if held is None:
        raise TypeError(f"method '{method.name}' has a model in the loop but no "
                        "hold_for_latency")
    try:
        result = evaluate(task, method.act, episodes, env=env, reset=method.reset_episode)
    finally:
        method.hold_for_latency(None)
    return result, held
