"""``maze_wall``: the paper's maze case study, one wall between the gripper and the goal.

Reference: the VGRS paper (IROS 2026, "Training Fast Robot Policies with Slow Foundation
Models"), maze case study. A fixed layout on the maze's 10x10 grid: the gripper starts at
the top middle (row 0, column 4), the goal is the bottom-right corner cell, and one
horizontal wall at row 5 spans the grid except its far-left cell, so the gripper must go left
around it. A reward that only measures the distance to the goal leads the gripper straight
into the wall; the case study shows the critic noticing this and the refined reward steering
through the opening.

Deviations and decisions: the scene, actions and physics are ``maze``'s (``envs/_maze_scene.py``).
The layout never changes, so ``achieved_goal`` is only the gripper's table (x, y) and the
reward API knows the opening as a constant. 120 steps an episode; the demo needs about 86.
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
    WALL_ROW,
    cell_centre,
    wall_case_study,
)
from envs.base import StandInKnowledge, SubgoalSpace, TaskSpec, register_task
from envs.scenes import MAZE

ENV_ID = "rsbench/MazeWall-v0"
EPISODE_STEPS = 120

if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="envs._maze_scene:FetchMazeEnv", kwargs={"layout": "wall"},
                 max_episode_steps=EPISODE_STEPS)

LAYOUT = wall_case_study()
OPENING_CELL = LAYOUT.gates[0]


class MazeWallRewardAPI(GridRewardAPI):
    """Reward API of ``maze_wall``. Rows of achieved/subgoal/goal are the table (x, y).

    One horizontal wall fills row 5 except its opening at the far left (row 5, col 0).
    """

    wall_row = WALL_ROW
    opening_cell = OPENING_CELL

    @staticmethod
    def door_positions(achieved: np.ndarray) -> np.ndarray:
        """Returns the opening's centre (x, y) for each row, shape (N, 1, 2)."""
        shape = np.asarray(achieved).shape[:-1]
        return np.broadcast_to(cell_centre(*OPENING_CELL), shape + (1, 2)).copy()

    @staticmethod
    def wall_map(achieved: np.ndarray) -> np.ndarray:
        """Returns the (fixed) wall map for each row, shape (N, 10, 10), 1.0 on wall cells."""
        shape = np.asarray(achieved).shape[:-1]
        return np.broadcast_to(LAYOUT.walls, shape + (GRID_N, GRID_N)).copy()

    @classmethod
    def above_wall(cls, points: np.ndarray) -> np.ndarray:
        """Returns True for table points above (on the start side of) the wall, shape (N,)."""
        return cls.grid_coordinates(points)[..., 0] < WALL_ROW + 0.5


def sample_reward_inputs(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draws N (achieved, subgoal, goal) rows: gripper in a free cell, subgoal anywhere on
    the grid, goal at the corner."""
    walls = np.broadcast_to(LAYOUT.walls, (n, GRID_N, GRID_N))
    return {"achieved": sample_points(n, rng, walls),
            "subgoal": rng.uniform(GRID_LOW, GRID_HIGH, size=(n, 2)),
            "goal": np.tile(cell_centre(*GOAL_CELL), (n, 1))}


DOOR_ROUTE = door_distance("api.door_positions(achieved)[:, 0]", "api.above_wall(achieved)")
"""The way to the goal through the wall's one opening while the gripper is above the wall."""

STANDIN = StandInKnowledge(
    sparse_expression=SPARSE,
    dense_terms=(GOAL_DISTANCE, DOOR_ROUTE, SUBGOAL_DISTANCE),
    policy_action=lambda obs: maze_demo(obs).tolist(),
    next_waypoint=maze_waypoint,
)


TASK = register_task(
    TaskSpec(
        name="maze_wall",
        summary="Maze case study: one wall, open only at the far left, between start and goal",
        instruction="Navigate to the bottom right corner of the table.",
        env_id=ENV_ID,
        episode_steps=EPISODE_STEPS,
        success_threshold=SUCCESS_M,
        subgoal_space=SubgoalSpace(indices=(0, 1), low=GRID_LOW, high=GRID_HIGH),
        reward_api=MazeWallRewardAPI,
        demo_policy=maze_demo,
        sample_reward_inputs=sample_reward_inputs,
        standin=STANDIN,
        palette=MAZE,
        camera="top-down free camera over the grid (robot at the bottom edge, row 0 at the top)",
        tags=("case-study", "navigation", "fetch"),
        robot=MAZE_ROBOT,
    )
)
