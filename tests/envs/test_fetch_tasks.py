"""Tests of the Fetch tasks (maze, maze_wall, pick_place, bin): layouts, walls, goals, success
rules, determinism, frames, summaries and the stand-ins' reward programs."""

from __future__ import annotations

from collections import deque

import gymnasium as gym
import numpy as np
import pytest

from envs import TASKS
from envs._maze_scene import (
    CELL_M,
    GRID_N,
    GRID_X_MAX_M,
    GRID_Y_MAX_M,
    bfs_path,
    cell_of,
    four_rooms,
)
from envs.base import record_episode

FETCH_TASKS = ("maze", "maze_wall", "pick_place", "bin")


def _components(free: np.ndarray) -> int:
    """Counts 4-connected components of free cells."""
    seen = np.zeros_like(free, dtype=bool)
    count = 0
    for start in zip(*np.nonzero(free)):
        if seen[start]:
            continue
        count += 1
        queue = deque([start])
        seen[start] = True
        while queue:
            r, c = queue.popleft()
            for nr, nc in ((r + 1, c), (r - 1, c), (r, c + 1), (r, c - 1)):
                if 0 <= nr < GRID_N and 0 <= nc < GRID_N and free[nr, nc] and not seen[nr, nc]:
                    seen[nr, nc] = True
                    queue.append((nr, nc))
    return count


def test_four_room_layouts_follow_the_paper_rules():
    rng = np.random.default_rng(0)
    for _ in range(200):
        layout = four_rooms(rng)
        walls = layout.walls > 0.5
        cols = [c for c in range(GRID_N) if walls[:, c].sum() >= GRID_N - 2]
        rows = [r for r in range(GRID_N) if walls[r, :].sum() >= GRID_N - 2]
        assert len(cols) == 1 and len(rows) == 1
        c, r = cols[0], rows[0]
        assert 1 <= c <= GRID_N - 2 and 1 <= r <= GRID_N - 2
        segments = [walls[:r, c], walls[r + 1:, c], walls[r, :c], walls[r, c + 1:]]
        assert [int((~s).sum()) for s in segments] == [1, 1, 1, 1]  # one gate per segment
        assert walls[r, c] and walls.sum() == 2 * GRID_N - 1 - 4
        closed = walls.copy()
        for g in layout.gates:
            closed[g] = True
        assert _components(~closed) == 4  # the gates closed, the walls leave four rooms
        assert layout.start == (0, 0) and c > 0 and r > 0  # start in the top-left room
        assert bfs_path(layout.walls, layout.start, layout.goal) is not None
        assert layout.goal == (GRID_N - 1, GRID_N - 1)


def test_maze_env_layouts_vary_and_match_the_reward_api():
    task = TASKS.get("maze")
    env, api = task.make_env(), task.reward_api()
    maps = []
    for seed in range(8):
        obs, _ = env.reset(seed=seed)
        walls = obs["observation"][6:106].reshape(GRID_N, GRID_N)
        assert np.array_equal(api.wall_map(obs["achieved_goal"][None])[0], walls)
        assert np.array_equal(obs["achieved_goal"][2:], obs["desired_goal"][2:])
        assert walls[tuple(cell_of(obs["achieved_goal"][:2]))] == 0
        assert api.room_of(obs["achieved_goal"][:2], obs["achieved_goal"]) == 0
        maps.append(walls.tobytes())
    env.close()
    assert len(set(maps)) >= 6


def _push(env, obs, action, steps):
    for _ in range(steps):
        obs, *_ = env.step(np.asarray(action, dtype=np.float32))
    return obs


def test_walls_block_the_gripper_pushing_into_them():
    env = TASKS.get("maze").make_env()
    for seed in range(20):  # a layout whose upper vertical wall has no gate in row 0
        obs, _ = env.reset(seed=seed)
        gate_row, wall_col = env.unwrapped.layout.gates[0]
        if gate_row != 0:
            break
    obs = _push(env, obs, [0.0, -1.0], 150)  # right along row 0, into the vertical wall
    wall_edge_y = GRID_Y_MAX_M - wall_col * CELL_M
    assert obs["observation"][1] > wall_edge_y + 0.010  # fingers are 1.5 cm half-wide
    assert cell_of(obs["observation"][:2])[1] == wall_col - 1
    env.close()

    env = TASKS.get("maze_wall").make_env()
    obs, _ = env.reset(seed=0)
    obs = _push(env, obs, [-1.0, 0.0], 150)  # straight down from the start into the wall
    wall_edge_x = GRID_X_MAX_M - 5 * CELL_M
    assert obs["observation"][0] > wall_edge_x + 0.010
    assert cell_of(obs["observation"][:2])[0] == 4
    env.close()


def test_random_pushing_never_enters_a_wall_cell():
    env = TASKS.get("maze").make_env()
    rng = np.random.default_rng(1)
    for seed in range(3):
        obs, _ = env.reset(seed=seed)
        walls = obs["observation"][6:106].reshape(GRID_N, GRID_N)
        centres = np.array([[GRID_X_MAX_M - (r + 0.5) * CELL_M, GRID_Y_MAX_M - (c + 0.5) * CELL_M]
                            for r, c in np.argwhere(walls > 0.5)])
        for t in range(150):
            if t % 10 == 0:
                action = np.sign(rng.uniform(-1, 1, 2)).astype(np.float32)
            obs, *_ = env.step(action)
            gap = (np.abs(centres - obs["observation"][:2]) - CELL_M / 2).max(axis=1).min()
            assert gap > 0.010, f"seed {seed} step {t}: the fingers entered a wall ({gap:.4f})"
    env.close()


def test_maze_wall_layout_is_fixed():
    env = TASKS.get("maze_wall").make_env()
    maps = []
    for seed in (0, 1, 2):
        obs, _ = env.reset(seed=seed)
        walls = obs["observation"][6:106].reshape(GRID_N, GRID_N)
        maps.append(walls)
        assert tuple(cell_of(obs["achieved_goal"])) == (0, 4)  # top middle
        assert tuple(cell_of(obs["desired_goal"])) == (GRID_N - 1, GRID_N - 1)
    env.close()
    assert all(np.array_equal(maps[0], m) for m in maps)
    assert maps[0][5, 1:].all() and maps[0][5, 0] == 0 and maps[0].sum() == GRID_N - 1


def test_pick_place_goal_is_always_at_the_fixed_height():
    from envs.pick_place import GOAL_HEIGHT_M

    env = TASKS.get("pick_place").make_env()
    goals = np.array([env.reset(seed=s)[0]["desired_goal"] for s in range(6)])
    env.close()
    assert np.allclose(goals[:, 2], GOAL_HEIGHT_M) and np.allclose(goals[:, 5], GOAL_HEIGHT_M)
    assert GOAL_HEIGHT_M > 0.6 and len({tuple(g[:2]) for g in goals.round(4)}) == 6


def test_bin_success_rule():
    from envs.bin import BIN_INNER_HALF_M, BIN_REST_Z_M, in_bin

    target = np.array([1.3, 0.75, BIN_REST_Z_M])
    assert in_bin(target + [0.02, -0.02, 0.0], target)
    assert not in_bin(target + [0.0, 0.0, 0.05], target)  # over the bin, not resting
    assert not in_bin(target + [BIN_INNER_HALF_M + 0.01, 0.0, -0.01], target)  # beside it

    env = TASKS.get("bin").make_env()
    obs, _ = env.reset(seed=0)
    inner = env.unwrapped
    bin_xy = obs["desired_goal"][:2]
    for place, expected in (((*bin_xy, BIN_REST_Z_M + 0.002), True),
                            ((bin_xy[0], bin_xy[1] + 0.12, 0.425), False)):
        inner._utils.set_joint_qpos(inner.model, inner.data, "object0:joint",
                                    np.array([*place, 1.0, 0.0, 0.0, 0.0]))
        obs = _push(env, obs, [0.0, 0.0, 0.3, 1.0], 10)  # gripper up and away
        _, _, _, _, info = env.step(np.zeros(4, dtype=np.float32))
        assert bool(info["is_success"]) is expected, place
    centres = {tuple(env.reset(seed=s)[0]["desired_goal"][:2].round(3)) for s in range(5)}
    env.close()
    assert len(centres) == 5  # the bin moves between episodes


@pytest.mark.parametrize("name", FETCH_TASKS)
def test_same_seed_gives_the_same_observations(name):
    task = TASKS.get(name)
    runs = []
    for _ in range(2):
        env, rng = task.make_env(), np.random.default_rng(3)
        obs, _ = env.reset(seed=11)
        seq = [np.concatenate([obs[k] for k in sorted(obs)])]
        for _ in range(25):
            action = rng.uniform(-1, 1, env.action_space.shape).astype(np.float32)
            obs, *_ = env.step(action)
            seq.append(np.concatenate([obs[k] for k in sorted(obs)]))
        runs.append(np.array(seq))
        env.close()
    assert np.array_equal(runs[0], runs[1])


# Colour that must appear in each task's frame: orange walls, blue bin, the dark block.
SCENE_COLOUR = {"maze": (230, 125, 50), "maze_wall": (230, 125, 50), "pick_place": (45, 45, 45),
                "bin": (30, 85, 170)}


@pytest.mark.parametrize("name", FETCH_TASKS)
def test_frames_are_not_blank_and_show_the_scene(name):
    task = TASKS.get(name)
    env = gym.make(task.env_id, render_mode="rgb_array", width=256, height=256)
    env.reset(seed=0)
    frame = np.asarray(env.render())
    env.close()
    assert frame.shape == (256, 256, 3) and frame.std() > 30
    close = np.abs(frame.astype(int) - SCENE_COLOUR[name]).max(axis=-1) < 40
    assert close.sum() > 50, "the scene's landmark colour is missing from the frame"


@pytest.mark.parametrize("name", FETCH_TASKS)
def test_the_frame_critic_on_a_random_episode_calls_for_a_term(name):
    """The critic stand-in looks at a random episode's frames; what it says calls for a
    dense term the sparse program lacks."""
    from benchmark.floor.fm.request import attach_images, to_png
    from benchmark.floor.fm.standins import called_for, frame_diagnosis

    task = TASKS.get(name)
    episode = record_episode(task, None, task.eval_seeds(1)[0], n_frames=4)
    assert not episode.success
    messages = attach_images([{"role": "user", "content": "Why did it fail?"}],
                             [to_png(f) for f in episode.frames])
    diagnosis = frame_diagnosis(task, messages)
    assert diagnosis == frame_diagnosis(task, messages)
    assert called_for(task, diagnosis, []), diagnosis


@pytest.mark.parametrize("name", FETCH_TASKS)
def test_standin_programs_compile_in_the_sandbox(name):
    from benchmark.floor.fm.standins import compose_program
    from benchmark.floor.reward_code.program import compile_reward

    task = TASKS.get(name)
    terms = [t.name for t in task.standin.dense_terms]
    program = compile_reward(compose_program(task, terms, len(terms) + 1), task)
    inputs = task.sample_reward_inputs(64, np.random.default_rng(5))
    rewards = program(*(inputs[k] for k in task.reward_signature.array_args))
    assert rewards.shape == (64,) and np.isfinite(rewards).all() and program.batched
    assert rewards.std() > 0  # the dense terms tell states apart


@pytest.mark.parametrize("name", [*FETCH_TASKS, "kitchen", "reach", "mw/reach-v3"])
def test_no_reward_api_names_a_path_solver(name):
    """Reward APIs expose what the paper names (goal, distances, door positions, ...); no
    shortest-path helper does the coder's work."""
    from benchmark.floor.fm.prompts import describe_api

    text = describe_api(TASKS.get(name).reward_api()).lower()
    for word in ("route", "shortest", "next_door", "path", "solver"):
        assert word not in text, word
    if name.startswith("maze"):
        assert "api.door_positions(" in text
