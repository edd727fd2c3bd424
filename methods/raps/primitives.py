"""Parameterised action primitives and their closed-loop controllers.

Dalal, Pathak and Salakhutdinov, "Accelerating Robotic Reinforcement Learning via
Parameterized Action Primitives", NeurIPS 2021. A primitive is a small controller with
arguments (``lift(h)``: raise the hand by h metres); the learning agent picks a primitive and
its arguments, and the controller turns them into low-level environment actions.

Every primitive is written once, as a *target*: a hand position (plus, where the robot
commands one, a hand orientation) and a finger state. What differs between robots (how the
hand is read from an observation, how an action toward a target is built, which primitives
the hand supports and how far each may go) is the task's ``RobotControl``
(``TaskSpec.robot``, envs/base.py), defined next to the task's env:

==================  ===========================================================
primitive           arguments (mapped from [-1, 1] onto the robot's bound B)
==================  ===========================================================
``move_delta``      one displacement per axis of the hand position, [-B, B] m
``lift``, ``drop``  a height, [0, B] m
``angled_forward``  a distance [0, B] m along the hand's horizontal heading turned
                    by a yaw [-B, B] rad
``rotate``          a turn [-B, B] rad about the hand's approach axis, in place
``grasp``, ``open`` none: close / open the fingers
==================  ===========================================================

A controller runs for at most ``max_steps`` env steps and stops early once its target is
reached: the hand within ``tol_m`` of the target position (and, when an orientation is
commanded, within ``rot_tol_rad`` of it), or, for ``grasp`` / ``open``, the finger opening
settled (changed by less than the robot's ``finger_settle`` in the last step, after at least
two steps). Every primitive takes at least one env step, so a policy that keeps choosing a
primitive whose target already holds still makes progress through the episode. The finger
state (open or closed) persists between primitives: moves keep commanding it, so a grasped
object stays held while the hand lifts it.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import NamedTuple

import numpy as np

from envs.base import HandState, RobotControl

Obs = dict[str, np.ndarray]

ROTATION_TOL_RAD = 0.05
"""Orientation error (rad) under which a commanded hand orientation counts as reached."""
MIN_FINGER_STEPS = 2
"""Steps a finger primitive takes before it may stop (fingers accelerate from rest)."""


@dataclass(frozen=True)
class Target:
    """Where a primitive drives the hand and how it knows it is done."""

    position: np.ndarray
    """Target hand position (m)."""
    rotation: np.ndarray | None = None
    """Target hand orientation (``rotate``), or None: hold the orientation the primitive
    started with (robots without one: nothing to hold)."""
    closed: bool | None = None
    """Finger state to set (grasp/open), or None: keep the current one."""


Plan = Callable[[HandState, np.ndarray], Target]


@dataclass(frozen=True)
class Primitive:
    """A named primitive with its arguments' bounds and the target it plans."""

    name: str
    """Name (``move_delta``, ``lift``, ...)."""
    low: tuple[float, ...]
    """Physical value (m or rad) of each argument at -1."""
    high: tuple[float, ...]
    """Physical value of each argument at +1."""
    plan: Plan
    """(hand state at the start, physical arguments) -> target."""

    @property
    def n_args(self) -> int:
        return len(self.low)

    def scale(self, args: np.ndarray) -> np.ndarray:
        """Maps arguments in [-1, 1] affinely onto [low, high]."""
        low, high = np.asarray(self.low), np.asarray(self.high)
        unit = np.clip(np.asarray(args, dtype=float), -1.0, 1.0)
        return low + (unit + 1.0) * 0.5 * (high - low)


def _up(state: HandState, height: float) -> np.ndarray:
    return state.position + np.array([0.0, 0.0, height])


def _rotate_z(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _angled_forward(state: HandState, x: np.ndarray) -> Target:
    """Moves ``x[0]`` m along the hand's horizontal heading turned by ``x[1]`` rad (yaw)."""
    assert state.rotation is not None
    approach = state.rotation[:, 2]  # the hand's z axis points out between the fingers
    heading = np.array([approach[0], approach[1], 0.0])
    heading /= max(np.linalg.norm(heading), 1e-9)
    return Target(state.position + x[0] * (_rotate_z(float(x[1])) @ heading))


def _rotate(state: HandState, x: np.ndarray) -> Target:
    """Turns the hand by ``x[0]`` rad about its own approach axis, in place."""
    assert state.rotation is not None
    return Target(state.position, rotation=state.rotation @ _rotate_z(float(x[0])))


def _signed(bounds: tuple[float, ...]) -> tuple[float, ...]:
    return tuple(-b for b in bounds)


def _from_zero(bounds: tuple[float, ...]) -> tuple[float, ...]:
    return (0.0,) * len(bounds)


class _Kind(NamedTuple):
    plan: Plan
    low: Callable[[tuple[float, ...]], tuple[float, ...]]
    """The robot's magnitudes -> each argument's value at -1."""
    n_args: int | None
    """Number of arguments; None: one per axis of the hand position."""


# Every primitive, in the order of the high-level action vector (see the module docstring).
KINDS: dict[str, _Kind] = {
    "move_delta": _Kind(lambda s, x: Target(s.position + x), _signed, None),
    "lift": _Kind(lambda s, x: Target(_up(s, x[0])), _from_zero, 1),
    "drop": _Kind(lambda s, x: Target(_up(s, -x[0])), _from_zero, 1),
    "angled_forward": _Kind(_angled_forward, lambda b: (0.0, -b[1]), 2),
    "rotate": _Kind(_rotate, _signed, 1),
    "grasp": _Kind(lambda s, x: Target(s.position, closed=True), _signed, 0),
    "open": _Kind(lambda s, x: Target(s.position, closed=False), _signed, 0),
}


def _library(robot: RobotControl) -> tuple[Primitive, ...]:
    """Returns the primitives a robot supports, in the order of ``KINDS``."""
    bounds = dict(robot.primitives)
    for name, high in bounds.items():
        if name not in KINDS:
            raise ValueError(f"unknown primitive '{name}' in RobotControl.primitives; "
                             f"known: {', '.join(KINDS)}")
        if KINDS[name].n_args not in (None, len(high)):
            raise ValueError(f"primitive '{name}' takes {KINDS[name].n_args} arguments, but "
                             f"RobotControl.primitives gives {len(high)} bounds")
    if robot.finger_settle <= 0 and {"grasp", "open"} & bounds.keys():
        raise ValueError("grasp / open need RobotControl.finger_settle > 0")
    if robot.rotation_error is None and "rotate" in bounds:
        raise ValueError("rotate needs RobotControl.rotation_error")
    return tuple(Primitive(name, kind.low(bounds[name]), bounds[name], kind.plan)
                 for name, kind in KINDS.items() if name in bounds)


class PrimitiveLibrary:
    """A robot's primitives and the argmax parameterisation of choosing one.

    The high-level action is [one score per primitive, then every primitive's arguments in
    library order]; the primitive executed is the argmax of the scores, with its own slice
    of the arguments (Dalal et al. 2021, section 3).

    Args:
        robot: the task's robot control.
        act_dim: the env's action size (checked against the robot's).
    """

    def __init__(self, robot: RobotControl, act_dim: int) -> None:
        if act_dim != robot.act_dim:
            raise ValueError(f"the robot control drives {robot.act_dim} action entries, but "
                             f"the env has {act_dim}; fix the task's TaskSpec.robot")
        self.robot = robot
        self.primitives = _library(robot)
        sizes = [p.n_args for p in self.primitives]
        starts = len(sizes) + np.concatenate([[0], np.cumsum(sizes)[:-1]]).astype(int)
        self.arg_slices = tuple(slice(int(a), int(a) + n) for a, n in zip(starts, sizes))

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(p.name for p in self.primitives)

    @property
    def action_dim(self) -> int:
        """Size of the high-level action vector."""
        return len(self.primitives) + sum(p.n_args for p in self.primitives)

    def decode(self, action: np.ndarray) -> tuple[int, np.ndarray]:
        """Returns (primitive index, its arguments in [-1, 1]) of a high-level action."""
        action = np.asarray(action, dtype=float)
        if action.shape != (self.action_dim,):
            raise ValueError(f"high-level action must have shape ({self.action_dim},), "
                             f"got {action.shape}")
        index = int(np.argmax(action[: len(self.primitives)]))
        return index, action[self.arg_slices[index]]

    def encode(self, index: int, args: np.ndarray | None = None) -> np.ndarray:
        """Returns a high-level action choosing primitive ``index`` with ``args`` in [-1, 1]
        (scores: +1 for it, -1 for the others; other primitives' arguments 0)."""
        action = np.zeros(self.action_dim, dtype=np.float32)
        action[: len(self.primitives)] = -1.0
        action[index] = 1.0
        if self.primitives[index].n_args:
            action[self.arg_slices[index]] = np.asarray(args, dtype=np.float32)
        return action


@dataclass
class _Run:
    """The controller state of the primitive being executed."""

    index: int
    target: Target
    hold: np.ndarray | None
    """Hand orientation at the start, held while the primitive commands none."""
    steps: int = 0
    fingers: float = float("nan")
    """Finger opening when the last action was issued."""


class PrimitiveExecutor:
    """Runs primitives one env step at a time: ``start`` one, then ``step`` until None.

    Keeps the controller state of the current primitive and the finger state between
    primitives; ``reset`` at every episode start (fingers open, no primitive).

    Args:
        library: the robot's primitives.
        max_steps: most env steps a primitive runs.
        tol_m: distance (m) under which a position target counts as reached.
        rot_tol_rad: angle (rad) under which an orientation target counts as reached.
    """

    def __init__(self, library: PrimitiveLibrary, max_steps: int, tol_m: float,
                 rot_tol_rad: float = ROTATION_TOL_RAD) -> None:
        self.library, self.robot = library, library.robot
        self.max_steps, self.tol_m, self.rot_tol_rad = max_steps, tol_m, rot_tol_rad
        self.closed = False
        self.reached = False
        """Whether the last finished primitive reached its target (else it timed out)."""
        self._run: _Run | None = None

    def reset(self) -> None:
        """Forgets the current primitive and opens the fingers (a new episode)."""
        self.closed, self.reached, self._run = False, False, None

    @property
    def active(self) -> bool:
        """Whether a primitive is being executed."""
        return self._run is not None

    def start(self, obs: Obs, high_action: np.ndarray) -> int:
        """Starts the primitive a high-level action chooses; returns its index."""
        index, args = self.library.decode(high_action)
        primitive = self.library.primitives[index]
        state = self.robot.read(obs)
        target = primitive.plan(state, primitive.scale(args))
        if target.closed is not None:
            self.closed = target.closed
        self._run = _Run(index, target, state.rotation)
        return index

    def step(self, obs: Obs) -> np.ndarray | None:
        """Returns the current primitive's next action, or None once it has finished."""
        run = self._run
        if run is None:
            return None
        state = self.robot.read(obs)
        if run.steps >= 1 and self._done(run, state):
            self._run, self.reached = None, True
            return None
        if run.steps >= self.max_steps:
            self._run, self.reached = None, False
            return None
        run.steps += 1
        run.fingers = state.fingers
        rotation = run.hold if run.target.rotation is None else run.target.rotation
        return self.robot.command(obs, state, run.target.position, rotation, self.closed)

    def _done(self, run: _Run, state: HandState) -> bool:
        target = run.target
        if target.closed is not None:  # grasp / open: the fingers have settled
            moved = abs(state.fingers - run.fingers)
            return run.steps >= MIN_FINGER_STEPS and moved < self.robot.finger_settle
        if np.linalg.norm(state.position - target.position) >= self.tol_m:
            return False
        if target.rotation is None:
            return True
        # Only ``rotate`` commands an orientation, and only robots with rotation_error have it.
        assert state.rotation is not None and self.robot.rotation_error is not None
        return self.robot.rotation_error(state.rotation, target.rotation) < self.rot_tol_rad
