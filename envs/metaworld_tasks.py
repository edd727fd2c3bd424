"""``mw/<env-name>``: every Meta-World v3 environment as an rsbench task (adapter).

Not one of the paper's tasks (VGRS, IROS 2026, "Training Fast Robot Policies with Slow
Foundation Models"); an adapter so methods can be run on the Meta-World suite (3.x, MIT).
Each task wraps Meta-World's own environment class with the goal visible and a fresh object
and goal placement on every reset, drawn from the env's seeded RNG (Meta-World's
``seeded_rand_vec``; its "goal observable" classes freeze one placement instead).

Observations are GoalEnv dicts: ``observation`` is Meta-World's 39-value vector (hand xyz,
gripper opening, two object poses, the previous frame of those, the goal); ``achieved_goal``
is the hand position (obs[0:3]) for the ``reach`` tasks and the first object's position
(obs[4:7]) for the rest; ``desired_goal`` is the goal in obs[36:39]. Success is
Meta-World's own ``info["success"]``, copied to ``info["is_success"]``. For some tasks that
success is measured on another point of the object (a peg's tip, a handle), so the goal
vectors are the suite's positions, not the success test.

Deviations from Meta-World: the reward is sparse (-1 until success, 0 at success; Meta-World's
shaped reward stays in ``info["dense_reward"]``); an episode terminates at the first success
(Meta-World's ``AutoTerminateOnSuccessWrapper`` behaviour), which also ends scripted
demonstrations early; the horizon is Meta-World's ``max_path_length`` (500).

The environment names are read from Meta-World's own list (``ALL_V3_ENVIRONMENTS`` in
``metaworld/env_dict.py``) without importing the package, which takes ~0.4 s (scipy); the
package itself is imported on the first env, policy or prompt that needs it.
"""

from __future__ import annotations

import ast
import importlib.util
from functools import cache
from pathlib import Path
from typing import Any

import gymnasium as gym
import numpy as np
from gymnasium import spaces

from benchmark.floor.fm.observations import ended_away, never_rose, went_nowhere
from envs.base import (
    DenseTerm,
    HandState,
    RobotControl,
    StandInKnowledge,
    SubgoalSpace,
    TaskSpec,
    register_task,
)
from envs.scenes import PALETTES

EPISODE_STEPS = 500  # Meta-World's max_path_length
SUCCESS_DISTANCE_M = 0.05  # SawyerXYZEnv.TARGET_RADIUS; tasks may use their own
HAND_LOW_M = (-0.525, 0.348, -0.0525)  # SawyerXYZEnv._HAND_SPACE (checked by a test)
HAND_HIGH_M = (0.525, 1.025, 0.7)
CAMERA_NAME = "corner"  # Meta-World's fixed corner camera (xyz_base.xml)

DEMO_BELOW_90 = frozenset({
    "box-close-v3",        # 0.90 on the first 10 eval seeds, 0.86 on 50
    "peg-insert-side-v3",  # 0.70 on 10, 0.90 on 50
    "sweep-into-v3",       # 0.90 on 10, 0.88 on 50
})
"""Tasks whose Meta-World scripted policy succeeds on fewer than 90% of the first 10 or of
the first 50 eval seeds here (``rsbench demo``, Meta-World 3.1.1, MuJoCo 3.3.0);
they carry the tag ``demo-below-90``. Every other v3 task's policy is at 0.92 or above on 50."""


REPRESENTATIVE = frozenset({"reach-v3", "pick-place-v3", "drawer-open-v3"})
"""A hand-moving, a pick-and-place and an articulated-object task, tagged ``representative``
so per-method contract tests can cover the adapter without running all 50 tasks."""


def v3_env_names() -> list[str]:
    """Returns Meta-World's list of v3 environment names, in its own order.

    Read from the ``ALL_V3_ENVIRONMENTS = _get_env_dict([...])`` literal in the installed
    ``metaworld/env_dict.py``; if that ever stops parsing, the package is imported instead.
    """
    spec = importlib.util.find_spec("metaworld")
    if spec is None or not spec.submodule_search_locations:
        return []
    source = Path(next(iter(spec.submodule_search_locations)), "env_dict.py").read_text()
    for node in ast.walk(ast.parse(source)):
        if (isinstance(node, ast.Assign) and isinstance(node.value, ast.Call)
                and any(getattr(t, "id", None) == "ALL_V3_ENVIRONMENTS" for t in node.targets)):
            return list(ast.literal_eval(node.value.args[0]))
    import metaworld

    return list(metaworld.ALL_V3_ENVIRONMENTS)


def _hand_is_achieved(env_name: str) -> bool:
    """The reach tasks move the hand itself to the goal; every other task moves an object."""
    return env_name.startswith("reach")


class MetaWorldGoalEnv(gym.Env):
    """A Meta-World v3 environment with GoalEnv dict observations and seeded placements."""

    metadata = {"render_modes": ["rgb_array"], "render_fps": 80}

    def __init__(self, env_name: str, render_mode: str | None = None, width: int = 256,
                 height: int = 256):
        import metaworld

        self.env_name = env_name
        self.render_mode = render_mode
        mw = metaworld.ALL_V3_ENVIRONMENTS[env_name](
            render_mode=render_mode, width=width, height=height, camera_name=CAMERA_NAME)
        # What Meta-World's goal-observable classes set, except that placements are drawn
        # from the env's own RNG at every reset instead of being frozen.
        mw._partially_observable = False
        mw._freeze_rand_vec = False
        mw.seeded_rand_vec = True
        mw._set_task_called = True
        del mw.sawyer_observation_space  # a cached property: recomputed with the goal shown
        self._mw = mw
        self._slice = slice(0, 3) if _hand_is_achieved(env_name) else slice(4, 7)
        self.action_space = spaces.Box(-1.0, 1.0, shape=(4,), dtype=np.float32)
        box = lambda n: spaces.Box(-np.inf, np.inf, shape=(n,), dtype=np.float64)  # noqa: E731
        self.observation_space = spaces.Dict(
            {"observation": box(39), "achieved_goal": box(3), "desired_goal": box(3)})

    def _obs(self, flat: np.ndarray) -> dict[str, np.ndarray]:
        flat = np.asarray(flat, dtype=np.float64)
        return {"observation": flat.copy(), "achieved_goal": flat[self._slice].copy(),
                "desired_goal": flat[-3:].copy()}

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        # Meta-World ignores reset(seed=); seed its RNG from ours so one seed fixes the episode.
        self._mw.seed(int(self.np_random.integers(2**31 - 1)))
        flat, _ = self._mw.reset()
        return self._obs(flat), {"is_success": False}

    def step(self, action: np.ndarray):
        flat, dense, _, truncated, info = self._mw.step(np.asarray(action, dtype=np.float32))
        success = bool(info["success"])
        info = {**{k: float(v) for k, v in info.items()}, "is_success": success,
                "dense_reward": float(dense)}
        return self._obs(flat), 0.0 if success else -1.0, success, bool(truncated), info

    def compute_reward(self, achieved_goal: np.ndarray, desired_goal: np.ndarray,
                       info: Any) -> np.ndarray:
        """Returns 0 within ``SUCCESS_DISTANCE_M`` of the goal, else -1 (an approximation of
        Meta-World's success for relabelled goals; a step's own reward uses its success)."""
        distance = np.linalg.norm(np.asarray(achieved_goal) - np.asarray(desired_goal), axis=-1)
        return np.where(distance < SUCCESS_DISTANCE_M, 0.0, -1.0)

    def render(self):
        frame = self._mw.render()
        if frame is None:
            return None
        # The corner camera's MJCF y axis points down (xyaxes "-1 1 0 -0.2 -0.2 -1"), so its
        # image is upside down; turning it half round is the same view with the y axis up.
        return np.ascontiguousarray(np.asarray(frame)[::-1, ::-1])

    @property
    def mujoco_renderer(self) -> Any:
        """Meta-World's renderer, whose context ``render_frame`` makes current."""
        return self._mw.mujoco_renderer

    def close(self) -> None:
        self._mw.close()


# --- the Sawyer hand as closed-loop primitives drive it ----------------------------------------

PRIMITIVE_MOVE_M = 0.06
"""``move_delta``: largest displacement (m) per axis."""
PRIMITIVE_LIFT_M = 0.10
"""``lift`` / ``drop``: largest height change (m)."""
FINGER_SETTLE = 0.005
"""Change of the normalised finger opening obs[3] (1 = open) per step under which ``grasp``
/ ``open`` stop."""
HAND_KP, HAND_KD = 25.0, 40.0
"""PD gains on the hand. The mocap integrates the actions and the hand lags it, so a
proportional command alone overshoots; the damping term uses the hand's previous position,
which Meta-World's observation carries (obs[18:21]). Measured: 8 cm in 10 steps, within 1 cm."""


def _read_hand(obs: dict[str, np.ndarray]) -> HandState:
    flat = np.asarray(obs["observation"], dtype=float)
    return HandState(flat[:3], float(flat[3]))


def _command(obs: dict[str, np.ndarray], state: HandState, position: np.ndarray,
             rotation: np.ndarray | None, closed: bool) -> np.ndarray:
    flat = np.asarray(obs["observation"], dtype=float)
    velocity = state.position - flat[18:21]
    action = np.empty(4, dtype=np.float32)
    action[:3] = np.clip(HAND_KP * (position - state.position) - HAND_KD * velocity, -1, 1)
    action[3] = 1.0 if closed else -1.0
    return action


ROBOT = RobotControl(
    act_dim=4, read=_read_hand, command=_command,
    primitives=(("move_delta", (PRIMITIVE_MOVE_M,) * 3), ("lift", (PRIMITIVE_LIFT_M,)),
                ("drop", (PRIMITIVE_LIFT_M,)), ("grasp", ()), ("open", ())),
    finger_settle=FINGER_SETTLE)
"""The Sawyer hand's control: a persistent mocap moved 1 cm per unit action
(``action_scale``); actions (dx, dy, dz, grip), grip +1 closes, -1 opens."""


class MetaWorldRewardAPI:
    """The reward API for Meta-World adapter tasks: positions (m) in the table's frame."""

    success_distance = SUCCESS_DISTANCE_M

    @staticmethod
    def goal_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Returns the Euclidean distance (m) between batches of positions, shape (N,)."""
        return np.linalg.norm(np.asarray(a)[..., :3] - np.asarray(b)[..., :3], axis=-1)


def sample_reward_inputs(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draws N (achieved, subgoal, goal) positions in the hand's reachable box."""
    draw = lambda: rng.uniform(HAND_LOW_M, HAND_HIGH_M, size=(n, 3))  # noqa: E731
    return {"achieved": draw(), "subgoal": draw(), "goal": draw()}


@cache
def _scripted_policy(env_name: str) -> Any:
    from metaworld.policies import ENV_POLICY_MAP

    return ENV_POLICY_MAP[env_name]()


def _demo_for(env_name: str):
    def demo(obs: dict[str, np.ndarray]) -> np.ndarray:
        """Meta-World's own scripted policy for the task, on the flat observation."""
        action = _scripted_policy(env_name).get_action(np.asarray(obs["observation"]))
        return np.clip(action, -1.0, 1.0).astype(np.float32)

    demo.__name__ = f"metaworld_demo_{env_name.replace('-', '_')}"
    return demo


def _standin(demo) -> StandInKnowledge:
    return StandInKnowledge(
        sparse_expression="np.where(api.goal_distance(achieved, goal) < api.success_distance, "
                          "0.0, -1.0)",
        dense_terms=(
            DenseTerm("goal_distance",
                      "-api.goal_distance(achieved, goal)",
                      1.0,
                      "dense progress toward the goal position",
                      calls_for=ended_away("goal marker"),
                      in_instruction=r"\b(move|bring) [\w' ]+ to the goal\b"),
            DenseTerm("height_error",
                      "-np.abs(achieved[:, 2] - goal[:, 2])",
                      0.5,
                      "bring the tracked point to the goal's height",
                      calls_for=(never_rose(r"\w+"),)),
            DenseTerm("subgoal_distance",
                      "-api.goal_distance(achieved, subgoal)",
                      0.5,
                      "reward reaching the proposed subgoal, so the object stays on course",
                      calls_for=went_nowhere("gripper")),
        ),
        policy_action=lambda obs: demo({k: np.asarray(v) for k, v in obs.items()}).tolist(),
        next_waypoint=lambda obs: list(obs["desired_goal"]),
    )


def _register(env_name: str) -> None:
    env_id = f"rsbench/MW-{env_name}-v0"  # rsbench version 0 of the adapter of {env_name}
    if env_id not in gym.registry:
        gym.register(id=env_id, entry_point=MetaWorldGoalEnv, kwargs={"env_name": env_name},
                     max_episode_steps=EPISODE_STEPS)
    words = env_name.removesuffix("-v3").replace("-", " ")
    mover = "gripper" if _hand_is_achieved(env_name) else "task's object"
    demo = _demo_for(env_name)
    tags = (("metaworld", "adapter")
            + (("demo-below-90",) if env_name in DEMO_BELOW_90 else ())
            + (("representative",) if env_name in REPRESENTATIVE else ()))
    register_task(TaskSpec(
        name=f"mw/{env_name}",
        summary=f"Meta-World {env_name} (adapter)",
        instruction=f"Complete the Meta-World task '{words}': bring the {mover} to the goal "
                    f"position.",
        env_id=env_id,
        episode_steps=EPISODE_STEPS,
        success_threshold=SUCCESS_DISTANCE_M,
        subgoal_space=SubgoalSpace(indices=(0, 1, 2), low=HAND_LOW_M, high=HAND_HIGH_M),
        reward_api=MetaWorldRewardAPI,
        demo_policy=demo,
        sample_reward_inputs=sample_reward_inputs,
        standin=_standin(demo),
        palette=PALETTES.get(f"mw/{env_name}"),
        camera=CAMERA_NAME,
        tags=tags,
        robot=ROBOT,
    ))


for _name in v3_env_names():
    _register(_name)
