"""``kitchen``: Franka Kitchen, open the microwave fully, then turn the bottom-burner knob on.

One of the paper's four tasks (VGRS, IROS 2026, "Training Fast Robot Policies with Slow
Foundation Models"), built on gymnasium-robotics' FrankaKitchen (Apache-2.0): a 9-DoF Franka
arm driven by joint velocities in [-1, 1] (x 2 rad/s), 0.08 s a step. A subtask counts
complete when gymnasium-robotics would count it (joint error norm below 0.3 rad: door hinge
at -0.75 rad, knob at -0.88 rad).

Order. ``info["is_success"]`` is true when the door is open and the knob is on *now* and the
microwave's first completion came strictly before the knob's: the env records the step at
which each subtask is first complete, and turning the knob on before the door is open
violates the order for the rest of the episode (``info["order_violated"]``).

Goals. ``achieved_goal`` = [door angle (rad), knob angle (rad), hand x, y, z (m)]: the two
object joints the paper's high level proposes full intermediate states of, plus the
end-effector position so reward programs can shape on the hand's distance to the handle and
knob. Subgoals address all five (angles within 0.1 rad, the hand within 5 cm), since the hand
is what the low level moves by itself; the paper's address only the two joints
(``paper_subgoal_space``). ``desired_goal`` = [-0.75,
-0.88, knob position]: the hand entries say where the task ends, success ignores them.

Deviations from the paper / gymnasium-robotics: success needs the order (gymnasium-robotics
ignores it); the episode is 200 steps (gymnasium-robotics: 280) and never terminates early;
the reward is -1 until success, then 0; the observation appends two flags (the microwave has
been completed; the order was violated) to the kitchen's 59 values, so the order is
observable; frames are rendered
without shadows and with a 4-sample buffer of the frame's size (the kitchen's 2560x1920
8-sample buffer and 4096 shadow map take ~0.5 s a frame in software GL; visuals only).

Saved states. ``env.unwrapped.save_state()`` and ``reset(seed=s, options={"state": saved})``
start an episode from a state along a demonstration (Nair et al. 2018). The kitchen's
observation carries noise from its own generator, and the next action's position target is
built from the last noisy joint reading (gymnasium-robotics' ``_ctrl_velocity_limits``), so a
state keeps the last kitchen reading (noisy observation, hand position) and that generator's
state besides the simulator and the order bookkeeping: a restored episode replays the
recorded one exactly, whatever ``s``.
"""

from __future__ import annotations

import contextlib
import io
from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from benchmark.floor.fm.observations import did_not_move, never_appeared, went_nowhere
from envs import _kitchen_demo as demo
from envs import _kitchen_scene as scene
from envs._fetch import (
    restore_sim_state,
    save_sim_state,
    sim_state_shapes,
    state_option,
)
from envs.base import DenseTerm, StandInKnowledge, SubgoalSpace, TaskSpec, register_task
from envs.scenes import KITCHEN

with contextlib.redirect_stderr(io.StringIO()):  # gymnasium_robotics prints an Adroit notice
    from gymnasium_robotics.core import GoalEnv
    from gymnasium_robotics.envs.franka_kitchen.kitchen_env import KitchenEnv

ENV_ID = "rsbench/Kitchen-v0"
EPISODE_STEPS = 200  # the scripted demo finishes by step ~150
OBS_SIZE = 59 + 2
# Where the hand goes (m): the scripted demo's and random actions' hand spanned x -0.81 to
# 0.24, y -0.52 to 0.60, z 1.40 to 2.21 (3 episodes each); the bounds leave a margin.
HAND_LOW_M = (-1.0, -0.8, 1.2)
HAND_HIGH_M = (0.5, 1.0, 2.5)
ANGLE_TOLERANCE_RAD = 0.1  # a third of the completion threshold (0.3 rad)
HAND_TOLERANCE_M = 0.05
DESIRED_GOAL = np.concatenate([[scene.MICROWAVE_TARGET_RAD, scene.KNOB_TARGET_RAD],
                               scene.KNOB_POSITION_M])
CAMERA = {"distance": 1.65, "azimuth": 60.0, "elevation": -28.0,
          "lookat": np.array([-0.5, 0.45, 1.98])}
"""Free camera for frames: the robot from behind its right shoulder, the microwave (left)
and the burner knobs (centre, above the stove) in view."""


class KitchenMicrowaveKnobEnv(GoalEnv):
    """The kitchen task as a GoalEnv that tracks when each subtask is first completed."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 12}

    def __init__(self, render_mode: str | None = None, width: int = 256, height: int = 256):
        self.render_mode = render_mode
        with contextlib.redirect_stderr(io.StringIO()):
            self._kitchen = KitchenEnv(
                tasks_to_complete=list(scene.SUBTASKS), terminate_on_tasks_completed=False,
                remove_task_when_completed=False, render_mode=render_mode, width=width,
                height=height, default_camera_config=CAMERA)
        vis = self._kitchen.model.vis
        vis.quality.shadowsize = 0
        vis.quality.offsamples = 4
        vis.global_.offwidth, vis.global_.offheight = width, height
        self._site = self._kitchen.model.site("end_effector").id
        self.action_space = spaces.Box(-1.0, 1.0, shape=(9,), dtype=np.float32)
        box = lambda n: spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)  # noqa: E731
        self.observation_space = spaces.Dict(
            {"observation": box(OBS_SIZE), "achieved_goal": box(5), "desired_goal": box(5)})
        self._step = 0
        self._done_step = {"microwave": -1, "knob": -1}
        self._order_violated = False
        self._kitchen_obs = np.zeros(OBS_SIZE - 2)  # see _keep_reading
        self._hand_pos = np.zeros(3)

    def _subtasks_now(self) -> tuple[bool, bool]:
        qpos = self._kitchen.data.qpos
        return (bool(scene.microwave_done(qpos[scene.QPOS_MICROWAVE])),
                bool(scene.knob_done(qpos[scene.QPOS_KNOB], qpos[scene.QPOS_BURNER])))

    def _track_order(self) -> None:
        microwave, knob = self._subtasks_now()
        if microwave and self._done_step["microwave"] < 0:
            self._done_step["microwave"] = self._step
        if knob and self._done_step["knob"] < 0:
            self._done_step["knob"] = self._step
            first = self._done_step["microwave"]
            self._order_violated = not 0 <= first < self._step

    def _keep_reading(self, kitchen_obs: dict[str, Any]) -> None:
        """Keeps what the kitchen reported after a reset or step that its state cannot give
        again: its observation (noise drawn once) and the hand position (MuJoCo derives it
        before a step's last substep, so it lags qpos by one 2 ms substep)."""
        self._kitchen_obs = kitchen_obs["observation"]
        self._hand_pos = self._kitchen.data.site_xpos[self._site].copy()

    def _obs(self) -> dict[str, np.ndarray]:
        qpos = self._kitchen.data.qpos
        flags = [float(self._done_step["microwave"] >= 0), float(self._order_violated)]
        achieved = np.concatenate([[qpos[scene.QPOS_MICROWAVE], qpos[scene.QPOS_KNOB]],
                                   self._hand_pos])
        return {"observation": np.concatenate([self._kitchen_obs, flags]).astype(np.float64),
                "achieved_goal": achieved.astype(np.float64),
                "desired_goal": DESIRED_GOAL.copy()}

    def _info(self) -> dict[str, Any]:
        microwave, knob = self._subtasks_now()
        qpos = self._kitchen.data.qpos
        return {
            "is_success": bool(microwave and knob and not self._order_violated
                               and self._done_step["knob"] >= 0),
            "microwave_done": microwave, "knob_done": knob,
            "microwave_done_step": self._done_step["microwave"],
            "knob_done_step": self._done_step["knob"],
            "order_violated": self._order_violated,
            "microwave_angle": float(qpos[scene.QPOS_MICROWAVE]),
            "knob_angle": float(qpos[scene.QPOS_KNOB]),
        }

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Starts an episode; with ``options={"state": saved}`` (from ``save_state()``) the
        seeded reset runs as usual, then the saved state is put back (checked first:
        ValueError if malformed) and its observation and info are returned."""
        state = state_option(options, self._state_shapes())
        super().reset(seed=seed)
        # The kitchen's own RNG (its observation noise) is seeded from ours, so one seed fixes
        # the whole episode and unseeded resets continue the sequence.
        kitchen_obs, _ = self._kitchen.reset(seed=int(self.np_random.integers(2**31 - 1)))
        self._keep_reading(kitchen_obs)
        self._step = 0
        self._done_step = {"microwave": -1, "knob": -1}
        self._order_violated = False
        if state is not None:
            self._load_state(state)
        return self._obs(), self._info()

    def step(self, action: np.ndarray):
        kitchen_obs, *_ = self._kitchen.step(np.asarray(action, dtype=np.float64))
        self._keep_reading(kitchen_obs)
        self._step += 1
        self._track_order()
        obs, info = self._obs(), self._info()
        return obs, 0.0 if info["is_success"] else -1.0, False, False, info

    # --- saved states: ``save_state()`` and ``reset(options={"state": ...})`` ------------

    def save_state(self) -> dict[str, np.ndarray]:
        """Returns copies of everything that decides this episode from now on.

        The kitchen's MuJoCo state (``save_sim_state``), the order bookkeeping (``step``,
        ``done_step`` as [microwave, knob], ``order_violated``), the last reading
        (``kitchen_obs``, ``hand_pos``: see ``_keep_reading``; the restored observation is
        this one, not a fresh draw), the noisy joint reading the next position target
        starts from (``last_robot_qpos``) and the noise generator's state (``noise_rng``).
        """
        robot = self._kitchen.robot_env
        return {**save_sim_state(self._kitchen.model, self._kitchen.data),
                "step": np.array(self._step, dtype=np.int64),
                "done_step": np.array([self._done_step["microwave"], self._done_step["knob"]],
                                      dtype=np.int64),
                "order_violated": np.array(self._order_violated),
                "kitchen_obs": np.array(self._kitchen_obs, dtype=np.float64),
                "hand_pos": self._hand_pos.copy(),
                "last_robot_qpos": np.array(robot._last_robot_qpos, dtype=np.float64),
                "noise_rng": _rng_words(robot.np_random)}

    def _state_shapes(self) -> dict[str, tuple[int, ...]]:
        """Returns the key and shape of every entry of ``save_state()``."""
        return {**sim_state_shapes(self._kitchen.model), "step": (), "done_step": (2,),
                "order_violated": (), "kitchen_obs": (OBS_SIZE - 2,), "hand_pos": (3,),
                "last_robot_qpos": (9,), "noise_rng": (len(_RNG_FIELDS),)}

    def _load_state(self, state: Mapping[str, np.ndarray]) -> None:
        """Writes a checked ``save_state()`` dict back and runs ``mj_forward``."""
        kitchen, robot = self._kitchen, self._kitchen.robot_env
        restore_sim_state(kitchen.model, kitchen.data, state)
        self._step = int(state["step"])
        microwave, knob = (int(v) for v in state["done_step"])
        self._done_step = {"microwave": microwave, "knob": knob}
        self._order_violated = bool(state["order_violated"])
        self._kitchen_obs = np.array(state["kitchen_obs"], dtype=np.float64)
        self._hand_pos = np.array(state["hand_pos"], dtype=np.float64)
        robot._last_robot_qpos = np.array(state["last_robot_qpos"], dtype=np.float64)
        _set_rng_words(robot.np_random, state["noise_rng"])

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info: Any) -> np.ndarray:
        """Returns 0 where both subtasks are complete, else -1 (batched over leading dims).

        The order is history, not state: it is taken from ``info["order_violated"]`` when a
        single step's info dict is given and ignored otherwise (e.g. for relabelled goals).
        The burner slide is taken from the knob (``scene.knob_done``), so this matches the
        step reward to within 1e-4 rad of the knob threshold.
        """
        achieved = np.asarray(achieved_goal)
        both = scene.microwave_done(achieved[..., 0]) & scene.knob_done(achieved[..., 1])
        if isinstance(info, dict) and info.get("order_violated", False):
            both = np.zeros_like(both)
        return np.where(both, 0.0, -1.0)

    def compute_terminated(self, achieved_goal, desired_goal, info) -> bool:
        return False

    def compute_truncated(self, achieved_goal, desired_goal, info) -> bool:
        return False

    def render(self):
        return self._kitchen.render()

    @property
    def mujoco_renderer(self) -> Any:
        """The wrapped kitchen's renderer, whose context ``render_frame`` makes current."""
        return self._kitchen.robot_env.mujoco_renderer

    def close(self) -> None:
        self._kitchen.close()


_RNG_FIELDS = ("state_high", "state_low", "inc_high", "inc_low", "has_uint32", "uinteger")
"""A PCG64 generator's state as 64-bit words (its 128-bit state and increment split)."""
_WORD = (1 << 64) - 1


def _rng_words(rng: np.random.Generator) -> np.ndarray:
    """Returns the state of a PCG64 generator (Gymnasium's ``np_random``) as uint64 words."""
    st = rng.bit_generator.state
    if st["bit_generator"] != "PCG64":
        raise ValueError(f"can only save a PCG64 generator, got {st['bit_generator']}")
    s, inc = st["state"]["state"], st["state"]["inc"]
    return np.array([s >> 64, s & _WORD, inc >> 64, inc & _WORD, st["has_uint32"],
                     st["uinteger"]], dtype=np.uint64)


def _set_rng_words(rng: np.random.Generator, words: np.ndarray) -> None:
    """Puts a PCG64 generator back in the state ``_rng_words`` returned."""
    w = [int(v) for v in np.asarray(words, dtype=np.uint64)]
    rng.bit_generator.state = {
        "bit_generator": "PCG64", "state": {"state": w[0] << 64 | w[1], "inc": w[2] << 64 | w[3]},
        "has_uint32": w[4], "uinteger": w[5]}


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="envs.kitchen:KitchenMicrowaveKnobEnv",
                 max_episode_steps=EPISODE_STEPS)


class KitchenRewardAPI:
    """The reward API handed to synthesized reward code for ``kitchen``.

    Rows of ``achieved``, ``subgoal`` and ``goal`` are [door angle (rad), knob angle (rad),
    hand x, y, z (m)]. Angles are 0 when closed/off and negative when open/on.
    """

    microwave_target = scene.MICROWAVE_TARGET_RAD
    knob_target = scene.KNOB_TARGET_RAD
    completion_threshold = scene.COMPLETION_THRESHOLD_RAD
    knob_position = tuple(float(v) for v in scene.KNOB_POSITION_M)
    microwave_hinge_position = tuple(float(v) for v in scene.MICROWAVE_HINGE_M)

    @staticmethod
    def microwave_angle(achieved: np.ndarray) -> np.ndarray:
        """Returns the microwave door hinge angle (rad; 0 closed, -0.75 open), shape (N,)."""
        return np.asarray(achieved)[..., 0]

    @staticmethod
    def knob_angle(achieved: np.ndarray) -> np.ndarray:
        """Returns the bottom-burner knob angle (rad; 0 off, -0.88 on), shape (N,)."""
        return np.asarray(achieved)[..., 1]

    @staticmethod
    def hand_position(achieved: np.ndarray) -> np.ndarray:
        """Returns the end-effector position (m, world frame), shape (N, 3)."""
        return np.asarray(achieved)[..., 2:5]

    @staticmethod
    def microwave_handle_position(achieved: np.ndarray) -> np.ndarray:
        """Returns the world position (m) of the handle at each row's door angle, (N, 3)."""
        return scene.handle_position(np.asarray(achieved)[..., 0])

    def handle_distance(self, achieved: np.ndarray) -> np.ndarray:
        """Returns the hand's distance (m) to the microwave handle's centre, shape (N,)."""
        return np.linalg.norm(self.hand_position(achieved)
                              - self.microwave_handle_position(achieved), axis=-1)

    def knob_distance(self, achieved: np.ndarray) -> np.ndarray:
        """Returns the hand's distance (m) to the bottom-burner knob, shape (N,)."""
        return np.linalg.norm(self.hand_position(achieved) - np.asarray(self.knob_position),
                              axis=-1)

    @staticmethod
    def microwave_done(achieved: np.ndarray) -> np.ndarray:
        """Returns where the door is open enough to count (within 0.3 rad of -0.75), (N,)."""
        return scene.microwave_done(np.asarray(achieved)[..., 0])

    @staticmethod
    def knob_done(achieved: np.ndarray) -> np.ndarray:
        """Returns where the knob is turned enough to count (within 0.3 rad of -0.88), (N,)."""
        return scene.knob_done(np.asarray(achieved)[..., 1])

    def microwave_progress(self, achieved: np.ndarray) -> np.ndarray:
        """Returns the door's opening as a fraction of its target, clipped to [0, 1], (N,)."""
        return np.clip(self.microwave_angle(achieved) / self.microwave_target, 0.0, 1.0)

    def knob_progress(self, achieved: np.ndarray) -> np.ndarray:
        """Returns the knob's turn as a fraction of its target, clipped to [0, 1], (N,)."""
        return np.clip(self.knob_angle(achieved) / self.knob_target, 0.0, 1.0)

    def ordered_progress(self, achieved: np.ndarray) -> np.ndarray:
        """Returns door progress plus knob progress counted only once the door is open, (N,)."""
        knob = np.where(self.microwave_done(achieved), self.knob_progress(achieved), 0.0)
        return self.microwave_progress(achieved) + knob

    @staticmethod
    def subgoal_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Returns the distance (rad) between the joint entries (door, knob) of a and b, (N,)."""
        return np.linalg.norm(np.asarray(a)[..., :2] - np.asarray(b)[..., :2], axis=-1)


def sample_reward_inputs(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draws N (achieved, subgoal, goal) rows: joint angles in range, hand in the workspace."""

    def draw() -> np.ndarray:
        door = rng.uniform(-1.2, 0.0, size=(n, 1))
        knob = rng.uniform(-1.3, 0.0, size=(n, 1))
        hand = rng.uniform(scene.WORLD_LOW_M, scene.WORLD_HIGH_M, size=(n, 3))
        return np.concatenate([door, knob, hand], axis=1)

    return {"achieved": draw(), "subgoal": draw(), "goal": np.tile(DESIRED_GOAL, (n, 1))}


def kitchen_demo(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Scripted demonstration (see ``envs/_kitchen_demo.py``): observation dict -> action."""
    _, action = demo.demo_phase(np.asarray(obs["observation"], dtype=float)[:59])
    return action.astype(np.float32)


def next_waypoint(obs: dict[str, Any]) -> list[float]:
    """Planner stand-in: the next full intermediate state (subgoal) toward the goal."""
    achieved = np.asarray(obs["achieved_goal"], dtype=float)
    if not scene.microwave_done(achieved[0]):
        handle = scene.handle_position(scene.MICROWAVE_TARGET_RAD)
        return [scene.MICROWAVE_TARGET_RAD, float(achieved[1]), *handle.tolist()]
    return [float(achieved[0]), scene.KNOB_TARGET_RAD, *scene.KNOB_POSITION_M.tolist()]


STANDIN = StandInKnowledge(
    sparse_expression="np.where(np.logical_and(api.microwave_done(achieved), "
                      "api.knob_done(achieved)), 0.0, -1.0)",
    dense_terms=(
        DenseTerm("handle_distance",
                  "np.where(api.microwave_done(achieved), 0.0, -api.handle_distance(achieved))",
                  1.0,
                  "bring the hand to the microwave handle while the door is still shut",
                  calls_for=(did_not_move("microwave"),)),
        DenseTerm("door_progress",
                  "api.microwave_progress(achieved)",
                  1.0,
                  "reward opening the door toward its target angle",
                  calls_for=(did_not_move("microwave"),),
                  in_instruction=r"\bopen the microwave\b"),
        DenseTerm("knob_distance",
                  "np.where(api.microwave_done(achieved), -api.knob_distance(achieved), 0.0)",
                  0.5,
                  "once the door is open, bring the hand to the knob",
                  calls_for=(never_appeared("red burner glow"),)),
        DenseTerm("knob_progress",
                  "np.where(api.microwave_done(achieved), api.knob_progress(achieved), 0.0)",
                  1.0,
                  "reward turning the knob, but only after the door is open",
                  calls_for=(never_appeared("red burner glow"),),
                  in_instruction=r"\bturn the [\w-]+ knob\b"),
        DenseTerm("subgoal_distance",
                  "-api.subgoal_distance(achieved, subgoal)",
                  0.5,
                  "reward reaching the proposed joint state, so the arm stays on course",
                  calls_for=went_nowhere("arm")),
    ),
    policy_action=lambda obs: kitchen_demo({k: np.asarray(v) for k, v in obs.items()}).tolist(),
    next_waypoint=next_waypoint,
)


TASK = register_task(
    TaskSpec(
        name="kitchen",
        summary="Franka Kitchen: open the microwave fully, then turn the bottom-burner knob on",
        instruction="Open the microwave door fully, and only then turn the bottom-burner knob "
                    "on.",
        env_id=ENV_ID,
        episode_steps=EPISODE_STEPS,
        # Radians here, not metres: gymnasium-robotics' completion threshold on joint error.
        success_threshold=scene.COMPLETION_THRESHOLD_RAD,
        # The door and knob angles and the hand position: the hand is what the low level
        # moves by its own actions. The paper's subgoals are the two angles alone.
        subgoal_space=SubgoalSpace(
            indices=(0, 1, 2, 3, 4), low=(-1.2, -1.3, *HAND_LOW_M), high=(0.0, 0.0, *HAND_HIGH_M),
            tolerance=(ANGLE_TOLERANCE_RAD, ANGLE_TOLERANCE_RAD, *(HAND_TOLERANCE_M,) * 3),
            units=("rad", "rad", "m", "m", "m")),
        paper_subgoal_space=SubgoalSpace(indices=(0, 1), low=(-1.2, -1.3), high=(0.0, 0.0),
                                         units=("rad", "rad")),
        reward_api=KitchenRewardAPI,
        demo_policy=kitchen_demo,
        sample_reward_inputs=sample_reward_inputs,
        standin=STANDIN,
        palette=KITCHEN,
        camera="free camera behind the robot's right shoulder (kitchen.CAMERA)",
        tags=("long-horizon", "paper"),
        robot=demo.ROBOT,
        finger_actions=(7, 8),
    )
)
