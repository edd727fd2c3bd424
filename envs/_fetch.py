"""Shared pieces of the Fetch tasks (maze, maze_wall, pick_place, bin); not a task itself.

The tasks build on Gymnasium-Robotics' ``MujocoFetchEnv`` (mocap-driven gripper, 20 physics
substeps of 2 ms per env step). This module holds what several of them need: loading an MJCF
template from ``envs/assets/`` that includes the installed Fetch robot (Gymnasium-Robotics'
assets, MIT licence), the object-task env whose achieved state is (object, gripper), the
scripted grasping controller, the summary and reward-API helpers of the object tasks, and the
gripper's control for closed-loop primitives (``fetch_robot``).

Reset to a saved state (Nair et al. 2018, "reset to demonstration states"): an object env's
``save_state()`` returns a dict of arrays, and ``reset(seed=s, options={"state": saved})``
does the usual seeded reset, then puts the simulator (with the positions MuJoCo derived one
substep behind, see ``FetchObjectEnv._mujoco_step``), the goal and the target marker back as
saved. ``save_sim_state`` / ``restore_sim_state`` are the MuJoCo half, shared with the kitchen.
"""

from __future__ import annotations

import contextlib
import io
import string
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

with contextlib.redirect_stderr(io.StringIO()):  # an unrelated Adroit notice on import
    import gymnasium_robotics
from gymnasium_robotics.envs.fetch.fetch_env import MujocoFetchEnv

from envs.base import HandState, RobotControl

FETCH_ASSETS = Path(gymnasium_robotics.__file__).resolve().parent / "envs" / "assets"
"""Installed Gymnasium-Robotics asset folder (robot.xml, shared.xml, meshes, textures)."""
ASSET_DIR = Path(__file__).resolve().parent / "assets"
"""rsbench's own MJCF templates."""

PICK_PLACE_QPOS = {
    "robot0:slide0": 0.405,
    "robot0:slide1": 0.48,
    "robot0:slide2": 0.0,
    "object0:joint": [1.25, 0.53, 0.4, 1.0, 0.0, 0.0, 0.0],
}
"""Initial joint positions of FetchPickAndPlace (robot base slides, block pose)."""

TABLE_TOP_M = 0.40  # height of the table surface in every Fetch scene
BLOCK_HALF_M = 0.025  # half the side of the 5 cm block
OBJECT_FINGER_JOINTS = slice(9, 11)
"""Where the object tasks' 25-entry observation has the two finger joints (m)."""

# A closer view than Gymnasium-Robotics' default (2.5 m away), so the block and the gripper
# fill a 256x256 frame.
OBJECT_CAMERA = {"distance": 1.25, "azimuth": 150.0, "elevation": -30.0,
                 "lookat": np.array([1.30, 0.75, 0.50])}


def load_template(name: str, **fields: str) -> mujoco.MjModel:
    """Compiles ``envs/assets/<name>`` with ``${fetch}`` and ``fields`` substituted."""
    text = string.Template((ASSET_DIR / name).read_text(encoding="utf-8"))
    return mujoco.MjModel.from_xml_string(text.substitute(fetch=str(FETCH_ASSETS), **fields))


def initialize_from_model(env: MujocoFetchEnv, model: mujoco.MjModel) -> None:
    """Does what ``MujocoRobotEnv._initialize_simulation`` does, from a compiled model.

    Gymnasium-Robotics loads the model from a file path; the rsbench scenes are templates
    compiled from a string, so the env classes call this instead.
    """
    env.model = model
    env.data = mujoco.MjData(model)
    env._model_names = env._utils.MujocoModelNames(model)
    model.vis.global_.offwidth = env.width
    model.vis.global_.offheight = env.height
    env._env_setup(initial_qpos=env.initial_qpos)
    env.initial_time = env.data.time
    env.initial_qpos = np.copy(env.data.qpos)
    env.initial_qvel = np.copy(env.data.qvel)


def hide_mocap_crosshair(model: mujoco.MjModel) -> None:
    """Hides the green crosshair (1 m long thin boxes) robot.xml draws at the mocap target."""
    body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "robot0:mocap")
    model.geom_rgba[model.geom_bodyid == body, 3] = 0.0


def site_id(model: mujoco.MjModel, name: str) -> int:
    """Returns the id of the site ``name``."""
    return mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_SITE, name)


# --- saved simulator states (the ``state`` reset option) -----------------------------------

STATE_OPTION = "state"
"""The ``reset`` option that carries a state from ``save_state()``."""


def sim_state_shapes(model: mujoco.MjModel) -> dict[str, tuple[int, ...]]:
    """Returns the key and shape of every entry ``save_sim_state`` writes for ``model``."""
    shapes: dict[str, tuple[int, ...]] = {
        "time": (), "qpos": (model.nq,), "qvel": (model.nv,),
        "qacc_warmstart": (model.nv,), "ctrl": (model.nu,)}
    if model.na:
        shapes["act"] = (model.na,)
    if model.nmocap:
        shapes["mocap_pos"] = (model.nmocap, 3)
        shapes["mocap_quat"] = (model.nmocap, 4)
    return shapes


def save_sim_state(model: mujoco.MjModel, data: mujoco.MjData) -> dict[str, np.ndarray]:
    """Returns copies of what decides the next ``mj_step`` (MuJoCo's integration state).

    Besides time, qpos, qvel, act and the mocap targets this keeps the controls and the
    solver's warm start (``qacc_warmstart``): ``mj_step`` starts its constraint solver from
    the last step's accelerations, so without it a restored run drifts from the recorded one
    in the last bits. Applied forces and ``eq_active`` are left out: no rsbench env sets them.
    """
    state = {"time": np.array(data.time), "qpos": data.qpos.copy(), "qvel": data.qvel.copy(),
             "qacc_warmstart": data.qacc_warmstart.copy(), "ctrl": data.ctrl.copy()}
    if model.na:
        state["act"] = data.act.copy()
    if model.nmocap:
        state["mocap_pos"] = data.mocap_pos.copy()
        state["mocap_quat"] = data.mocap_quat.copy()
    return state


def restore_sim_state(model: mujoco.MjModel, data: mujoco.MjData,
                      state: Mapping[str, np.ndarray],
                      kinematics: tuple[np.ndarray, np.ndarray] | None = None) -> None:
    """Puts a ``save_sim_state`` dict back into ``data`` and runs ``mj_forward``.

    Args:
        model: the model; its fields a saved state moved must be back already.
        data: the data to write.
        state: what ``save_sim_state`` returned (checked by ``check_state``).
        kinematics: the (qpos, qvel) to derive positions and velocities from, where the
            recorded ones lag the state (after ``mj_step``); None derives them from the state.
    """
    _write_sim_state(model, data, state)
    if kinematics is not None:
        data.qpos[:], data.qvel[:] = kinematics
    mujoco.mj_forward(model, data)
    # mj_forward writes the solver's result into qacc_warmstart (and here the kinematics'
    # qpos, qvel), so the state goes in again over what it derived.
    _write_sim_state(model, data, state)


def _write_sim_state(model: mujoco.MjModel, data: mujoco.MjData,
                     state: Mapping[str, np.ndarray]) -> None:
    """Writes the entries of a ``save_sim_state`` dict into ``data``, deriving nothing."""
    data.time = float(state["time"])
    for key in sim_state_shapes(model):
        if key != "time":
            getattr(data, key)[:] = state[key]


def state_option(options: Mapping[str, Any] | None,
                 shapes: Mapping[str, tuple[int, ...]]) -> Mapping[str, np.ndarray] | None:
    """Returns the saved state a ``reset`` was given in ``options``, checked against
    ``shapes`` (``check_state``), or None when ``options`` holds no ``"state"``."""
    if options is None or STATE_OPTION not in options:
        return None
    state = options[STATE_OPTION]
    check_state(state, shapes)
    return state


def check_state(state: Any, shapes: Mapping[str, tuple[int, ...]]) -> None:
    """Raises ValueError unless ``state`` is a dict with exactly the keys of ``shapes``, each
    an array of that shape (as ``save_state()`` returns it)."""
    if not isinstance(state, Mapping):
        raise ValueError(f"reset option 'state' must be the dict save_state() returns, "
                         f"got {type(state).__name__}")
    missing, unknown = sorted(set(shapes) - set(state)), sorted(set(state) - set(shapes))
    if missing or unknown:
        raise ValueError(f"saved state has missing keys {missing} and unknown keys {unknown}; "
                         f"expected {sorted(shapes)} (save it with env.unwrapped.save_state())")
    for key, shape in shapes.items():
        got = np.shape(state[key])
        if got != shape:
            raise ValueError(f"saved state '{key}' has shape {got}, expected {shape}")


class FetchObjectEnv(MujocoFetchEnv):
    """Fetch with one block whose ``achieved_goal`` is (block xyz, gripper xyz), 6 entries.

    ``desired_goal`` has the same layout (GoalEnv relabelling swaps one for the other); its
    gripper half repeats the goal, and success reads only the block half (``_block_success``).
    The observation is Gymnasium-Robotics' 25-entry Fetch observation unchanged.
    """

    def __init__(self, model_path: str, **kwargs: Any) -> None:
        kwargs.setdefault("default_camera_config", OBJECT_CAMERA)
        super().__init__(
            model_path=model_path, has_object=True, block_gripper=False, n_substeps=20,
            gripper_extra_height=0.2, target_in_the_air=True, target_offset=0.0,
            obj_range=0.15, target_range=0.15, distance_threshold=0.05,
            initial_qpos=dict(PICK_PLACE_QPOS), reward_type="sparse", **kwargs)
        self._keep_kinematics_state()

    def _get_obs(self) -> dict[str, np.ndarray]:
        obs = super()._get_obs()
        grip = obs["observation"][:3]
        obs["achieved_goal"] = np.concatenate([obs["achieved_goal"], grip])
        return obs

    def _block_success(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        """Returns 1.0 where the block half of ``achieved`` satisfies ``desired``, else 0.0."""
        raise NotImplementedError

    def compute_reward(self, achieved_goal: np.ndarray, goal: np.ndarray,
                       info: Any) -> np.ndarray:
        """Sparse: 0 where the block satisfies the goal, -1 elsewhere (batched)."""
        return self._block_success(achieved_goal, goal) - 1.0

    def _is_success(self, achieved_goal: np.ndarray, desired_goal: np.ndarray) -> np.ndarray:
        return self._block_success(achieved_goal, desired_goal)

    def _render_callback(self) -> None:
        # The base class places the target marker from a 3-entry goal; ours has 6.
        sites_offset = (self.data.site_xpos - self.model.site_pos).copy()
        sid = site_id(self.model, "target0")
        self.model.site_pos[sid] = self.goal[:3] - sites_offset[0]
        mujoco.mj_forward(self.model, self.data)
        self._keep_kinematics_state()

    # --- saved states: ``save_state()`` and ``reset(options={"state": ...})`` ------------

    def _mujoco_step(self, action: np.ndarray) -> None:
        # The same 20 substeps as Gymnasium-Robotics, split to keep the state the last one
        # starts from: mj_step derives positions and velocities (xpos, site_xpos, Jacobians)
        # before integrating, so after a step they are those of that state, and both the
        # observation and the next action's mocap reset (``reset_mocap2body_xpos``) read them.
        mujoco.mj_step(self.model, self.data, nstep=self.n_substeps - 1)
        self._keep_kinematics_state()
        mujoco.mj_step(self.model, self.data)

    def _keep_kinematics_state(self) -> None:
        """Records the (qpos, qvel) that ``data``'s derived positions and velocities are of."""
        self._kinematics_state = (self.data.qpos.copy(), self.data.qvel.copy())

    def save_state(self) -> dict[str, np.ndarray]:
        """Returns copies of everything that decides this episode from now on.

        The MuJoCo state (``save_sim_state``); the (qpos, qvel) its derived positions and
        velocities are of (``kinematics_qpos``, ``kinematics_qvel``: one 2 ms substep behind
        after a step, see ``_mujoco_step``); the goal; the target marker's model position
        (``_render_callback`` moves it). Subclasses add what their ``_reset_sim`` draws
        outside qpos. ``reset(options={"state": saved})`` puts it back.
        """
        state = save_sim_state(self.model, self.data)
        qpos, qvel = self._kinematics_state
        state["kinematics_qpos"], state["kinematics_qvel"] = qpos.copy(), qvel.copy()
        state["goal"] = np.array(self.goal, dtype=np.float64)
        state["target_site_pos"] = self.model.site_pos[site_id(self.model, "target0")].copy()
        return state

    def _state_shapes(self) -> dict[str, tuple[int, ...]]:
        """Returns the key and shape of every entry of ``save_state()``."""
        goal = self.observation_space["desired_goal"]
        return {**sim_state_shapes(self.model), "kinematics_qpos": (self.model.nq,),
                "kinematics_qvel": (self.model.nv,), "goal": tuple(goal.shape or ()),
                "target_site_pos": (3,)}

    def _load_state(self, state: Mapping[str, np.ndarray]) -> None:
        """Writes a checked ``save_state()`` dict back and runs ``mj_forward``.

        Subclasses put their own model fields back first, then call this.
        """
        self.goal = np.array(state["goal"], dtype=np.float64)
        self.model.site_pos[site_id(self.model, "target0")] = state["target_site_pos"]
        # Positions and velocities derived from the state the recorded ones were of, so
        # ``data`` reads as the recorded env's did.
        kinematics = (np.array(state["kinematics_qpos"]), np.array(state["kinematics_qvel"]))
        restore_sim_state(self.model, self.data, state, kinematics)
        self._kinematics_state = kinematics

    def reset(self, *, seed: int | None = None,
              options: dict[str, Any] | None = None) -> tuple[dict[str, np.ndarray], dict]:
        """Gymnasium-Robotics' seeded reset; with ``options={"state": saved}`` it then
        restores ``saved`` (from ``save_state()``) and returns that state's observation.

        The state is checked before the reset, so a malformed one (ValueError) leaves the env
        and its random generator untouched; a valid one still draws the usual reset, so the
        generator advances exactly as in a plain reset.
        """
        state = state_option(options, self._state_shapes())
        obs, info = super().reset(seed=seed, options=options)
        self._keep_kinematics_state()  # _reset_sim ends with mj_forward
        if state is None:
            return obs, info
        self._load_state(state)
        if self.render_mode == "human":
            self.render()
        return self._get_obs(), info


# --- the observation of an object task, by name (Gymnasium-Robotics' Fetch layout) ---------


def grip_pos(obs: dict[str, Any]) -> np.ndarray:
    """Returns the gripper position (m) from an observation dict."""
    return np.asarray(obs["observation"], dtype=float)[:3]


def block_pos(obs: dict[str, Any]) -> np.ndarray:
    """Returns the block position (m) from an observation dict."""
    return np.asarray(obs["observation"], dtype=float)[3:6]


def finger_width(obs: dict[str, Any]) -> float:
    """Returns the opening between the fingers (m): the sum of both finger joints."""
    return float(np.sum(np.asarray(obs["observation"], dtype=float)[OBJECT_FINGER_JOINTS]))


GRASP_WIDTH_M = 0.055
"""Finger opening below which closed fingers with the block between them hold it (the block
is 0.05 m wide; fully open is 0.10 m)."""


def holds_block(obs: dict[str, Any]) -> bool:
    """True when the block sits between the closed fingers."""
    rel = block_pos(obs) - grip_pos(obs)
    return bool(np.linalg.norm(rel) < 0.02 and 0.03 < finger_width(obs) < GRASP_WIDTH_M)


def move_action(target: np.ndarray, grip: np.ndarray, gripper: float,
                gain: float = 12.0) -> np.ndarray:
    """Returns a Fetch action: a proportional step toward ``target`` and a finger command."""
    action = np.zeros(4, dtype=np.float32)
    action[:3] = np.clip(gain * (np.asarray(target) - grip), -1.0, 1.0)
    action[3] = gripper
    return action


def grasp_action(obs: dict[str, Any]) -> np.ndarray | None:
    """The grasping half of the scripted demos; None once the block is held.

    Stateless, so it reads its phase from the observation: above the block with open fingers
    until aligned (3 cm above it while far, so the fingers do not push it), then down to it,
    then close.
    """
    if holds_block(obs):
        return None
    grip, block = grip_pos(obs), block_pos(obs)
    rel = block - grip
    open_f, close_f = 1.0, -1.0
    if np.linalg.norm(rel[:2]) > 0.012:
        hover = block + np.array([0.0, 0.0, 0.06])
        # Rise first when low and off to the side, then travel at hover height.
        if rel[2] > -0.04 and np.linalg.norm(rel[:2]) > 0.03:
            return move_action(np.array([grip[0], grip[1], hover[2]]), grip, open_f)
        return move_action(hover, grip, open_f)
    if rel[2] < -0.008:  # aligned above: descend with open fingers
        return move_action(block, grip, open_f)
    # At the block: close, unless the fingers already closed on nothing (then open again).
    return move_action(block, grip, open_f if finger_width(obs) < 0.03 else close_f)


# --- the gripper as closed-loop primitives drive it ----------------------------------------

PRIMITIVE_MOVE_M = 0.10
"""``move_delta``: largest displacement (m) per axis."""
PRIMITIVE_LIFT_M = 0.15
"""``lift`` / ``drop``: largest height change (m)."""
FINGER_SETTLE_M = 0.002
"""Finger opening change (m) per step under which ``grasp`` / ``open`` stop."""
PRIMITIVE_GAIN = 20.0
"""A unit action moves the mocap 5 cm, so gain 20 commands the whole error at once
(measured: a 15 cm move is within 1 cm after 4 steps, without overshoot)."""


def fetch_robot(finger_joints: slice) -> RobotControl:
    """Returns the Fetch gripper's control: mocap position steps, re-centred on the gripper.

    Actions are (dx, dy, dz, fingers): a unit moves the mocap 5 cm; fingers +1 open, -1 close.

    Args:
        finger_joints: where the observation has the two finger joints (their sum is the
            opening).
    """

    def read(obs: dict[str, Any]) -> HandState:
        fingers = float(np.sum(np.asarray(obs["observation"], dtype=float)[finger_joints]))
        return HandState(grip_pos(obs), fingers)

    def command(obs: dict[str, Any], state: HandState, position: np.ndarray,
                rotation: np.ndarray | None, closed: bool) -> np.ndarray:
        return move_action(position, state.position, -1.0 if closed else 1.0, PRIMITIVE_GAIN)

    return RobotControl(
        act_dim=4, read=read, command=command,
        primitives=(("move_delta", (PRIMITIVE_MOVE_M,) * 3), ("lift", (PRIMITIVE_LIFT_M,)),
                    ("drop", (PRIMITIVE_LIFT_M,)), ("grasp", ()), ("open", ())),
        finger_settle=FINGER_SETTLE_M)


OBJECT_ROBOT = fetch_robot(OBJECT_FINGER_JOINTS)
"""The gripper's control in the object tasks (pick_place, bin)."""


# --- the reward API and summaries shared by the object tasks --------------------------------


class ObjectRewardAPI:
    """Accessors of the (block, gripper) achieved state shared by pick_place and bin."""

    block_half_size = BLOCK_HALF_M
    table_top = TABLE_TOP_M

    @staticmethod
    def object_position(achieved: np.ndarray) -> np.ndarray:
        """Returns the block position (m), shape (N, 3), from achieved states (N, 6)."""
        return np.asarray(achieved)[..., 0:3]

    @staticmethod
    def gripper_position(achieved: np.ndarray) -> np.ndarray:
        """Returns the gripper position (m), shape (N, 3), from achieved states (N, 6)."""
        return np.asarray(achieved)[..., 3:6]

    @staticmethod
    def distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Returns the Euclidean distance (m) between batches of 3D points, shape (N,)."""
        return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)

    @staticmethod
    def gripper_object_distance(achieved: np.ndarray) -> np.ndarray:
        """Returns the gripper-to-block distance (m), shape (N,)."""
        a = np.asarray(achieved)
        return np.linalg.norm(a[..., 0:3] - a[..., 3:6], axis=-1)


def object_track(records: list[dict[str, Any]]) -> dict[str, np.ndarray]:
    """Returns the block, gripper and finger-width tracks of an episode's records."""
    obs = np.array([r["observation"] for r in records])
    return {"block": obs[:, 3:6], "grip": obs[:, 0:3],
            "width": obs[:, OBJECT_FINGER_JOINTS].sum(axis=1)}


def every(track: np.ndarray, n: int = 6) -> list[list[float]]:
    """Returns ``n`` evenly spaced rows of a track, rounded to mm (for compact summaries)."""
    idx = np.linspace(0, len(track) - 1, min(n, len(track))).round().astype(int)
    return np.asarray(track)[idx].round(3).tolist()


def held_steps(track: dict[str, np.ndarray]) -> np.ndarray:
    """Returns a boolean per step: the block between closed fingers (as ``holds_block``)."""
    near = np.linalg.norm(track["block"] - track["grip"], axis=1) < 0.02
    return near & (track["width"] > 0.03) & (track["width"] < GRASP_WIDTH_M)

