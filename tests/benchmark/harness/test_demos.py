"""The demo/render commands and the Meta-World adapter."""

import argparse
import io
import warnings

import numpy as np
import pytest
from PIL import Image

from benchmark.cli.tasks import add_parsers, demo_success, render_initial
from benchmark.floor.errors import RsbenchError
from envs import TASKS, get_task


def test_demo_success_and_render_initial(tmp_path):
    rate, steps_per_s = demo_success("reach", 2)
    assert rate == 1.0 and steps_per_s > 0
    out, _ = render_initial("reach", 0, tmp_path / "scene.png", size=48)
    image = np.asarray(Image.open(io.BytesIO(out.read_bytes())))
    assert image.shape == (48, 48, 3) and image.std() > 10


def test_cli_parsers_render_a_png(tmp_path, capsys):
    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    add_parsers(sub)
    for name in ("demo", "render"):
        assert all(a.help for a in sub.choices[name]._actions)
    args = parser.parse_args(["render", "--task", "reach", "--out", str(tmp_path / "r.png"),
                              "--size", "32"])
    assert args.func(args) == 0 and (tmp_path / "r.png").stat().st_size > 0
    args = parser.parse_args(["demo", "--task", "reach", "--episodes", "0"])
    with pytest.raises(RsbenchError, match="at least 1"):
        args.func(args)


# ----- Meta-World adapter ------------------------------------------------------------------

MW_TASKS = ["mw/reach-v3", "mw/pick-place-v3", "mw/drawer-open-v3"]


def test_representative_and_below_90_tags():
    tagged = sorted(n for n in TASKS.names() if "representative" in TASKS.get(n).tags)
    assert tagged == sorted(MW_TASKS)
    assert "demo-below-90" in TASKS.get("mw/peg-insert-side-v3").tags
    assert "demo-below-90" not in TASKS.get("mw/reach-v3").tags


def test_every_metaworld_v3_env_is_registered():
    import metaworld
    from metaworld.sawyer_xyz_env import SawyerXYZEnv

    from envs.metaworld_tasks import HAND_HIGH_M, HAND_LOW_M

    names = [n.removeprefix("mw/") for n in TASKS.names() if n.startswith("mw/")]
    assert names == list(metaworld.ALL_V3_ENVIRONMENTS)
    assert np.allclose(SawyerXYZEnv._HAND_SPACE.low, HAND_LOW_M)
    assert np.allclose(SawyerXYZEnv._HAND_SPACE.high, HAND_HIGH_M)


@pytest.mark.parametrize("name", MW_TASKS)
def test_metaworld_goals_come_from_the_observation(name):
    task = get_task(name)
    env = task.make_env()
    obs, info = env.reset(seed=11)
    flat = obs["observation"]
    tracked = slice(0, 3) if name == "mw/reach-v3" else slice(4, 7)
    assert np.array_equal(obs["achieved_goal"], flat[tracked])
    assert np.array_equal(obs["desired_goal"], flat[36:39]) and np.any(flat[36:39] != 0)
    assert info["is_success"] is False
    first_goal = obs["desired_goal"]
    again, _ = env.reset(seed=11)
    other, _ = env.reset(seed=12)
    assert np.array_equal(again["observation"], flat)  # placements follow the seed
    assert not np.array_equal(other["desired_goal"], first_goal)
    env.close()


@pytest.mark.parametrize("name", MW_TASKS)
def test_metaworld_success_is_metaworlds_and_ends_the_episode(name):
    task = get_task(name)
    env = task.make_env()
    obs, _ = env.reset(seed=task.eval_seeds(1)[0])
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # the scripted policies warn about clipped gains
        steps = 0
        while steps < task.episode_steps:
            obs, reward, terminated, truncated, info = env.step(task.demo_policy(obs))
            steps += 1
            assert info["is_success"] == bool(info["success"])
            assert reward == (0.0 if info["is_success"] else -1.0)
            if terminated or truncated:
                break
    assert terminated and info["is_success"] and steps < task.episode_steps
    env.close()


def test_metaworld_frame_shows_the_scene():
    from envs.base import record_episode

    episode = record_episode(get_task("mw/pick-place-v3"), None, seed=0, n_frames=1, size=64)
    frame = episode.frames[0]
    assert frame.shape == (64, 64, 3) and frame.std() > 15
