"""What ``maze`` and ``maze_wall`` share above the simulation: the grid reward API, the
stand-in coder's reward terms, the scripted demonstration and planner.

Directions in every text (API docs, prompts) are those of the top-down frames: row 0 at the
top (far from the robot), column 0 at the left.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from benchmark.floor.fm.observations import ended_away, stayed_behind_a_wall, went_nowhere
from envs._maze_scene import (
    CELL_M,
    GRID_HIGH,
    GRID_LOW,
    GRID_N,
    GRID_X_MAX_M,
    GRID_Y_MAX_M,
    SUCCESS_M,
    cell_centre,
    cell_of,
    demo_action,
    next_waypoint,
)
from envs.base import DenseTerm

GOAL_CELL = (GRID_N - 1, GRID_N - 1)  # bottom-right corner of the table's grid


def table_xy(points: np.ndarray) -> np.ndarray:
    """Returns the table (x, y) entries (the first two) of points or goal vectors."""
    return np.asarray(points, dtype=float)[..., :2]


class GridRewardAPI:
    """Grid helpers of the maze reward APIs (metres; cells as (row, col), row 0 at the top)."""

    cell_size = CELL_M
    grid_size = GRID_N
    success_distance = SUCCESS_M
    table_height = 0.40
    grid_low = GRID_LOW
    grid_high = GRID_HIGH

    @staticmethod
    def cell_to_table(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
        """Returns the table (x, y) of cell centres, shape (N, 2), for rows and cols (N,)."""
        return cell_centre(rows, cols)

    @staticmethod
    def table_to_cell(points: np.ndarray) -> np.ndarray:
        """Returns the (row, col) integer cells holding table points (N, >=2), shape (N, 2)."""
        return cell_of(table_xy(points))

    @staticmethod
    def goal_position() -> np.ndarray:
        """Returns the goal's table (x, y), the bottom-right corner cell's centre, shape (2,)."""
        return cell_centre(*GOAL_CELL)

    @staticmethod
    def goal_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Returns the straight-line table distance (m) between the (x, y) of a and b, (N,).

        a and b may be achieved/subgoal/goal rows or plain (x, y) points; walls are ignored."""
        return np.linalg.norm(table_xy(a) - table_xy(b), axis=-1)

    @staticmethod
    def grid_coordinates(points: np.ndarray) -> np.ndarray:
        """Returns continuous (row, col) of table points, (N, 2); cell (r, c) spans [r, r+1).

        Rows grow downward (toward the robot), columns to the right, as in the frames."""
        xy = table_xy(points)
        return np.stack([(GRID_X_MAX_M - xy[..., 0]) / CELL_M,
                         (GRID_Y_MAX_M - xy[..., 1]) / CELL_M], axis=-1)


# --- stand-in reward terms ---------------------------------------------------------------

SPARSE = ("np.where(api.goal_distance(achieved, goal) < api.success_distance, 0.0, -1.0)")

GOAL_DISTANCE = DenseTerm(
    "goal_distance", "-api.goal_distance(achieved, goal) / api.cell_size", 0.1,
    "dense progress toward the goal corner, in cells",
    calls_for=ended_away("goal marker"),
    in_instruction=r"\b(navigate|move|go) to\b")
"""Paid for when the critic saw the gripper end away from the goal marker; the instruction
("navigate to ...") asks for it from version 1."""

SUBGOAL_DISTANCE = DenseTerm(
    "subgoal_distance", "-api.goal_distance(achieved, subgoal) / api.cell_size", 0.05,
    "reward reaching the proposed subgoal, so the gripper follows the plan",
    calls_for=went_nowhere("gripper"))
"""Paid for when the critic saw the gripper go nowhere."""

def door_distance(door: str, other_side: str, name: str = "door_route") -> DenseTerm:
    """The term a coder writes once told the gripper stayed on the wrong side of a wall:
    the way to the goal through ``door`` (an expression of a door's (x, y)) while
    ``other_side`` (a boolean expression) holds, the straight distance after."""
    via = f"api.goal_distance(achieved, {door}) + api.goal_distance({door}, goal)"
    return DenseTerm(
        name, f"-np.where({other_side}, {via}, api.goal_distance(achieved, goal)) / "
        "api.cell_size", 0.1,
        "distance to the goal by way of the wall's opening while the wall is in between, so "
        "pressing into the wall no longer looks like progress", calls_for=stayed_behind_a_wall())


# --- the scripted stand-ins (demo, planner) ---------------------------------------------------


def sample_points(n: int, rng: np.random.Generator, walls: np.ndarray | None) -> np.ndarray:
    """Draws n table points in free cells (walls (n, 10, 10) or None: anywhere)."""
    rows = rng.integers(0, GRID_N, size=n)
    cols = rng.integers(0, GRID_N, size=n)
    if walls is not None:
        for i in range(n):  # redraw the few that fell on a wall
            while walls[i, rows[i], cols[i]] > 0.5:
                rows[i], cols[i] = rng.integers(0, GRID_N, size=2)
    jitter = rng.uniform(-0.4, 0.4, size=(n, 2)) * CELL_M
    return cell_centre(rows, cols) + jitter


def obs_arrays(obs: dict[str, Any]) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Returns (wall map (10, 10), gripper (x, y), goal (x, y)) from a maze observation."""
    o = np.asarray(obs["observation"], dtype=float)
    walls = o[6:6 + GRID_N * GRID_N].reshape(GRID_N, GRID_N)
    return walls, o[:2], np.asarray(obs["desired_goal"], dtype=float)[:2]


def maze_demo(obs: dict[str, Any]) -> np.ndarray:
    """Scripted demonstration: BFS over free cells through the gates, followed along cell
    centre lines by a proportional controller (``envs._maze_scene.demo_action``)."""
    return demo_action(*obs_arrays(obs))


def maze_waypoint(obs: dict[str, Any]) -> list[float]:
    """Planner stand-in: the end of the first straight run of the shortest path, (x, y)."""
    return next_waypoint(*obs_arrays(obs)).tolist()
