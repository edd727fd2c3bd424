"""The maze scene shared by ``maze`` and ``maze_wall``: grid, layouts, env, planner, control.

Grid: 10x10 cells of 5 cm over the table (x 1.05-1.55 m, y 0.50-1.00 m). Directions are as
seen in the top-down frames, which have the robot at the bottom edge: row 0 is the top row
(far from the robot, x = 1.55 m) and rows grow toward the robot (decreasing x); column 0 is
the left column (y = 1.00 m) and columns grow to the right (decreasing y).

Walls are real geoms: the scene has one 5x5x3.5 cm box per cell, and each episode switches
on (collision bits and opacity) the cells of its layout and off all others, plus a fixed
border around the grid. Walls collide with the fingers only (collision bit 2, given to the finger
geoms at load): the gripper is held 3 cm above the table, so the walls reach the fingers
(which hang 1.85 cm below the grip point) but not the palm or the arm, and the fingers' 3x2.7
cm footprint is what must fit through a one-cell gate.
"""

from __future__ import annotations

from collections import deque
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from gymnasium import spaces

from envs._fetch import (
    ASSET_DIR,
    MujocoFetchEnv,
    hide_mocap_crosshair,
    initialize_from_model,
    load_template,
    site_id,
)
from envs.base import HandState, RobotControl

GRID_N = 10  # cells per side (W = H = 10, as in the paper)
CELL_M = 0.05  # cell side
GRID_X_MAX_M = 1.55  # x of the grid's top edge (far from the robot)
GRID_Y_MAX_M = 1.00  # y of the grid's left edge
GRID_LOW = (GRID_X_MAX_M - GRID_N * CELL_M, GRID_Y_MAX_M - GRID_N * CELL_M)  # (x, y) min, m
GRID_HIGH = (GRID_X_MAX_M, GRID_Y_MAX_M)  # (x, y) max, m
HOLD_Z_M = 0.43  # grip height held throughout (fingertips 1.15 cm above the 0.40 m table)
WALL_HALF_HEIGHT_M = 0.0175  # walls stand 3.5 cm: they meet the fingers, not the palm
STEP_M = 0.03  # gripper travel commanded by a unit action per env step
LEASH_M = 0.02  # farthest the mocap target may lead the gripper (bounds the push on a wall)
GRIP_BELOW_BODY_M = 0.02  # robot.xml's grip site, 2 cm below the gripper body pointing down
GRIPPER_DOWN = np.array([1.0, 0.0, 1.0, 0.0])  # mocap quaternion of Fetch: fingers down
SUCCESS_M = 0.05  # one cell: the gripper is at the goal when this close to its centre
WALL_BIT = 2  # collision bit shared by walls and fingers only
FINGERS = ("robot0:r_gripper_finger_link", "robot0:l_gripper_finger_link")
ROBOT_QPOS = {"robot0:slide0": 0.405, "robot0:slide1": 0.48, "robot0:slide2": 0.0}

# Straight down on the grid, image up = +x (away from the robot), so the picture matches the
# row/column convention above.
TOP_DOWN_CAMERA = {"distance": 1.85, "azimuth": 0.0, "elevation": -89.9,
                   "lookat": np.array([1.30, 0.75, 0.40])}


def cell_centre(rows: np.ndarray, cols: np.ndarray) -> np.ndarray:
    """Returns the table (x, y) in metres of cell centres, shape (..., 2)."""
    rows, cols = np.asarray(rows, dtype=float), np.asarray(cols, dtype=float)
    return np.stack([GRID_X_MAX_M - (rows + 0.5) * CELL_M,
                     GRID_Y_MAX_M - (cols + 0.5) * CELL_M], axis=-1)


def cell_of(xy: np.ndarray) -> np.ndarray:
    """Returns the (row, col) of the cells holding table points (..., 2), clipped to the grid."""
    xy = np.asarray(xy, dtype=float)
    rows = np.floor((GRID_X_MAX_M - xy[..., 0]) / CELL_M)
    cols = np.floor((GRID_Y_MAX_M - xy[..., 1]) / CELL_M)
    return np.clip(np.stack([rows, cols], axis=-1), 0, GRID_N - 1).astype(int)


@dataclass(frozen=True)
class Layout:
    """One maze: wall cells, gates (one-cell openings), start and goal cells."""

    walls: np.ndarray
    """(10, 10) array, 1.0 where a cell is a wall."""
    gates: tuple[tuple[int, int], ...]
    """Gate cells (row, col); four rooms: upper vertical (top-left/top-right rooms), lower
    vertical (bottom-left/bottom-right), left horizontal (top-left/bottom-left), right
    horizontal (top-right/bottom-right)."""
    start: tuple[int, int]
    """Cell the gripper starts in."""
    goal: tuple[int, int]
    """Cell the gripper must reach."""
    in_goal: bool
    """Whether the gate positions are part of the achieved/desired goal vectors."""

    def context(self) -> np.ndarray:
        """Returns the layout entries appended to achieved/desired goals (gate x, y pairs)."""
        if not self.in_goal:
            return np.zeros(0)
        return cell_centre(*np.array(self.gates).T).ravel()


def four_rooms(rng: np.random.Generator) -> Layout:
    """Draws a four-room layout as in the paper.

    A vertical wall at a column drawn from 1..W-2 and a horizontal wall at a row drawn from
    1..H-2 cross and divide the grid into four rooms; each of the four wall segments (the
    pieces either side of the crossing) gets one gate at a uniformly drawn cell.
    """
    col = int(rng.integers(1, GRID_N - 1))
    row = int(rng.integers(1, GRID_N - 1))
    walls = np.zeros((GRID_N, GRID_N))
    walls[:, col] = 1.0
    walls[row, :] = 1.0
    gates = ((int(rng.integers(0, row)), col), (int(rng.integers(row + 1, GRID_N)), col),
             (row, int(rng.integers(0, col))), (row, int(rng.integers(col + 1, GRID_N))))
    for r, c in gates:
        walls[r, c] = 0.0
    return Layout(walls, gates, start=(0, 0), goal=(GRID_N - 1, GRID_N - 1), in_goal=True)


WALL_ROW = 5  # maze_wall: the row of its one horizontal wall


def wall_case_study(rng: np.random.Generator | None = None) -> Layout:
    """The fixed case-study layout: one horizontal wall open only at the far left."""
    walls = np.zeros((GRID_N, GRID_N))
    walls[WALL_ROW, 1:] = 1.0
    return Layout(walls, ((WALL_ROW, 0),), start=(0, 4), goal=(GRID_N - 1, GRID_N - 1),
                  in_goal=False)


LAYOUTS: dict[str, Callable[[np.random.Generator], Layout]] = {
    "four_rooms": four_rooms, "wall": wall_case_study}


def _cell_geoms() -> tuple[str, str]:
    """Returns the MJCF of the fixed border and of one wall box per cell.

    The cell boxes are compiled with collisions on and switched off at load: a geom compiled
    with collisions off never collides even when its bits are set later (MuJoCo 3.3).
    """
    h = CELL_M / 2
    z = 0.40 + WALL_HALF_HEIGHT_M
    cells = []
    for r in range(GRID_N):
        for c in range(GRID_N):
            x, y = cell_centre(r, c)
            cells.append(f'\t\t<geom name="wall_{r}_{c}" type="box" pos="{x:.4f} {y:.4f} {z}" '
                         f'size="{h} {h} {WALL_HALF_HEIGHT_M}" material="wall_mat" '
                         f'contype="{WALL_BIT}" conaffinity="{WALL_BIT}"></geom>')
    t, span = 0.01, GRID_N * CELL_M / 2 + 0.02  # 2 cm thick border, overlapping at corners
    cx, cy = GRID_X_MAX_M - GRID_N * h, GRID_Y_MAX_M - GRID_N * h
    sides = [(GRID_X_MAX_M + t, cy, t, span), (GRID_LOW[0] - t, cy, t, span),
             (cx, GRID_Y_MAX_M + t, span, t), (cx, GRID_LOW[1] - t, span, t)]
    border = [f'\t\t<geom name="border_{i}" type="box" pos="{x:.4f} {y:.4f} {z}" '
              f'size="{sx} {sy} {WALL_HALF_HEIGHT_M}" material="border_mat" '
              f'contype="{WALL_BIT}" conaffinity="{WALL_BIT}"></geom>'
              for i, (x, y, sx, sy) in enumerate(sides)]
    return "\n".join(border), "\n".join(cells)


ARM_ALPHA = 0.1  # opacity of the arm in frames
PALM_ALPHA = 0.05  # the palm, wider than a cell, would hide the fingers and the walls
FINGER_RGBA = (0.85, 0.1, 0.1, 1.0)  # the fingers, the part that meets walls: opaque red


def _see_through_arm(model: mujoco.MjModel) -> None:
    """Makes the arm and palm (nearly) transparent in frames, so a top-down view shows the
    walls and the fingers (the part of the gripper that collides with walls) under them."""
    fingers = {mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, n) for n in FINGERS}
    palm = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, "robot0:gripper_link")
    for gid in range(model.ngeom):
        body = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_BODY, model.geom_bodyid[gid])
        if not (body and body.startswith("robot0:")) or body == "robot0:mocap":
            continue
        rgba = model.mat_rgba[model.geom_matid[gid]] if model.geom_matid[gid] >= 0 else (
            model.geom_rgba[gid])
        model.geom_matid[gid] = -1  # colour from geom_rgba, which carries the alpha
        alpha = PALM_ALPHA if gid == palm else ARM_ALPHA
        model.geom_rgba[gid] = FINGER_RGBA if gid in fingers else [*rgba[:3], alpha]


class FetchMazeEnv(MujocoFetchEnv):
    """Fetch gripper, closed and held at table height, in a walled grid maze.

    Action: (dx, dy) in [-1, 1], a commanded gripper displacement of up to 3 cm per step; the
    height and the fingers are held by the env. Observation (106): gripper position (3),
    gripper velocity (3, m per step), wall map (100, row-major, 1 = wall). Achieved goal: the
    gripper's table (x, y), followed by the layout's gate (x, y) pairs when
    ``Layout.in_goal`` (four rooms: 8 more entries). Desired goal: the goal cell's centre and
    the same gate entries, so a distance over the whole vector equals the table distance.
    """

    def __init__(self, layout: str = "four_rooms", **kwargs: Any) -> None:
        self._draw_layout = LAYOUTS[layout]
        # A layout must exist before the base class builds the spaces from a first observation.
        self.layout = self._draw_layout(np.random.default_rng(0))
        kwargs.setdefault("default_camera_config", TOP_DOWN_CAMERA)
        super().__init__(
            model_path=str(ASSET_DIR / "fetch_maze.xml"), has_object=False,
            block_gripper=True, n_substeps=20, gripper_extra_height=0.0,
            target_in_the_air=False, target_offset=0.0, obj_range=0.0, target_range=0.0,
            distance_threshold=SUCCESS_M, initial_qpos=dict(ROBOT_QPOS),
            reward_type="sparse", **kwargs)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(2,), dtype=np.float32)

    # --- simulation set-up ---------------------------------------------------------------

    def _initialize_simulation(self) -> None:
        border, cells = _cell_geoms()
        model = load_template("fetch_maze.xml", border=border, walls=cells)
        for name in FINGERS:
            gid = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, name)
            model.geom_conaffinity[gid] |= WALL_BIT
        self._wall_geoms = np.array([
            mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_GEOM, f"wall_{r}_{c}")
            for r in range(GRID_N) for c in range(GRID_N)])
        self._gripper_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY,
                                               "robot0:gripper_link")
        _see_through_arm(model)
        hide_mocap_crosshair(model)
        self.model = model
        self._apply_walls(np.zeros((GRID_N, GRID_N)))  # none while the arm moves to the start
        initialize_from_model(self, model)

    def _env_setup(self, initial_qpos: dict[str, Any]) -> None:
        """Brings the gripper from the robot's home pose to the start cell, once.

        The start cell is fixed per layout kind and never a wall, so every episode restores
        this settled state instead of moving the arm again.
        """
        for name, value in initial_qpos.items():
            self._utils.set_joint_qpos(self.model, self.data, name, value)
        self._utils.reset_mocap_welds(self.model, self.data)
        mujoco.mj_forward(self.model, self.data)
        grip = self._utils.get_site_xpos(self.model, self.data, "robot0:grip").copy()
        offset = np.array([0.0, 0.0, GRIP_BELOW_BODY_M])
        start = np.array([*cell_centre(*self.layout.start), HOLD_Z_M]) + offset
        home = grip + offset
        # Over the walls' height first, then down: the move never sweeps through a wall.
        above = np.array([start[0], start[1], max(home[2], HOLD_Z_M + 0.05)])
        waypoints = [home + (above - home) * t for t in np.linspace(0.05, 1.0, 20)]
        waypoints += [above + (start - above) * t for t in np.linspace(0.1, 1.0, 10)]
        for target in waypoints + [start] * 30:
            self._utils.set_mocap_pos(self.model, self.data, "robot0:mocap", target)
            self._utils.set_mocap_quat(self.model, self.data, "robot0:mocap", GRIPPER_DOWN)
            mujoco.mj_step(self.model, self.data, nstep=self.n_substeps)
        self._start_target = start
        self._target = start.copy()
        self.initial_gripper_xpos = self._utils.get_site_xpos(
            self.model, self.data, "robot0:grip").copy()

    def _reset_sim(self) -> bool:
        super()._reset_sim()
        self._target = self._start_target.copy()  # the target the start state settled under
        self.data.mocap_pos[0] = self._target
        self.data.mocap_quat[0] = GRIPPER_DOWN
        self.layout = self._draw_layout(self.np_random)
        self._apply_walls(self.layout.walls)
        mujoco.mj_forward(self.model, self.data)
        return True

    def _apply_walls(self, walls: np.ndarray) -> None:
        """Enables the wall cells of ``walls`` (collision bits and opacity); disables the rest."""
        on = walls.ravel() > 0.5
        bits = np.where(on, WALL_BIT, 0)
        self.model.geom_contype[self._wall_geoms] = bits
        self.model.geom_conaffinity[self._wall_geoms] = bits
        self.model.geom_rgba[self._wall_geoms, 3] = on.astype(float)

    def _sample_goal(self) -> np.ndarray:
        return np.concatenate([cell_centre(*self.layout.goal), self.layout.context()])

    # --- stepping --------------------------------------------------------------------------

    def _set_action(self, action: np.ndarray) -> None:
        """Moves the mocap target by the action, on a leash to the gripper.

        Gymnasium-Robotics re-centres the mocap on the gripper every step, so a zero action
        lets the arm sag and drift (about 1 mm per step here). The maze keeps a persistent
        target instead (a zero action holds still) and keeps it within ``LEASH_M`` of the
        gripper, so pushing into a wall never builds more than a leash's worth of force.
        """
        body = self.data.xpos[self._gripper_body]
        target = self._target.copy()
        target[:2] += np.asarray(action, dtype=float)[:2] * STEP_M
        pull = target[:2] - body[:2]
        norm = float(np.linalg.norm(pull))
        if norm > LEASH_M:
            target[:2] = body[:2] + pull * (LEASH_M / norm)
        target[:2] = np.clip(target[:2], GRID_LOW, GRID_HIGH)
        target[2] = HOLD_Z_M + GRIP_BELOW_BODY_M
        self._target = target
        self.data.mocap_pos[0] = target
        self.data.mocap_quat[0] = GRIPPER_DOWN
        self.data.ctrl[:] = 0.0  # finger position targets: closed

    def _get_obs(self) -> dict[str, np.ndarray]:
        grip = self._utils.get_site_xpos(self.model, self.data, "robot0:grip").copy()
        dt = self.n_substeps * self.model.opt.timestep
        velp = self._utils.get_site_xvelp(self.model, self.data, "robot0:grip") * dt
        return {
            "observation": np.concatenate([grip, velp, self.layout.walls.ravel()]),
            "achieved_goal": np.concatenate([grip[:2], self.layout.context()]),
            "desired_goal": self.goal.copy(),
        }

    def compute_reward(self, achieved_goal: np.ndarray, goal: np.ndarray,
                       info: Any) -> np.ndarray:
        """Sparse: 0 within ``SUCCESS_M`` of the goal on the table, else -1 (batched)."""
        return -(self._table_distance(achieved_goal, goal) > SUCCESS_M).astype(np.float32)

    def _is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        return (self._table_distance(achieved_goal, desired_goal) < SUCCESS_M).astype(np.float32)

    @staticmethod
    def _table_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        return np.linalg.norm(np.asarray(a)[..., :2] - np.asarray(b)[..., :2], axis=-1)

    def _render_callback(self) -> None:
        sid = site_id(self.model, "target0")  # the goal disc, on the table
        goal = np.array([*self.goal[:2], 0.401])
        self.model.site_pos[sid] = goal - self.data.xpos[self.model.site_bodyid[sid]]
        mujoco.mj_forward(self.model, self.data)


# --- planning over the grid (the scripted demo and the planner stand-in) -------------------

MOVES = ((1, 0), (-1, 0), (0, 1), (0, -1))


def bfs_path(walls: np.ndarray, start: tuple[int, int],
             goal: tuple[int, int]) -> list[tuple[int, int]] | None:
    """Returns the shortest 4-connected path of free cells from ``start`` to ``goal``."""
    walls = np.asarray(walls).reshape(GRID_N, GRID_N)
    parent: dict[tuple[int, int], tuple[int, int] | None] = {start: None}
    queue = deque([start])
    while queue:
        cell = queue.popleft()
        if cell == goal:
            path = [cell]
            while parent[path[-1]] is not None:
                path.append(parent[path[-1]])
            return path[::-1]
        for dr, dc in MOVES:
            nxt = (cell[0] + dr, cell[1] + dc)
            if (0 <= nxt[0] < GRID_N and 0 <= nxt[1] < GRID_N and walls[nxt] < 0.5
                    and nxt not in parent):
                parent[nxt] = cell
                queue.append(nxt)
    return None


def next_waypoint(walls: np.ndarray, xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
    """Returns the centre of the last cell of the first straight run of the shortest path."""
    here, goal = tuple(cell_of(xy)), tuple(cell_of(goal_xy))
    path = bfs_path(walls, here, goal)
    if path is None or len(path) == 1:
        return np.asarray(goal_xy, dtype=float)[:2]
    step = np.subtract(path[1], path[0])
    k = 1
    while k + 1 < len(path) and np.array_equal(np.subtract(path[k + 1], path[k]), step):
        k += 1
    return np.asarray(goal_xy, dtype=float)[:2] if path[k] == goal else cell_centre(*path[k])


def demo_action(walls: np.ndarray, xy: np.ndarray, goal_xy: np.ndarray) -> np.ndarray:
    """Scripted demo: follow the shortest path's straight runs along cell centre lines.

    Before moving along a run, the gripper first centres itself on the run's line (the other
    coordinate of the current cell's centre), so it turns corners squarely instead of
    cutting them into a wall. Proportional control: full speed until 2 cm from a target.
    """
    xy = np.asarray(xy, dtype=float)[:2]
    target = next_waypoint(walls, xy, goal_xy)
    error = target - xy
    action = np.clip(error / 0.02, -1.0, 1.0)
    along = int(np.argmax(np.abs(error)))
    across = 1 - along
    line = cell_centre(*cell_of(xy))[across]
    action[across] = np.clip((line - xy[across]) / 0.02, -1.0, 1.0)
    if abs(line - xy[across]) > 0.006 and np.linalg.norm(error) > SUCCESS_M / 2:
        action[along] = 0.0
    return action.astype(np.float32)


# --- the gripper as closed-loop primitives drive it ------------------------------------------

PRIMITIVE_MOVE_M = 0.10  # two cells
"""``move_delta``: largest displacement (m) per axis."""
PRIMITIVE_GAIN = 50.0
"""Full speed until 2 cm from the target (the demo's gain; the 2 cm leash bounds the lead, so
a 10 cm move takes about 9 steps)."""


def _read_hand(obs: dict[str, Any]) -> HandState:
    return HandState(np.asarray(obs["observation"], dtype=float)[:2], float("nan"))


def _command(obs: dict[str, Any], state: HandState, position: np.ndarray,
             rotation: np.ndarray | None, closed: bool) -> np.ndarray:
    return np.clip(PRIMITIVE_GAIN * (position - state.position), -1.0, 1.0).astype(np.float32)


MAZE_ROBOT = RobotControl(act_dim=2, read=_read_hand, command=_command,
                          primitives=(("move_delta", (PRIMITIVE_MOVE_M,) * 2),))
"""The maze gripper's control: (dx, dy) only, a unit moving 3 cm on a 2 cm leash; the height
and the (closed) fingers are held by the env, so ``move_delta`` in the plane is all it has."""
