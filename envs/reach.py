"""``reach``: Gymnasium-Robotics FetchReach, the suite's quick sanity task.

The Fetch arm moves its gripper to a goal drawn in a box above the table. It is not one of
the paper's four tasks; it is kept so every part of the harness can be exercised in seconds.
"""

from __future__ import annotations

import contextlib
import io

import gymnasium as gym
import numpy as np

from benchmark.floor.fm.observations import ended_away, went_nowhere

# gymnasium_robotics prints a notice about Adroit hand envs (unrelated to Fetch) to stderr on
# import; swallow it so every rsbench command does not start with it.
with contextlib.redirect_stderr(io.StringIO()):
    import gymnasium_robotics  # noqa: F401

from envs._fetch import fetch_robot
from envs.base import DenseTerm, StandInKnowledge, SubgoalSpace, TaskSpec, register_task

ENV_ID = "rsbench/Reach-v0"
EPISODE_STEPS = 50
SUCCESS_DISTANCE_M = 0.05  # FetchReach's own distance_threshold

if ENV_ID not in gym.registry:
    # Built directly from the Gymnasium-Robotics class (not gym.make of FetchReach-v4) so the
    # wrapper stack is the one gym.make(ENV_ID) adds, once.
    gym.register(
        id=ENV_ID,
        entry_point="gymnasium_robotics.envs.fetch.reach:MujocoFetchReachEnv",
        kwargs={"reward_type": "sparse"},
        max_episode_steps=EPISODE_STEPS,
    )


class ReachRewardAPI:
    """The reward API handed to synthesized reward code for ``reach``."""

    success_distance = SUCCESS_DISTANCE_M

    @staticmethod
    def goal_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Returns the Euclidean distance (m) between batches of positions, shape (N,)."""
        return np.linalg.norm(np.asarray(a) - np.asarray(b), axis=-1)

    @staticmethod
    def gripper_position(achieved: np.ndarray) -> np.ndarray:
        """Returns the gripper position (m) from the achieved state."""
        return np.asarray(achieved)[..., :3]


# Workspace box (m) that FetchReach draws gripper positions and goals from.
WORKSPACE_LOW = np.array([1.19, 0.59, 0.38])
WORKSPACE_HIGH = np.array([1.49, 0.91, 0.68])


def sample_reward_inputs(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draws N (achieved, subgoal, goal) triples of gripper positions in the workspace."""
    draw = lambda: rng.uniform(WORKSPACE_LOW, WORKSPACE_HIGH, size=(n, 3))  # noqa: E731
    return {"achieved": draw(), "subgoal": draw(), "goal": draw()}


def reach_demo(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Scripted demonstration: a proportional controller on the gripper position."""
    delta = obs["desired_goal"] - obs["achieved_goal"]
    action = np.zeros(4, dtype=np.float32)
    action[:3] = np.clip(10.0 * delta, -1.0, 1.0)
    return action


STANDIN = StandInKnowledge(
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
                  "the failure was mostly in height",
                  calls_for=()),
        DenseTerm("subgoal_distance",
                  "-api.goal_distance(achieved, subgoal)",
                  0.5,
                  "reward reaching the proposed subgoal, so the gripper stays on course",
                  calls_for=went_nowhere("gripper")),
    ),
    policy_action=lambda obs: reach_demo({k: np.asarray(v) for k, v in obs.items()}).tolist(),
    next_waypoint=lambda obs: list(obs["desired_goal"]),
)


TASK = register_task(
    TaskSpec(
        name="reach",
        summary="FetchReach: move the gripper to a goal above the table (sanity task)",
        instruction="Move the gripper to the goal position.",
        env_id=ENV_ID,
        episode_steps=EPISODE_STEPS,
        success_threshold=SUCCESS_DISTANCE_M,
        # FetchReach samples goals within 0.15 m of the initial gripper position.
        subgoal_space=SubgoalSpace(
            indices=(0, 1, 2), low=(1.10, 0.50, 0.40), high=(1.55, 1.00, 0.90)
        ),
        reward_api=ReachRewardAPI,
        demo_policy=reach_demo,
        sample_reward_inputs=sample_reward_inputs,
        standin=STANDIN,
        camera="external",
        tags=("sanity",),
        # FetchReach's 10-entry observation has the finger joints at 3:5; its fingers are
        # blocked there, so the finger primitives do nothing.
        robot=fetch_robot(slice(3, 5)),
    )
)
