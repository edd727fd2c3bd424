"""RAPS: the primitive controllers on each task's robot, the argmax parameterisation, the
primitive-level replay, deployment and a harness run."""

import dataclasses

import numpy as np
import pytest
from conftest import contract_tasks

from benchmark.floor.context import RunContext
from benchmark.harness.config import flat_config
from benchmark.harness.runner import RunSpec, execute, plan
from envs import TASKS, get_task
from methods.raps import RAPS, PrimitiveBuffer, RAPSConfig
from methods.raps.primitives import PrimitiveExecutor, PrimitiveLibrary

FETCH_PRIMITIVES = ("move_delta", "lift", "drop", "grasp", "open")


def _library(task_name):
    robot = get_task(task_name).robot
    return PrimitiveLibrary(robot, robot.act_dim)


def _start(task_name, seed=0):
    env = get_task(task_name).make_env()
    obs, _ = env.reset(seed=seed)
    library = PrimitiveLibrary(get_task(task_name).robot, env.action_space.shape[0])
    executor = PrimitiveExecutor(library, max_steps=15, tol_m=0.01)
    executor.reset()
    return env, obs, library, executor


def _run(env, obs, library, executor, name, args=()):
    """Runs one primitive to its end; returns (obs after it, physical args, env steps)."""
    index = library.names.index(name)
    executor.start(obs, library.encode(index, args))
    steps = 0
    while (action := executor.step(obs)) is not None:
        assert env.action_space.contains(action)
        obs, *_ = env.step(action)
        steps += 1
    return obs, library.primitives[index].scale(args), steps


@pytest.mark.parametrize("task", ["pick_place", "reach"])
def test_lift_raises_the_gripper_and_keeps_x_y(task):
    env, obs, library, executor = _start(task)
    before = obs["observation"][:3].copy()
    obs, (height,), _ = _run(env, obs, library, executor, "lift", [0.5])
    assert 0.10 < height < 0.12  # an argument of 0.5 is 3/4 of the 0.15 m bound
    moved = obs["observation"][:3] - before
    assert abs(moved[2] - height) < 0.012
    assert np.abs(moved[:2]).max() < 0.004


@pytest.mark.parametrize("task,args", [("maze", [-0.8, -0.5]), ("maze_wall", [-0.6, 0.4]),
                                       ("pick_place", [0.6, -0.4, 0.3])])
def test_move_delta_moves_the_gripper_by_the_commanded_offset(task, args):
    env, obs, library, executor = _start(task)
    dims = library.primitives[0].n_args  # move_delta: one displacement per axis
    assert dims == len(args) == len(library.robot.read(obs).position)
    before = obs["observation"][:dims].copy()
    obs, offset, _ = _run(env, obs, library, executor, "move_delta", args)
    assert np.linalg.norm(offset) > 0.05
    assert np.linalg.norm(obs["observation"][:dims] - before - offset) < 0.015
    assert executor.reached


def test_the_maze_library_is_move_delta_only():
    assert _library("maze").names == ("move_delta",)
    assert _library("maze_wall").action_dim == 1 + 2


def test_grasp_closes_and_open_opens_the_fetch_fingers():
    env, obs, library, executor = _start("pick_place")
    width = lambda o: float(o["observation"][9:11].sum())  # noqa: E731
    obs, _, _ = _run(env, obs, library, executor, "open")
    opened = width(obs)
    obs, _, steps = _run(env, obs, library, executor, "grasp")
    closed = width(obs)
    assert closed < opened - 0.05 and steps < 15  # settled before the step limit
    # The finger state persists: a move after grasp keeps the fingers closed.
    obs, _, _ = _run(env, obs, library, executor, "lift", [0.0])
    assert width(obs) < opened - 0.05
    obs, _, _ = _run(env, obs, library, executor, "open")
    assert width(obs) > closed + 0.05


def test_kitchen_lift_raises_the_hand_and_rotate_turns_the_wrist():
    env, obs, library, executor = _start("kitchen")
    assert {"angled_forward", "rotate", "lift", "grasp"} <= set(library.names)
    hand = obs["achieved_goal"][2:5].copy()
    obs, (height,), _ = _run(env, obs, library, executor, "lift", [0.0])
    moved = obs["achieved_goal"][2:5] - hand
    assert abs(moved[2] - height) < 0.015 and np.abs(moved[:2]).max() < 0.01
    before = library.robot.read(obs).rotation
    obs, (angle,), _ = _run(env, obs, library, executor, "rotate", [0.6])
    after = library.robot.read(obs).rotation
    turn = before.T @ after  # in the hand's frame: a turn about its own z (approach) axis
    assert abs(np.arctan2(turn[1, 0], turn[0, 0]) - angle) < 0.06
    assert np.linalg.norm(after[:, 2] - before[:, 2]) < 0.02


def test_kitchen_angled_forward_moves_along_the_turned_heading():
    env, obs, library, executor = _start("kitchen")
    state = library.robot.read(obs)
    heading = state.rotation[:2, 2] / np.linalg.norm(state.rotation[:2, 2])
    obs, (distance, yaw), _ = _run(env, obs, library, executor, "angled_forward", [0.5, 1.0])
    c, s = np.cos(yaw), np.sin(yaw)
    expected = distance * np.array([c * heading[0] - s * heading[1],
                                    s * heading[0] + c * heading[1]])
    moved = library.robot.read(obs).position - state.position
    assert np.linalg.norm(moved[:2] - expected) < 0.015 and abs(moved[2]) < 0.01


def test_the_argmax_of_the_scores_picks_the_primitive_and_its_own_arguments():
    library = _library("pick_place")
    names = library.names
    assert names == FETCH_PRIMITIVES
    assert library.action_dim == 5 + 3 + 1 + 1
    action = np.zeros(library.action_dim)
    action[:5] = [0.1, 0.3, 0.7, -0.2, 0.69]  # drop has the largest score
    action[5:8] = [0.9, 0.9, 0.9]  # move_delta's arguments
    action[8] = -0.9  # lift's
    action[9] = 0.4  # drop's
    index, args = library.decode(action)
    assert names[index] == "drop" and args.tolist() == [0.4]
    action[1] = 0.8  # now lift wins, with its own slice
    index, args = library.decode(action)
    assert names[index] == "lift" and args.tolist() == [-0.9]
    action[0] = 1.0
    index, args = library.decode(action)
    assert names[index] == "move_delta" and args.tolist() == [0.9, 0.9, 0.9]
    # Executing it: drop lowers the gripper by drop's scaled argument, not lift's.
    env, obs, library, executor = _start("pick_place")
    action[:5] = [0.0, 0.0, 1.0, 0.0, 0.0]
    z = obs["observation"][2]
    assert names[executor.start(obs, action)] == "drop"
    while (low := executor.step(obs)) is not None:
        obs, *_ = env.step(low)
    depth = library.primitives[2].scale([0.4])[0]
    assert abs((z - obs["observation"][2]) - depth) < 0.012


def test_a_primitive_stops_at_its_step_limit_and_takes_at_least_one_step():
    env, obs, library, _ = _start("pick_place")
    executor = PrimitiveExecutor(library, max_steps=3, tol_m=1e-9)  # never reached
    executor.start(obs, library.encode(1, [1.0]))
    actions = []
    while (low := executor.step(obs)) is not None:
        actions.append(low)
        obs, *_ = env.step(low)
    assert len(actions) == 3 and not executor.reached
    executor = PrimitiveExecutor(library, max_steps=3, tol_m=0.01)
    executor.start(obs, library.encode(0, [0.0, 0.0, 0.0]))  # already at its target
    assert executor.step(obs) is not None  # one step all the same
    assert executor.step(env.step(np.zeros(4, np.float32))[0]) is None and executor.reached


def test_each_task_spec_gives_its_robots_library():
    assert _library("bin").names == _library("reach").names == FETCH_PRIMITIVES
    assert _library("mw/drawer-open-v3").names == FETCH_PRIMITIVES
    assert _library("kitchen").names == ("move_delta", "lift", "drop", "angled_forward",
                                         "rotate", "grasp", "open")
    assert get_task("maze").robot is get_task("maze_wall").robot
    assert get_task("pick_place").robot is get_task("bin").robot
    kitchen = _library("kitchen").primitives
    forward = kitchen[3]
    assert forward.low == (0.0, -forward.high[1])  # a distance from 0, a yaw either way
    assert kitchen[0].low == tuple(-b for b in kitchen[0].high)


@pytest.mark.parametrize("task", [t for t in contract_tasks() if TASKS.get(t).robot])
def test_a_robot_control_matches_its_env(task):
    spec = get_task(task)
    env = spec.make_env()
    obs, _ = env.reset(seed=0)
    assert spec.robot.act_dim == env.action_space.shape[0]
    library = PrimitiveLibrary(spec.robot, env.action_space.shape[0])
    state = spec.robot.read(obs)
    assert len(state.position) == library.primitives[0].n_args
    action = spec.robot.command(obs, state, state.position, state.rotation, False)
    assert env.action_space.contains(action)


def test_a_robot_control_is_checked_against_the_env_and_the_library():
    maze = get_task("maze").robot
    with pytest.raises(ValueError, match="drives 2 action entries, but the env has 4"):
        PrimitiveLibrary(maze, 4)
    waving = dataclasses.replace(maze, primitives=maze.primitives + (("wave", ()),))
    with pytest.raises(ValueError, match="unknown primitive 'wave'"):
        PrimitiveLibrary(waving, 2)
    grasping = dataclasses.replace(maze, primitives=maze.primitives + (("grasp", ()),))
    with pytest.raises(ValueError, match="finger_settle"):
        PrimitiveLibrary(grasping, 2)


def test_raps_refuses_a_task_without_a_robot(tmp_path):
    task = dataclasses.replace(get_task("reach"), robot=None)
    with pytest.raises(ValueError, match="'reach' has no TaskSpec.robot"):
        RAPS(task, flat_config(RAPSConfig, hidden=16, layers=1), RunContext(0, tmp_path, log=None))


def test_relabelled_calls_are_rewarded_over_every_step_of_the_primitive():
    buf = PrimitiveBuffer(capacity=8, k=3)
    # One episode of two calls (obs = call id) on a 1-D goal: call 0 took 3 steps (achieved
    # 1, 2, 3), call 1 took 2 (achieved 4, 5; its window padded with 0); the stored goal 100
    # was never reached, so the env returns were -3 and -2. Call 1 ended the episode.
    window = np.array([[[1.0], [2.0], [3.0]], [[4.0], [5.0], [0.0]]], np.float32)
    buf.add_episode(obs=np.array([[0.0], [1.0]]), goal=np.full((2, 1), 100.0),
                    action=np.zeros((2, 1)), next_obs=np.zeros((2, 1)),
                    next_achieved=np.array([[3.0], [5.0]]), window=window,
                    steps=np.array([3, 2]), env_return=np.array([-3.0, -2.0]),
                    terminated=np.array([False, True]))
    reward_fn = lambda a, g, info: -(np.abs(a - g)[:, 0] > 0.5).astype(float)  # noqa: E731
    kept = buf.sample(64, np.random.default_rng(0), 0.0, reward_fn)
    call = kept.obs[:, 0].astype(int)
    assert (kept.goal == 100.0).all() and set(call.tolist()) == {0, 1}
    assert (kept.reward == np.where(call == 0, -3.0, -2.0)).all()
    assert (kept.done == (call == 1)).all()  # terminated, and the goal is the episode's
    relabelled = buf.sample(256, np.random.default_rng(1), 1.0, reward_fn)
    call = relabelled.obs[:, 0].astype(int)
    seen = set(zip(call.tolist(), relabelled.goal[:, 0].tolist(), relabelled.reward.tolist()))
    # Goals are achieved after this call or a later one of the episode; the reward sums the
    # new goal's -1/0 over the call's own steps (0 only on the step that meets it) and never
    # over the padding (which would give call 1 -2 for goal 5).
    assert seen == {(0, 3.0, -2.0), (0, 5.0, -3.0), (1, 5.0, -1.0)}
    assert not relabelled.done.any()


def test_act_keeps_the_primitive_and_asks_the_policy_only_when_it_ends(tmp_path):
    task = get_task("pick_place")
    cfg = flat_config(RAPSConfig, hidden=16, layers=1, batch_size=16)
    method = RAPS(task, cfg, RunContext(0, tmp_path, log=None))
    queries = []
    policy = method.agent.act
    method.agent.act = lambda x, det: queries.append(det) or policy(x, det)
    env = task.make_env()
    obs, _ = env.reset(seed=5)
    method.reset_episode()
    actions = []
    for _ in range(task.episode_steps):
        actions.append(method.act(obs))
        obs, *_ = env.step(actions[-1])
    assert all(queries) and 1 <= len(queries) < task.episode_steps
    # Deterministic: the same episode again, after a reset, gives the same actions.
    obs, _ = env.reset(seed=5)
    method.reset_episode()
    again = []
    for _ in range(task.episode_steps):
        again.append(method.act(obs))
        obs, *_ = env.step(again[-1])
    assert np.array_equal(np.array(actions), np.array(again))


def test_a_smoke_run_finishes_on_pick_place_and_logs_primitive_usage(tmp_path, isolated_fm_cache):
    planned = plan(RunSpec("smoke", "pick_place", "raps", 0), tmp_path)
    assert execute(planned)["status"] == "finished"
    rows = (planned.run_dir / "train.csv").read_text()
    for name in ("success_rate", "primitive_grasp_frac", "primitive_lift_frac",
                 "critic_loss", "steps_per_primitive"):
        assert f"train/{name}" in rows
