"""What ``maze`` and ``maze_wall`` share above the simulation: grid reward API, summaries,
the stand-in critic and the stand-in reward terms.

Directions in every text (summaries, diagnoses, prompts) are those of the top-down frames:
row 0 at the top (far from the robot), column 0 at the left.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from envs._fetch import every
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

DENSE_TERMS = (
    DenseTerm("goal_distance", ("from the goal",),
              "-api.goal_distance(achieved, goal) / api.cell_size", 0.1,
              "dense progress toward the goal corner, in cells"),
    DenseTerm("gate_route", ("gate", "wall"),
              "-api.route_distance(achieved, goal) / api.cell_size", 0.1,
              "distance along the way through the gates, so a wall between the gripper and "
              "the goal no longer looks like progress"),
    DenseTerm("subgoal_distance", ("drifted", "wandered"),
              "-api.goal_distance(achieved, subgoal) / api.cell_size", 0.05,
              "reward reaching the proposed subgoal, so the gripper follows the plan"),
)
"""Terms in the order refinements add them; the maze_wall case study relies on the order
(distance to the goal first; the gate route once the critic sees the gripper stuck at the
wall)."""


# --- episode summaries and the stand-in critic ------------------------------------------------


def _direction(d_row: float, d_col: float) -> str:
    """Returns 'up'/'down'/'left'/'right' words for a step in grid coordinates."""
    words = []
    if abs(d_row) > 0.5:
        words.append("down" if d_row > 0 else "up")
    if abs(d_col) > 0.5:
        words.append("right" if d_col > 0 else "left")
    return " and ".join(words) if words else "here"


def _blocking_wall(walls: np.ndarray, xy: np.ndarray) -> str | None:
    """Names the side on which a wall cell touches the gripper (within 1.5 cm), or None."""
    row, col = cell_of(xy)
    offset = (np.array([GRID_X_MAX_M, GRID_Y_MAX_M]) - xy) / CELL_M - np.array([row, col])
    sides = (("below", 1, 0, 1 - offset[0]), ("above", -1, 0, offset[0]),
             ("to its right", 0, 1, 1 - offset[1]), ("to its left", 0, -1, offset[1]))
    for name, dr, dc, gap_cells in sides:
        r, c = row + dr, col + dc
        if 0 <= r < GRID_N and 0 <= c < GRID_N and walls[r, c] > 0.5 and gap_cells < 0.6:
            return f"the wall cell {name} (row {r}, col {c})"
    return None


def maze_summary(records: list[dict[str, Any]], gates: list[tuple[int, int]], api: Any,
                 room_name: Callable[[np.ndarray], str]) -> dict[str, Any]:
    """Privileged summary of a maze episode for the stand-in critic.

    Args:
        records: the episode's per-step records (obs dict as lists plus ``info``).
        gates: the episode's gate cells.
        api: the task's reward API (its batched ``route_distance`` and ``next_door``).
        room_name: names the part of the maze a table (x, y) lies in.
    """
    obs = np.array([r["observation"] for r in records])
    achieved = np.array([r["achieved_goal"] for r in records])
    goal = np.asarray(records[-1]["desired_goal"])
    xy, walls = obs[:, :2], obs[-1, 6:6 + GRID_N * GRID_N].reshape(GRID_N, GRID_N)
    dist = np.linalg.norm(xy - goal[:2], axis=1)
    cells = [tuple(c) for c in cell_of(xy).tolist()]
    visited = [cells[0]] + [c for prev, c in zip(cells, cells[1:]) if c != prev]
    last = achieved[-1:]
    goals = goal[None, :]
    door = api.next_door(last, goals)[0]
    moved = float(np.linalg.norm(xy[-1] - xy[max(0, len(xy) - 10)]))
    return {
        "steps": len(records), "goal": goal[:2].round(3).tolist(),
        "goal_cell": cell_of(goal[:2]).tolist(), "start_cell": list(cells[0]),
        "end_cell": list(cells[-1]), "end_xy": xy[-1].round(3).tolist(),
        "end_room": room_name(xy[-1]), "final_distance": round(float(dist[-1]), 3),
        "min_distance": round(float(dist.min()), 3), "min_step": int(dist.argmin()),
        "route_distance": round(float(api.route_distance(last, goals)[0]), 3),
        "next_gate_cell": cell_of(door).tolist(), "next_gate_xy": np.round(door, 3).tolist(),
        "moved_last_10_steps": round(moved, 3), "blocked_by": _blocking_wall(walls, xy[-1]),
        "gripper_track": every(xy), "visited_cells": [list(c) for c in visited[-25:]],
        "gates": [[int(v) for v in g] for g in gates],
        "walls": ["".join("#" if w > 0.5 else "." for w in row) for row in walls],
        "success": bool(dist[-1] < SUCCESS_M),
    }


def maze_diagnose(summary: dict[str, Any]) -> str:
    """Stand-in critic: where and why a maze episode failed, in one or two sentences."""
    if summary["success"]:
        return "The gripper reached the goal corner; no failure to diagnose."
    row, col = summary["end_cell"]
    text = (f"The gripper ended in the {summary['end_room']}, at row {row}, "
            f"col {col}, {summary['final_distance']:.2f} m from the goal in the bottom-right "
            "corner")
    if summary["blocked_by"] and summary["moved_last_10_steps"] < 0.02:
        text += f", pressed against {summary['blocked_by']}"
    gate = summary["next_gate_cell"]
    if gate == summary["goal_cell"]:
        return text + "; nothing blocks the way, it stopped short of the corner."
    g_row, g_col = gate
    way = _direction(g_row - row, g_col - col)
    return text + (f". The way to the goal leads through the gate at row {g_row}, col "
                   f"{g_col} ({way} of it); the straight line to the goal runs into a wall, "
                   f"and the route through the gates is {summary['route_distance']:.2f} m.")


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
