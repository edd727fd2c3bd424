"""render_frame: a frame stays the scene after another env's GL context is freed."""

import numpy as np
import pytest

from envs.base import get_task, render_frame


@pytest.mark.parametrize("name", ["maze_wall", "kitchen", "mw/door-open-v3"])
def test_a_frame_after_another_env_closes_is_the_scene_not_black(name):
    # Closing an env frees its EGL context with eglReleaseThread, which leaves no context
    # current: a plain render of the other env then reads back zeros.
    task = get_task(name)
    other, env = (task.make_env(render_mode="rgb_array", size=48) for _ in range(2))
    try:
        other.reset(seed=0)
        env.reset(seed=0)
        render_frame(other)  # gives it a context of its own, which its close frees
        before = render_frame(env)
        assert before.any()
        other.close()
        after = render_frame(env)
        np.testing.assert_array_equal(after, before)
    finally:
        env.close()
