"""``pick_place``: Fetch picks up the block and raises it to a goal above the table.

Reference: the VGRS paper (IROS 2026, "Training Fast Robot Policies with Slow Foundation
Models"), pick-and-place task: Gymnasium-Robotics' FetchPickAndPlace with the goal always in
the air above the table at a fixed height.

Deviations and decisions:

- Goal: (x, y) drawn as FetchPickAndPlace draws it (within 0.15 m of the gripper's start),
  height fixed at 0.625 m (0.2 m above the block's resting height); FetchPickAndPlace puts
  half of its goals on the table and the rest at random heights.
- ``achieved_goal`` is (block xyz, gripper xyz). Subgoals address both halves, each entry
  reached within 2.5 cm: the gripper is what the low level moves by its own actions, and the
  block follows once held. The paper's subgoals address the block alone
  (``paper_subgoal_space``, ``two_level.subgoals = "paper"``), which the low level cannot
  move by itself within a window (issue 29). ``desired_goal`` is (goal, goal);
  success reads only the block half: the block within 5 cm of the goal (Fetch's threshold).
- 50 steps an episode (FetchPickAndPlace's limit); the scripted demo needs about 25.
- The camera is a free camera closer than Gymnasium-Robotics' default, and the green
  crosshair robot.xml draws at the mocap target is hidden.
- ``reset(seed=s, options={"state": env.unwrapped.save_state()})`` starts an episode from a
  saved state (simulator, goal), as ``envs/_fetch.py`` describes.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from benchmark.floor.fm.observations import did_not_move, ended_off, never_rose
from envs._fetch import (
    BLOCK_HALF_M,
    FETCH_ASSETS,
    OBJECT_ROBOT,
    TABLE_TOP_M,
    FetchObjectEnv,
    ObjectRewardAPI,
    block_pos,
    grasp_action,
    grip_pos,
    hide_mocap_crosshair,
    holds_block,
    move_action,
)
from envs.base import DenseTerm, StandInKnowledge, SubgoalSpace, TaskSpec, register_task
from envs.scenes import PICK_PLACE

ENV_ID = "rsbench/PickPlace-v0"
EPISODE_STEPS = 50
SUCCESS_M = 0.05  # FetchPickAndPlace's distance_threshold
REST_HEIGHT_M = TABLE_TOP_M + BLOCK_HALF_M  # the block's centre when it lies on the table
GOAL_HEIGHT_M = REST_HEIGHT_M + 0.20  # the goal is always 0.2 m above the resting block
GOAL_RANGE_M = 0.15  # goal (x, y) within this of the gripper's start (FetchPickAndPlace)
REACH_HEIGHT_M = 1.15  # highest grip point measured above the table (arm fully raised)
# Subgoals: the block and the gripper (the low level moves the gripper by itself, and the
# block once it holds it), each entry within 2.5 cm (the block's half side).
OBJECT_SUBGOAL_LOW = (1.05, 0.40, REST_HEIGHT_M, 1.05, 0.40, REST_HEIGHT_M)
OBJECT_SUBGOAL_HIGH = (1.55, 1.10, 0.90, 1.55, 1.10, 0.90)
OBJECT_TOLERANCE = (BLOCK_HALF_M,) * 6


class FetchPickRaiseEnv(FetchObjectEnv):
    """FetchPickAndPlace (its scene, block and start states) with the goal at a fixed height."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(model_path=str(FETCH_ASSETS / "fetch" / "pick_and_place.xml"),
                         **kwargs)
        hide_mocap_crosshair(self.model)

    def _sample_goal(self) -> np.ndarray:
        xy = self.initial_gripper_xpos[:2] + self.np_random.uniform(
            -GOAL_RANGE_M, GOAL_RANGE_M, size=2)
        goal = np.array([xy[0], xy[1], GOAL_HEIGHT_M])
        return np.concatenate([goal, goal])

    def _block_success(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        d = np.linalg.norm(np.asarray(achieved)[..., :3] - np.asarray(desired)[..., :3], axis=-1)
        return (d < SUCCESS_M).astype(np.float32)


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="envs.pick_place:FetchPickRaiseEnv",
                 max_episode_steps=EPISODE_STEPS)


class PickPlaceRewardAPI(ObjectRewardAPI):
    """Reward API of ``pick_place``: rows of achieved/subgoal/goal are (block xyz, gripper xyz).

    A goal row's two halves both hold the goal position.
    """

    success_distance = SUCCESS_M
    table_height = REST_HEIGHT_M
    goal_height = GOAL_HEIGHT_M
    max_height = REACH_HEIGHT_M

    @staticmethod
    def goal_position(goal: np.ndarray) -> np.ndarray:
        """Returns the goal position (m), shape (N, 3), from goal rows (N, 6)."""
        return np.asarray(goal)[..., 0:3]

    @staticmethod
    def goal_distance(a: np.ndarray, b: np.ndarray) -> np.ndarray:
        """Returns the block-to-block distance (m) of two batches of rows (N, 6), shape (N,)."""
        return np.linalg.norm(np.asarray(a)[..., 0:3] - np.asarray(b)[..., 0:3], axis=-1)

    @staticmethod
    def lift_height(achieved: np.ndarray) -> np.ndarray:
        """Returns how far (m) the block is above its resting height on the table, (N,)."""
        return np.asarray(achieved)[..., 2] - REST_HEIGHT_M


def sample_reward_inputs(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draws N (achieved, subgoal, goal) rows: half with the block on the table and the
    gripper anywhere over it, half with the block held in the air in the gripper."""
    centre = np.array([1.34, 0.75])
    block = np.column_stack([rng.uniform(centre - 0.15, centre + 0.15, size=(n, 2)),
                             np.full(n, REST_HEIGHT_M)])
    grip = np.column_stack([rng.uniform(centre - 0.2, centre + 0.2, size=(n, 2)),
                            rng.uniform(REST_HEIGHT_M, 0.8, size=n)])
    held = rng.random(n) < 0.5
    block[held] = grip[held] + rng.normal(0.0, 0.005, size=(int(held.sum()), 3))
    sub = np.column_stack([rng.uniform(centre - 0.2, centre + 0.2, size=(n, 2)),
                           rng.uniform(REST_HEIGHT_M, 0.8, size=n)])
    goal = np.column_stack([rng.uniform(centre - GOAL_RANGE_M, centre + GOAL_RANGE_M, (n, 2)),
                            np.full(n, GOAL_HEIGHT_M)])
    return {"achieved": np.hstack([block, grip]), "subgoal": np.hstack([sub, sub]),
            "goal": np.hstack([goal, goal])}


def pick_place_demo(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Scripted demonstration: above the block, down, close, then carry the block to the goal
    (the gripper aims so that the block, not the grip point, lands on the goal)."""
    action = grasp_action(obs)
    if action is not None:
        return action
    grip = grip_pos(obs)
    target = np.asarray(obs["desired_goal"], dtype=float)[:3] - (block_pos(obs) - grip)
    return move_action(target, grip, -1.0)


def next_waypoint(obs: dict[str, Any]) -> list[float]:
    """Planner stand-in: a block subgoal 10 cm above where it lies until held, then the goal."""
    if holds_block(obs):
        return list(np.asarray(obs["desired_goal"], dtype=float)[:3])
    return (block_pos(obs) + np.array([0.0, 0.0, 0.10])).tolist()


STANDIN = StandInKnowledge(
    sparse_expression="np.where(api.goal_distance(achieved, goal) < api.success_distance, "
                      "0.0, -1.0)",
    dense_terms=(
        DenseTerm("gripper_to_block",
                  "-api.gripper_object_distance(achieved)",
                  1.0,
                  "bring the gripper to the block first",
                  calls_for=(did_not_move("block"),),
                  in_instruction=r"\bpick\b"),
        DenseTerm("block_height",
                  "np.clip(api.lift_height(achieved), 0.0, api.goal_height - api.table_height)",
                  2.0,
                  "reward raising the block off the table, up to the goal height",
                  calls_for=(did_not_move("block"), never_rose("block")),
                  in_instruction=r"\b(raise|lift)\b"),
        DenseTerm("block_to_goal",
                  "-api.distance(api.object_position(achieved), api.goal_position(goal))",
                  1.0,
                  "dense progress of the block toward the goal",
                  calls_for=(ended_off("block", "goal marker"),)),
    ),
    policy_action=lambda obs: pick_place_demo(obs).tolist(),
    next_waypoint=next_waypoint,
)


TASK = register_task(
    TaskSpec(
        name="pick_place",
        summary="Fetch picks up the block and raises it to a goal 0.2 m above the table",
        instruction="Pick the block and raise it above the table.",
        env_id=ENV_ID,
        episode_steps=EPISODE_STEPS,
        success_threshold=SUCCESS_M,
        subgoal_space=SubgoalSpace(indices=(0, 1, 2, 3, 4, 5), low=OBJECT_SUBGOAL_LOW,
                                   high=OBJECT_SUBGOAL_HIGH, tolerance=OBJECT_TOLERANCE),
        paper_subgoal_space=SubgoalSpace(indices=(0, 1, 2), low=(1.05, 0.40, REST_HEIGHT_M),
                                         high=(1.55, 1.10, 0.90)),
        reward_api=PickPlaceRewardAPI,
        demo_policy=pick_place_demo,
        sample_reward_inputs=sample_reward_inputs,
        standin=STANDIN,
        palette=PICK_PLACE,
        camera="free camera 1.25 m from the table centre, azimuth 150 deg, elevation -30 deg",
        tags=("manipulation", "fetch"),
        robot=OBJECT_ROBOT,
        holding=holds_block,
        finger_actions=(3,),
    )
)
