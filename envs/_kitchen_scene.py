"""Facts about the Franka Kitchen scene shared by ``envs/kitchen.py`` and its scripted demo.

Everything here is read from gymnasium-robotics' kitchen (``franka_kitchen/kitchen_env.py`` and
its MJCF assets, ``assets/kitchen_franka/``, Apache-2.0): the completion targets and threshold
are imported from it, the geometry below was measured from its model and is checked against
the simulator by ``tests/envs/test_kitchen.py``.
"""

from __future__ import annotations

import contextlib
import io
from pathlib import Path

import numpy as np

with contextlib.redirect_stderr(io.StringIO()):  # gymnasium_robotics prints an Adroit notice
    import gymnasium_robotics
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import (
        BONUS_THRESH,
        OBS_ELEMENT_GOALS,
        OBS_ELEMENT_INDICES,
    )

KITCHEN_XML = (Path(gymnasium_robotics.__file__).parent
               / "envs/assets/kitchen_franka/kitchen_assets/kitchen_env_model.xml")
"""The kitchen model gymnasium-robotics builds its FrankaKitchen env from."""

SUBTASKS = ("microwave", "bottom burner")
"""gymnasium-robotics' names of the two subtasks, in the order they must be completed."""

COMPLETION_THRESHOLD_RAD = float(BONUS_THRESH)
"""A subtask counts complete when the norm of its joint error is below this (0.3 rad)."""

MICROWAVE_TARGET_RAD = float(OBS_ELEMENT_GOALS["microwave"][0])
"""Microwave door hinge angle gymnasium-robotics counts as open (-0.75 rad; 0 is closed)."""

KNOB_TARGET_RAD = float(OBS_ELEMENT_GOALS["bottom burner"][0])
"""Bottom-burner knob angle gymnasium-robotics counts as on (-0.88 rad; 0 is off)."""

BURNER_TARGET_M = float(OBS_ELEMENT_GOALS["bottom burner"][1])
"""The burner-plate slide joint's target; it is coupled to the knob (knob = 174 x slide)."""

# qpos indices (the robot's 9 joints come first). "bottom burner" is knob 2 (knob_Joint_2)
# and its burner slide; "microwave" is the door hinge.
QPOS_KNOB, QPOS_BURNER = (int(i) for i in OBS_ELEMENT_INDICES["bottom burner"])
QPOS_MICROWAVE = int(OBS_ELEMENT_INDICES["microwave"][0])

# Indices into gymnasium-robotics' 59-value kitchen observation: robot joint positions (9),
# robot joint velocities (9), then every object qpos (qpos[9:]) and object qvel.
OBS_ROBOT_QPOS = slice(0, 9)
OBS_OBJECT_QPOS0 = 18
OBS_KNOB = OBS_OBJECT_QPOS0 + QPOS_KNOB - 9
OBS_MICROWAVE = OBS_OBJECT_QPOS0 + QPOS_MICROWAVE - 9

KNOB_POSITION_M = np.array([-0.256, 0.6399, 2.2264])
"""World position (m) of the centre of the bottom-burner knob's grip bar (site ``knob2_site``).

The knob turns about the world -y axis through this point's x and z; its grip bar is
vertical when the knob is off, 9.6 cm long and 2.8 cm wide."""

MICROWAVE_HINGE_M = np.array([-1.12758, 0.45491, 1.792])
"""World position (m) of the microwave door's hinge axis (vertical, body ``microdoorroot``)."""

MICROWAVE_YAW_RAD = 0.3
"""Yaw of the microwave about the world z axis (its MJCF ``euler``)."""

HANDLE_OFFSET_M = np.array([0.475, -0.108])
"""Door-frame (x, y) offset (m) of the vertical handle from the hinge (``microhandle_site``)."""

WORLD_LOW_M = np.array([-1.0, -0.2, 1.5])
WORLD_HIGH_M = np.array([0.3, 0.8, 2.6])
"""Box (m) the end effector stays in while it works on the microwave and the knobs."""


def _rotate_z(xy: np.ndarray, angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.stack([c * xy[0] - s * xy[1], s * xy[0] + c * xy[1]], axis=-1)


def handle_position(door_angle: np.ndarray | float, height_m: float = 0.0) -> np.ndarray:
    """Returns the world position (m) of the microwave handle for door hinge angle(s).

    Args:
        door_angle: hinge angle(s) in radians, any shape S (0 closed, negative opens).
        height_m: offset along the handle from its centre (positive up).

    Returns:
        Array of shape S + (3,).
    """
    angle = np.asarray(door_angle, dtype=float)
    xy = _rotate_z(HANDLE_OFFSET_M, MICROWAVE_YAW_RAD + angle) + MICROWAVE_HINGE_M[:2]
    z = np.full(angle.shape + (1,), MICROWAVE_HINGE_M[2] + height_m)
    return np.concatenate([xy, z], axis=-1)


def door_normal(door_angle: float) -> np.ndarray:
    """Returns the door's outward unit normal (world frame) at a hinge angle."""
    xy = _rotate_z(np.array([0.0, -1.0]), MICROWAVE_YAW_RAD + door_angle)
    return np.array([xy[0], xy[1], 0.0])


def microwave_done(door_angle: np.ndarray | float) -> np.ndarray:
    """Returns whether gymnasium-robotics counts the microwave open at these angle(s)."""
    return np.abs(np.asarray(door_angle) - MICROWAVE_TARGET_RAD) < COMPLETION_THRESHOLD_RAD


def knob_done(knob_angle: np.ndarray | float, burner_m: np.ndarray | float | None = None
              ) -> np.ndarray:
    """Returns whether gymnasium-robotics counts the bottom burner on.

    Its criterion is the norm over (knob angle, burner slide); the slide is coupled to the knob
    (slide = knob / 174), so when it is not given it is taken from the knob, which matches
    the simulator's value to within 1e-4.
    """
    knob = np.asarray(knob_angle, dtype=float)
    burner = knob / 174.0 if burner_m is None else np.asarray(burner_m, dtype=float)
    error = np.hypot(knob - KNOB_TARGET_RAD, burner - BURNER_TARGET_M)
    return error < COMPLETION_THRESHOLD_RAD
