"""The kitchen task: scene facts, subtask order, determinism, frames, reward API, critic."""

import mujoco
import numpy as np
import pytest

from benchmark.floor.fm.standins import compose_program
from envs import _kitchen_scene as scene
from envs import get_task
from envs.base import record_episode

# Its module-scoped fixtures are built once: under --dist loadgroup the module runs in one worker.
pytestmark = pytest.mark.xdist_group("kitchen")


@pytest.fixture(scope="module")
def task():
    return get_task("kitchen")


def _set_joints(env, door: float | None = None, knob: float | None = None) -> None:
    """Puts the door and/or knob at an angle directly in the simulator (burner kept coupled)."""
    kitchen = env.unwrapped._kitchen
    if door is not None:
        kitchen.data.qpos[scene.QPOS_MICROWAVE] = door
    if knob is not None:
        kitchen.data.qpos[scene.QPOS_KNOB] = knob
        kitchen.data.qpos[scene.QPOS_BURNER] = knob / 174.0
    mujoco.mj_forward(kitchen.model, kitchen.data)


def test_scene_geometry_matches_the_simulator(task):
    env = task.make_env()
    env.reset(seed=0)
    kitchen = env.unwrapped._kitchen
    model, data = kitchen.model, kitchen.data
    assert model.joint("microwave").qposadr[0] == scene.QPOS_MICROWAVE
    assert model.joint("knob_Joint_2").qposadr[0] == scene.QPOS_KNOB
    assert model.joint("bottom_left_burner").qposadr[0] == scene.QPOS_BURNER
    assert np.allclose(data.site("knob2_site").xpos, scene.KNOB_POSITION_M, atol=1e-3)
    for door in (0.0, -0.5, -1.0):
        _set_joints(env, door=door)
        assert np.allclose(data.site("microhandle_site").xpos, scene.handle_position(door),
                           atol=2e-3)
    env.close()


def test_knob_before_microwave_is_not_success(task):
    env = task.make_env()
    env.reset(seed=1)
    _set_joints(env, knob=-0.9)
    _, reward, _, _, info = env.step(np.zeros(9, np.float32))
    assert info["knob_done"] and info["order_violated"] and not info["is_success"]
    _set_joints(env, door=-0.9)
    obs, reward, _, _, info = env.step(np.zeros(9, np.float32))
    assert info["microwave_done"] and info["knob_done"]
    assert not info["is_success"] and reward == -1.0
    assert obs["observation"][-1] == 1.0  # the order flag is observable
    env.close()


def test_microwave_then_knob_is_success(task):
    env = task.make_env()
    env.reset(seed=1)
    _set_joints(env, door=-0.9)
    _, _, _, _, info = env.step(np.zeros(9, np.float32))
    assert info["microwave_done_step"] == 1 and not info["is_success"]
    _set_joints(env, knob=-0.9)
    _, reward, _, _, info = env.step(np.zeros(9, np.float32))
    assert info["is_success"] and reward == 0.0 and info["knob_done_step"] == 2
    env.close()


def test_same_seed_gives_the_same_observations(task):
    def rollout(seed: int) -> np.ndarray:
        env = task.make_env()
        obs, _ = env.reset(seed=seed)
        rng = np.random.default_rng(7)
        rows = [obs["observation"]]
        for _ in range(15):
            obs, *_ = env.step(rng.uniform(-1, 1, 9).astype(np.float32))
            rows.append(obs["observation"])
        env.close()
        return np.array(rows)

    first = rollout(3)
    assert np.array_equal(first, rollout(3))
    assert not np.array_equal(first, rollout(4))  # the observation noise follows the seed


def test_frames_show_the_scene(task):
    episode = record_episode(task, None, seed=0, n_frames=2, size=64)
    frame = episode.frames[0]
    assert frame.shape == (64, 64, 3) and frame.dtype == np.uint8
    assert frame.std() > 20 and len(np.unique(frame.reshape(-1, 3), axis=0)) > 200


def test_demo_opens_the_microwave_before_the_knob(task):
    episode = record_episode(task, task.demo_policy, seed=task.eval_seeds(1)[0])
    info = episode.records[-1]["info"]
    assert episode.success
    assert 0 < info["microwave_done_step"] < info["knob_done_step"] < task.episode_steps


def test_reward_api_is_batched_and_consistent(task):
    api = task.reward_api()
    inputs = task.sample_reward_inputs(16, np.random.default_rng(0))
    achieved = inputs["achieved"]
    for name in ("microwave_angle", "knob_angle", "handle_distance", "knob_distance",
                 "microwave_done", "knob_done", "microwave_progress", "knob_progress",
                 "ordered_progress"):
        assert getattr(api, name)(achieved).shape == (16,), name
    assert api.microwave_handle_position(achieved).shape == (16, 3)
    assert api.subgoal_distance(achieved, inputs["subgoal"]).shape == (16,)
    done = np.array([[-0.8, -0.9, 0, 0, 0], [-0.2, -0.9, 0, 0, 0]])
    assert api.microwave_done(done).tolist() == [True, False]
    assert api.knob_done(done).tolist() == [True, True]
    assert api.ordered_progress(done)[1] == pytest.approx(0.2 / 0.75)


def test_standin_programs_compile_through_the_sandbox(task):
    from benchmark.floor.reward_code.program import compile_reward

    terms = [t.name for t in task.standin.dense_terms]
    inputs = task.sample_reward_inputs(8, np.random.default_rng(1))
    for k in (0, len(terms)):
        program = compile_reward(compose_program(task, terms[:k], k + 1), task)
        rewards = program(inputs["achieved"], inputs["subgoal"], inputs["goal"])
        assert rewards.shape == (8,) and np.isfinite(rewards).all()


def test_the_frame_critic_sees_the_knob_was_never_turned(task):
    from benchmark.floor.fm.request import attach_images, to_png
    from benchmark.floor.fm.standins import called_for, frame_diagnosis

    episode = record_episode(task, None, seed=task.eval_seeds(1)[0], n_frames=4, size=256)
    messages = attach_images([{"role": "user", "content": "Why did it fail?"}],
                             [to_png(f) for f in episode.frames])
    text = frame_diagnosis(task, messages)
    assert "the red burner glow never appeared" in text.lower() and not episode.success
    assert {"knob_distance", "knob_progress"} <= set(called_for(task, text, []))
