"""Scripted demonstration for ``kitchen``: open the microwave, then turn the bottom-burner knob.

The kitchen is driven by joint velocities, so the script plans end-effector waypoints and
turns them into joint velocities through the Jacobian of the ``end_effector`` site
(``mujoco.mj_jacSite``) with damped least squares, on a private copy of the kitchen model
that is set to the state in each observation. The phases are read from the observation
alone (door and knob angles, hand position, finger opening), so the script keeps no state
between calls and recovers if a grasp slips:

1. reach the microwave handle from the front with the fingers open, close them on it, and
   pull the handle along the door's arc until the door is at ``DOOR_OPEN_RAD``;
2. open the fingers and back the hand out of the handle along its approach axis;
3. move in joint space to a posture in front of the knob (the arm's configuration after the
   door cannot reach the knob with the wrist in range), then insert the open fingers beside
   the knob's grip bar and push the bar's lower half round the knob axis with one finger
   until the knob is past ``KNOB_ON_RAD``; then withdraw.

The knob is pushed, not grasped and twisted: a fingertip resting on the knob's base disk
holds it still through the fingers' large torsional friction (MJCF ``condim=6``), so the
fingers stay ``PUSH_DEPTH_M`` short of the disk.

The same kinematics drive the arm for closed-loop primitives (``ROBOT``).
"""

from __future__ import annotations

import mujoco
import numpy as np

from envs import _kitchen_scene as scene
from envs.base import HandState, RobotControl

STEP_S = 0.08
"""Control period of the kitchen (40 MuJoCo steps of 2 ms)."""

VELOCITY_SCALE = 2.0
"""Joint velocity (rad/s) commanded by an action of 1 (gymnasium-robotics' ``act_rng``)."""

# The kitchen clips each position command to these bounds (franka_config.xml ``pos_bound``),
# which are tighter than the joint ranges for joints 4 and 6.
_CONFIG_BOUNDS_RAD = np.array([[-2.9, 2.9], [-1.8, 1.8], [-2.9, 2.9], [-3.1, 0.0],
                               [-2.9, 2.9], [0.0, 3.8], [-2.9, 2.9]])
_LIMIT_MARGIN_RAD = 0.03  # a joint this close to a bound is frozen in the IK solve

# Hand orientations (columns: site x, y, z in the world frame). The site's z axis points out
# between the fingers and its y axis is the direction the fingers open along.
_FACING_FORWARD = np.column_stack([[0.0, 0.0, 1.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0]])
_APPROACH_DOOR = -scene.door_normal(0.0)  # into the closed door
_DOOR_YAW = np.arctan2(_APPROACH_DOOR[1], _APPROACH_DOOR[0]) - np.pi / 2
_FACING_DOOR = np.array([[np.cos(_DOOR_YAW), -np.sin(_DOOR_YAW), 0.0],
                         [np.sin(_DOOR_YAW), np.cos(_DOOR_YAW), 0.0],
                         [0.0, 0.0, 1.0]]) @ _FACING_FORWARD

# Door phase.
GRASP_HEIGHT_M = 0.058   # grasp this far above the handle's centre (clear of its standoff)
GRASP_DEPTH_M = 0.015    # the site stops short of the handle so the bar sits between the pads
PREGRASP_M = 0.12        # start the reach this far in front of the handle
PULL_LEAD_RAD = 0.3      # the pull target leads the door angle by this much
DOOR_OPEN_RAD = -0.85    # pull until the door is open this far (target -0.75 +- 0.3)
DOOR_SAFE_RAD = -0.6     # once released past this, the door is left alone

# Knob phase: postures found offline by IK with joint-limit margins (see module docstring).
_KNOB_PRE_POSTURE = np.array([-1.54, 0.47, 2.22, -2.52, -2.36, 0.45, 2.25])
_KNOB_POSTURE = np.array([-1.03, 0.40, 1.61, -2.21, -2.48, 0.59, 2.27])
PUSH_RADIUS_M = 0.035    # push the bar this far below the knob axis
BAR_HALF_WIDTH_M = 0.014
FINGER_FACE_M = 0.041    # inner face of the +x finger from the site, fingers open
PUSH_DEPTH_M = 0.585     # site y while pushing: pads overlap the bar, tips clear the disk
KNOB_PRE_Y_M = 0.50      # site y in front of the knob before inserting the fingers
PUSH_START_RAD = -0.3    # the finger starts this far (in knob angle) behind the bar
PUSH_LEAD_RAD = 0.8
PUSH_GAIN = 2.0          # stiffer Cartesian command while pushing (the knob is damped)
KNOB_ON_RAD = 0.9        # push until the knob is turned this far (target 0.88 +- 0.3)
NULLSPACE_GAIN = 0.2


class _Arm:
    """A private copy of the kitchen model for the arm's kinematics, Jacobian and gravity."""

    def __init__(self) -> None:
        self.model = mujoco.MjModel.from_xml_path(str(scene.KITCHEN_XML))
        self.data = mujoco.MjData(self.model)
        self.site = mujoco.mj_name2id(self.model, mujoco.mjtObj.mjOBJ_SITE, "end_effector")
        self.kp = self.model.actuator_gainprm[:7, 0].copy()  # position-servo gains
        self.low = np.maximum(self.model.jnt_range[:7, 0], _CONFIG_BOUNDS_RAD[:, 0])
        self.high = np.minimum(self.model.jnt_range[:7, 1], _CONFIG_BOUNDS_RAD[:, 1])
        self._jacp = np.zeros((3, self.model.nv))
        self._jacr = np.zeros((3, self.model.nv))

    def update(self, kitchen_obs: np.ndarray) -> None:
        """Sets the model to the observed joint positions, at rest."""
        self.data.qpos[:9] = kitchen_obs[scene.OBS_ROBOT_QPOS]
        self.data.qpos[9:] = kitchen_obs[scene.OBS_OBJECT_QPOS0:scene.OBS_OBJECT_QPOS0 + 21]
        self.data.qvel[:] = 0.0
        mujoco.mj_forward(self.model, self.data)  # qfrc_bias is then gravity alone
        mujoco.mj_jacSite(self.model, self.data, self._jacp, self._jacr, self.site)

    @property
    def position(self) -> np.ndarray:
        return self.data.site_xpos[self.site].copy()

    @property
    def rotation(self) -> np.ndarray:
        return self.data.site_xmat[self.site].reshape(3, 3).copy()

    @property
    def jacobian(self) -> np.ndarray:
        """Returns the 6x7 site Jacobian (translation rows, then rotation rows)."""
        return np.vstack([self._jacp[:, :7], self._jacr[:, :7]])

    def action(self, dq: np.ndarray, grip: float) -> np.ndarray:
        """Returns the action that moves the joints by ``dq`` (rad) in one control step.

        The kitchen commands position ``observed q + velocity * dt`` to stiff position servos,
        which sag under gravity; adding gravity / kp to the step cancels that sag.
        """
        dq = dq + self.data.qfrc_bias[:7] / self.kp
        action = np.empty(9)
        action[:7] = dq / (VELOCITY_SCALE * STEP_S)
        action[7:] = grip  # +1 opens the fingers, -1 closes them
        return np.clip(action, -1.0, 1.0)


_ARM: _Arm | None = None


def _arm() -> _Arm:
    global _ARM
    if _ARM is None:  # built on first use: importing the task should not load a model
        _ARM = _Arm()
    return _ARM


def rotation_error(rotation: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Returns the rotation vector (world frame) that turns ``rotation`` into ``target``."""
    quat = np.zeros(4)
    mujoco.mju_mat2Quat(quat, (target @ rotation.T).flatten())
    quat = quat if quat[0] >= 0 else -quat  # the short way round
    norm = np.linalg.norm(quat[1:])
    return np.zeros(3) if norm < 1e-12 else 2 * np.arctan2(norm, quat[0]) * quat[1:] / norm


def _ik_step(arm: _Arm, q: np.ndarray, goal: np.ndarray, rotation: np.ndarray, grip: float,
             posture: np.ndarray, max_step_m: float = 0.04) -> np.ndarray:
    """Damped-least-squares step toward a hand pose; the null space pulls toward ``posture``.

    Joints at a bound that the step would push further are frozen and the step re-solved.
    """
    error = goal - arm.position
    error *= min(1.0, max_step_m / max(np.linalg.norm(error), 1e-9))
    weight = 0.5  # radians weigh half as much as metres
    turn = np.clip(rotation_error(arm.rotation, rotation), -0.15, 0.15)
    task = np.concatenate([error, weight * turn])
    jac = arm.jacobian * np.array([1, 1, 1, weight, weight, weight])[:, None]
    free = np.ones(7, dtype=bool)
    for _ in range(3):
        jf = jac * free
        dq = jf.T @ np.linalg.solve(jf @ jf.T + 0.02**2 * np.eye(6), task)
        null = np.eye(7) - np.linalg.pinv(jf, rcond=1e-2) @ jf
        dq = (dq + null @ (NULLSPACE_GAIN * (posture - q))) * free
        pushing = (((q + dq < arm.low + _LIMIT_MARGIN_RAD) & (dq < 0))
                   | ((q + dq > arm.high - _LIMIT_MARGIN_RAD) & (dq > 0)))
        if not (pushing & free).any():
            break
        free &= ~pushing
    return arm.action(np.where(free, dq, 0.0), grip)


def _joint_step(arm: _Arm, q: np.ndarray, posture: np.ndarray, grip: float) -> np.ndarray:
    """Steps straight toward a joint posture, at most 0.12 rad per joint."""
    return arm.action(np.clip(posture - q, -0.12, 0.12), grip)


def _door_phase(arm: _Arm, q: np.ndarray, door: float, fingers: float) -> tuple[str, np.ndarray]:
    hand = arm.position
    handle = scene.handle_position(door, GRASP_HEIGHT_M)
    grasp = handle - GRASP_DEPTH_M * _APPROACH_DOOR
    offset = hand - handle
    lateral = np.linalg.norm(offset - (offset @ _APPROACH_DOOR) * _APPROACH_DOOR)
    mid = (arm.low + arm.high) / 2
    if np.linalg.norm(hand - grasp) > 0.02 and fingers > 0.06:
        target = grasp if lateral <= 0.02 else handle - PREGRASP_M * _APPROACH_DOOR
        return "reach handle", _ik_step(arm, q, target, _FACING_DOOR, 1.0, mid)
    if fingers > 0.045:
        return "grasp handle", _ik_step(arm, q, grasp, _FACING_DOOR, -1.0, mid)
    # The hand keeps its orientation while the door turns: the round handle rolls between
    # the pads, and following the door's yaw would drive wrist joint 6 into its bound.
    ahead = scene.handle_position(door - PULL_LEAD_RAD, GRASP_HEIGHT_M)
    return "pull door", _ik_step(arm, q, ahead - GRASP_DEPTH_M * _APPROACH_DOOR, _FACING_DOOR,
                                 -1.0, mid)


def _push_point(angle: float, depth_m: float) -> np.ndarray:
    """Site position that puts the +x finger's inner face on the bar at knob angle ``angle``.

    ``angle`` is the knob's turn (positive = on); the bar's lower half swings toward -x.
    """
    face_x = (scene.KNOB_POSITION_M[0] - PUSH_RADIUS_M * np.sin(angle)
              + BAR_HALF_WIDTH_M * np.cos(angle))
    face_z = (scene.KNOB_POSITION_M[2] - PUSH_RADIUS_M * np.cos(angle)
              - BAR_HALF_WIDTH_M * np.sin(angle))
    return np.array([face_x - FINGER_FACE_M, depth_m, face_z])


def _knob_phase(arm: _Arm, q: np.ndarray, knob: float) -> tuple[str, np.ndarray]:
    hand = arm.position
    turned = -knob
    start = _push_point(PUSH_START_RAD, PUSH_DEPTH_M)
    front = _push_point(PUSH_START_RAD, KNOB_PRE_Y_M)
    lateral = np.linalg.norm((hand - start)[[0, 2]])
    if turned > KNOB_ON_RAD:
        back = np.array([hand[0], KNOB_PRE_Y_M, hand[2]])
        return "withdraw", _ik_step(arm, q, back, _FACING_FORWARD, 1.0, _KNOB_POSTURE)
    if hand[1] > PUSH_DEPTH_M - 0.015 and lateral < 0.06:
        ahead = _push_point(turned + PUSH_LEAD_RAD, PUSH_DEPTH_M)
        return "push knob", _ik_step(arm, q, hand + PUSH_GAIN * (ahead - hand),
                                     _FACING_FORWARD, 1.0, _KNOB_POSTURE, max_step_m=0.06)
    if lateral < 0.012 and hand[1] > KNOB_PRE_Y_M - 0.03:
        return "insert fingers", _ik_step(arm, q, start, _FACING_FORWARD, 1.0, _KNOB_POSTURE)
    if np.linalg.norm(hand - front) < 0.10:
        return "align at knob", _ik_step(arm, q, front, _FACING_FORWARD, 1.0, _KNOB_POSTURE)
    return "move to knob", _joint_step(arm, q, _KNOB_PRE_POSTURE, 1.0)


def demo_phase(kitchen_obs: np.ndarray) -> tuple[str, np.ndarray]:
    """Returns (phase name, action) for gymnasium-robotics' 59-value kitchen observation."""
    arm = _arm()
    arm.update(kitchen_obs)
    q = kitchen_obs[:7]
    door = float(kitchen_obs[scene.OBS_MICROWAVE])
    knob = float(kitchen_obs[scene.OBS_KNOB])
    fingers = float(kitchen_obs[7] + kitchen_obs[8])
    near_handle = np.linalg.norm(arm.position - scene.handle_position(door, GRASP_HEIGHT_M))
    holding = near_handle < 0.05 and fingers < 0.05
    if door > DOOR_SAFE_RAD or (door > DOOR_OPEN_RAD and holding):
        return _door_phase(arm, q, door, fingers)
    if near_handle < 0.1:
        # Open the fingers in place, then back out along the approach axis.
        back = arm.position - (0.1 * arm.rotation[:, 2] if fingers > 0.07 else 0.0)
        return "release handle", _ik_step(arm, q, back, _FACING_DOOR, 1.0,
                                          (arm.low + arm.high) / 2)
    return _knob_phase(arm, q, knob)


# --- the arm as closed-loop primitives drive it ----------------------------------------------

PRIMITIVE_MOVE_M = 0.15
"""``move_delta``: largest displacement (m) per axis."""
PRIMITIVE_LIFT_M = 0.15
"""``lift`` / ``drop``: largest height change (m)."""
PRIMITIVE_FORWARD_M = 0.15
"""``angled_forward``: largest distance (m)."""
PRIMITIVE_ANGLE_RAD = np.pi / 4
"""``angled_forward``: largest yaw (rad) away from the hand's heading."""
PRIMITIVE_ROTATE_RAD = np.pi / 4
"""``rotate``: largest wrist turn (rad); the IK turns the hand ~0.09 rad a step."""
FINGER_SETTLE_M = 0.002
"""Finger opening change (m) per step under which ``grasp`` / ``open`` stop."""


def _read_hand(obs: dict[str, np.ndarray]) -> HandState:
    flat = np.asarray(obs["observation"], dtype=float)
    arm = _arm()  # the demo's; set from each observation
    arm.update(flat[:59])  # the kitchen's own 59 values (the env appends 2 flags)
    return HandState(arm.position, float(flat[7] + flat[8]), arm.rotation)


def _command(obs: dict[str, np.ndarray], state: HandState, position: np.ndarray,
             rotation: np.ndarray | None, closed: bool) -> np.ndarray:
    arm = _arm()  # set to this observation by the ``_read_hand`` that gave ``state``
    q = np.asarray(obs["observation"], dtype=float)[:7]
    target_rotation = state.rotation if rotation is None else rotation
    action = _ik_step(arm, q, position, target_rotation, -1.0 if closed else 1.0,
                      (arm.low + arm.high) / 2)
    return action.astype(np.float32)


def _rotation_angle(rotation: np.ndarray, target: np.ndarray) -> float:
    """Returns the angle (rad) between two hand orientations."""
    return float(np.linalg.norm(rotation_error(rotation, target)))


ROBOT = RobotControl(
    act_dim=9, read=_read_hand, command=_command,
    primitives=(("move_delta", (PRIMITIVE_MOVE_M,) * 3), ("lift", (PRIMITIVE_LIFT_M,)),
                ("drop", (PRIMITIVE_LIFT_M,)),
                ("angled_forward", (PRIMITIVE_FORWARD_M, PRIMITIVE_ANGLE_RAD)),
                ("rotate", (PRIMITIVE_ROTATE_RAD,)), ("grasp", ()), ("open", ())),
    finger_settle=FINGER_SETTLE_M, rotation_error=_rotation_angle)
"""The Franka arm's Cartesian control: hand targets turned into the 9 joint velocities (7
arm, 2 fingers; +1 opens the fingers) by the demo's IK (a private model copy set to the
observed joints, the ``end_effector`` site Jacobian, damped least squares with the null space
pulled to mid-range, gravity compensation). The hand's orientation is always commanded:
translations hold the orientation the primitive started with."""
