"""render_frame: a frame stays the scene after another env's GL context is freed."""

import gymnasium as gym
import numpy as np
import pytest

from envs.base import get_task, render_frame


@pytest.mark.parametrize("name", ["maze_wall", "kitchen", "mw/door-open-v3"])
def test_a_frame_after_another_env_closes_is_the_scene_not_black(name):
    # Closing an env frees its EGL context with eglReleaseThread, which leaves no context
    # current: a plain render of the other env then reads back zeros.
    task = get_task(name)
    make = lambda: gym.make(task.env_id, render_mode="rgb_array", width=48, height=48)  # noqa: E731
    other, env = make(), make()
    try:
        other.reset(seed=0)
        env.reset(seed=0)
        render_frame(other)
        before = render_frame(env)
        assert before.any()
        other.close()
        after = render_frame(env)
        np.testing.assert_array_equal(after, before)
    finally:
        env.close()
