"""``maze``: the Fetch gripper navigates a random four-room maze to a corner of the table.

Reference: the VGRS paper (IROS 2026, "Training Fast Robot Policies with Slow Foundation
Models"), maze task. The gripper, closed and held at table height, moves on a 10x10 grid laid
over the table. Each episode draws a vertical wall at a column in 1..W-2 and a horizontal
wall at a row in 1..H-2 (W = H = 10); they divide the grid into four rooms, and each of the
four wall segments either side of the crossing has one gate (a one-cell opening). The
gripper starts in the top-left corner cell and must reach the bottom-right corner cell. The
state carries the 100-cell wall map. Walls are MuJoCo geoms the fingers collide with.

Deviations from the paper, and decisions it leaves open:

- Actions are 2D (dx, dy), up to 3 cm a step; the env holds the height and the closed
  fingers, and keeps the mocap target on a 2 cm leash so the gripper neither drifts at rest
  nor pushes through a wall (``envs/_maze_scene.py``).
- ``achieved_goal`` is the gripper's table (x, y) followed by the four gate centres (8
  entries). The gate entries are constant within an episode (``desired_goal`` carries the
  same ones, so every distance over whole vectors is the table distance); they are there so
  a batched reward program, relabelled across episodes, knows each sample's layout.
  Subgoals address entries (0, 1) only.
- The start is the top-left corner cell (the paper says "the top-left room"); from corner
  to corner a shortest path always has 18 moves, so the difficulty lies in finding gates.
- 100 steps an episode; the scripted demo needs about 67.
"""

from __future__ import annotations

import gymnasium as gym
import numpy as np

from envs._maze_reward_api import (
    GOAL_CELL,
    GOAL_DISTANCE,
    SPARSE,
    SUBGOAL_DISTANCE,
    GridRewardAPI,
    door_distance,
    maze_demo,
    maze_waypoint,
    sample_points,
)
from envs._maze_scene import (
    GRID_HIGH,
    GRID_LOW,
    GRID_N,
    MAZE_ROBOT,
    SUCCESS_M,
    cell_centre,
    cell_of,
    four_rooms,
)
from envs.base import StandInKnowledge, SubgoalSpace, TaskSpec, register_task
from envs.scenes import MAZE

ENV_ID = "rsbench/Maze-v0"
EPISODE_STEPS = 100

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="envs._maze_scene:FetchMazeEnv",
                 kwargs={"layout": "four_rooms"}, max_episode_steps=EPISODE_STEPS)

ROOM_NAMES = ("top-left room", "top-right room", "bottom-left room", "bottom-right room")
class MazeRewardAPI(GridRewardAPI):
    """Reward API of ``maze``. Rows of achieved/subgoal/goal are (x, y, 4 gate (x, y) pairs).

    Gate order: upper vertical (top-left/top-right rooms), lower vertical (bottom-left/
    bottom-right), left horizontal (top-left/bottom-left), right horizontal (top-right/
    bottom-right). Rooms: 0 top-left, 1 top-right, 2 bottom-left, 3 bottom-right.
    """

    room_names = ROOM_NAMES
    door_names = ("upper vertical (top-left|top-right)", "lower vertical (bottom-left|"
                  "bottom-right)", "left horizontal (top-left|bottom-left)",
                  "right horizontal (top-right|bottom-right)")

    @staticmethod
    def door_positions(achieved: np.ndarray) -> np.ndarray:
        """Returns each row's four gate centres (x, y), (N, 4, 2), in door_names order."""
        a = np.asarray(achieved, dtype=float)
        if a.shape[-1] < 10:
            raise ValueError("door_positions needs achieved/subgoal/goal rows (10 entries: "
                             f"x, y and four gate x, y pairs); got {a.shape[-1]} entries")
        return a[..., 2:10].reshape(a.shape[:-1] + (4, 2))

    @classmethod
    def wall_lines(cls, achieved: np.ndarray) -> np.ndarray:
        """Returns (column of the vertical wall, row of the horizontal wall), shape (N, 2)."""
        cells = cell_of(cls.door_positions(achieved))
        return np.stack([cells[..., 0, 1], cells[..., 2, 0]], axis=-1)

    @classmethod
    def wall_map(cls, achieved: np.ndarray) -> np.ndarray:
        """Returns each row's wall map, shape (N, 10, 10), 1.0 on wall cells."""
        lines = cls.wall_lines(achieved)
        idx = np.arange(GRID_N)
        col, row = lines[..., 0, None, None], lines[..., 1, None, None]
        walls = (idx[None, :] == col) | (idx[:, None] == row)
        gates = cell_of(cls.door_positions(achieved))
        for k in range(4):
            walls &= ~((idx[:, None] == gates[..., k, 0, None, None])
                       & (idx[None, :] == gates[..., k, 1, None, None]))
        return walls.astype(float)

    @classmethod
    def room_of(cls, points: np.ndarray, achieved: np.ndarray) -> np.ndarray:
        """Returns the room (index into room_names) of table points in each row's maze, (N,)."""
        lines = cls.wall_lines(achieved)
        grid = cls.grid_coordinates(points)
        below = grid[..., 0] >= lines[..., 1] + 0.5
        right = grid[..., 1] >= lines[..., 0] + 0.5
        return 2 * below.astype(int) + right.astype(int)


def sample_reward_inputs(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draws N (achieved, subgoal, goal) rows from random mazes: gripper in a free cell,
    subgoal anywhere on the grid, goal at the corner; each row carries its maze's gates."""
    layouts = [four_rooms(rng) for _ in range(n)]
    context = np.array([layout.context() for layout in layouts])
    walls = np.array([layout.walls for layout in layouts])
    achieved = np.concatenate([sample_points(n, rng, walls), context], axis=1)
    subgoal = np.concatenate([rng.uniform(GRID_LOW, GRID_HIGH, size=(n, 2)), context], axis=1)
    goal = np.concatenate([np.tile(cell_centre(*GOAL_CELL), (n, 1)), context], axis=1)
    return {"achieved": achieved, "subgoal": subgoal, "goal": goal}


DOOR_ROUTE = door_distance(
    "np.where((api.goal_distance(achieved, api.door_positions(achieved)[:, 1]) < "
    "api.goal_distance(achieved, api.door_positions(achieved)[:, 3]))[:, None], "
    "api.door_positions(achieved)[:, 1], api.door_positions(achieved)[:, 3])",
    "api.room_of(achieved, achieved) != 3")
"""The way into the goal's (bottom-right) room through the nearer of its two doors (door
names 1 and 3 join it), as a coder reading door_names would write it."""

STANDIN = StandInKnowledge(
    sparse_expression=SPARSE,
    dense_terms=(GOAL_DISTANCE, DOOR_ROUTE, SUBGOAL_DISTANCE),
    policy_action=lambda obs: maze_demo(obs).tolist(),
    next_waypoint=maze_waypoint,
)


TASK = register_task(
    TaskSpec(
        name="maze",
        summary="Fetch gripper at table height through a random four-room maze to a corner",
        instruction="Navigate to the bottom right corner of the table.",
        env_id=ENV_ID,
        episode_steps=EPISODE_STEPS,
        success_threshold=SUCCESS_M,
        subgoal_space=SubgoalSpace(indices=(0, 1), low=GRID_LOW, high=GRID_HIGH),
        reward_api=MazeRewardAPI,
        demo_policy=maze_demo,
        sample_reward_inputs=sample_reward_inputs,
        standin=STANDIN,
        palette=MAZE,
        camera="top-down free camera over the grid (robot at the bottom edge, row 0 at the top)",
        tags=("long-horizon", "navigation", "fetch"),
        robot=MAZE_ROBOT,
    )
)
