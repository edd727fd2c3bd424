"""Reset to a saved state: ``env.unwrapped.save_state()`` and ``reset(options={"state": ...})``.

A state saved along a task's scripted demo, restored in a fresh env under another seed, gives
back the recorded observation and replays the recorded steps bit for bit (the kitchen too,
whose observation noise and position targets carry over); a restore leaves nothing behind in
later resets; a malformed state is refused.
"""

import pickle
from typing import Any

import gymnasium as gym
import numpy as np
import pytest

from envs.base import get_task

# (task, step at which the state is saved, steps replayed after it): the Fetch states are
# mid-grasp, the kitchen's on the way to the microwave handle.
CASES = [("pick_place", 12, 10), ("bin", 12, 10), ("kitchen", 40, 10)]


def _equal(a: dict, b: dict) -> bool:
    """True when two observation or info dicts hold the same keys and exactly equal values."""
    return a.keys() == b.keys() and all(np.array_equal(a[k], b[k]) for k in a)


def _save_state(env: gym.Env) -> dict[str, np.ndarray]:
    """Returns ``env.unwrapped.save_state()`` (an rsbench method, unknown to gym.Env)."""
    unwrapped: Any = env.unwrapped
    return unwrapped.save_state()


def _play_demo(name: str, save_at: int, n: int):
    """Plays the demo from seed 123; returns the state saved at ``save_at``, the observation
    there, and the next ``n`` (action, obs, reward, terminated, truncated, info) steps."""
    task = get_task(name)
    env = task.make_env()
    obs, _ = env.reset(seed=123)
    for _ in range(save_at):
        obs, *_ = env.step(task.demo_policy(obs))
    saved, saved_obs, steps = _save_state(env), obs, []
    for _ in range(n):
        action = task.demo_policy(obs)
        obs, *rest = env.step(action)
        steps.append((action, obs, *rest))
    env.close()
    return saved, saved_obs, steps


@pytest.mark.parametrize(("name", "save_at", "n"), CASES)
def test_restored_state_replays_the_recorded_steps(name, save_at, n):
    saved, saved_obs, steps = _play_demo(name, save_at, n)
    assert all(isinstance(v, np.ndarray) for v in saved.values())
    saved = pickle.loads(pickle.dumps(saved))  # stored states travel pickled (torch.save)
    env = get_task(name).make_env()
    obs, info = env.reset(seed=999, options={"state": saved})
    assert _equal(obs, saved_obs)
    assert isinstance(info, dict)
    for i, (action, rec_obs, *rec_rest) in enumerate(steps):
        obs, reward, terminated, truncated, info = env.step(action)
        assert _equal(obs, rec_obs), f"observation differs {i + 1} steps after the restore"
        assert (reward, terminated, truncated) == tuple(rec_rest[:3])
        assert _equal(info, rec_rest[3]), f"info differs {i + 1} steps after the restore"
    env.close()


@pytest.mark.parametrize(("name", "save_at", "n"), CASES)
def test_a_restore_leaves_nothing_behind(name, save_at, n):
    saved, _, _ = _play_demo(name, save_at, 0)
    task = get_task(name)
    restored, fresh = task.make_env(), task.make_env()
    restored.reset(seed=999, options={"state": saved})
    fresh.reset(seed=999)
    # The restore drew the seeded reset as usual, so the generators agree afterwards.
    assert _equal(restored.reset()[0], fresh.reset()[0])
    restored.reset(seed=5, options={"state": saved})
    assert _equal(restored.reset(seed=7)[0], fresh.reset(seed=7)[0])
    # Options without a state are a plain reset.
    assert _equal(restored.reset(seed=3, options={})[0], fresh.reset(seed=3)[0])
    restored.close()
    fresh.close()


@pytest.mark.parametrize("name", ["pick_place", "bin", "kitchen"])
def test_a_malformed_state_is_refused(name):
    env = get_task(name).make_env()
    env.reset(seed=0)
    saved = _save_state(env)
    missing = {k: v for k, v in saved.items() if k != "qpos"}
    with pytest.raises(ValueError, match="missing keys \\['qpos'\\]"):
        env.reset(seed=0, options={"state": missing})
    with pytest.raises(ValueError, match="unknown keys \\['extra'\\]"):
        env.reset(seed=0, options={"state": {**saved, "extra": np.zeros(1)}})
    with pytest.raises(ValueError, match="'qvel' has shape"):
        env.reset(seed=0, options={"state": {**saved, "qvel": saved["qvel"][:-1]}})
    with pytest.raises(ValueError, match="must be the dict"):
        env.reset(seed=0, options={"state": None})
    env.close()
