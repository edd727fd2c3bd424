"""Frames are keyed by what rendered them: the task, the seed and the actions up to them."""

import numpy as np

from envs import get_task
from envs.base import record_episode


def _episode(seed, push):
    task = get_task("maze_wall")
    return record_episode(task, lambda obs: np.array([push, 0.5], dtype=np.float32), seed,
                          n_frames=3, size=32)


def test_the_same_seed_and_actions_give_the_same_frame_keys_and_others_do_not():
    a, again = _episode(0, 0.5), _episode(0, 0.5)
    assert len(a.frame_sources) == len(a.frames) == 3
    assert a.frame_sources == again.frame_sources
    assert len(set(a.frame_sources)) == 3  # each frame of the episode is its own request
    assert _episode(1, 0.5).frame_sources[0] != a.frame_sources[0]  # another start
    other = _episode(0, -0.5).frame_sources
    assert other[0] == a.frame_sources[0] and other[1:] != a.frame_sources[1:]  # no action yet
    keyed = a.keyed_frames()
    assert [f.source for f in keyed] == a.frame_sources
    assert all(np.array_equal(f.pixels, p) for f, p in zip(keyed, a.frames))
