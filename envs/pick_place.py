"""``pick_place``: Fetch picks up the block and raises it to a goal above the table.

Reference: the VGRS paper (IROS 2026, "Training Fast Robot Policies with Slow Foundation
Models"), pick-and-place task: Gymnasium-Robotics' FetchPickAndPlace with the goal always in
the air above the table at a fixed height.

Deviations and decisions:

- Goal: (x, y) drawn as FetchPickAndPlace draws it (within 0.15 m of the gripper's start),
  height fixed at 0.625 m (0.2 m above the block's resting height); FetchPickAndPlace puts
  half of its goals on the table and the rest at random heights.
- ``achieved_goal`` is (block xyz, gripper xyz); the paper's subgoals address the block
  position, so ``subgoal_space`` covers entries 0-2, and the gripper half lets reward
  programs measure how far the gripper is from the block. ``desired_goal`` is (goal, goal);
  success reads only the block half: the block within 5 cm of the goal (Fetch's threshold).
- 50 steps an episode (FetchPickAndPlace's limit); the scripted demo needs about 25.
- The camera is a free camera closer than Gymnasium-Robotics' default, and the green
  crosshair robot.xml draws at the mocap target is hidden.
"""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import numpy as np

from envs._fetch import (
    BLOCK_HALF_M,
    FETCH_ASSETS,
    OBJECT_ROBOT,
    TABLE_TOP_M,
    FetchObjectEnv,
    ObjectRewardAPI,
    block_pos,
    every,
    grasp_action,
    grip_pos,
    held_steps,
    hide_mocap_crosshair,
    holds_block,
    move_action,
    object_track,
)
from envs.base import DenseTerm, StandInKnowledge, SubgoalSpace, TaskSpec, register_task

ENV_ID = "rsbench/PickPlace-v0"
EPISODE_STEPS = 50
SUCCESS_M = 0.05  # FetchPickAndPlace's distance_threshold
REST_HEIGHT_M = TABLE_TOP_M + BLOCK_HALF_M  # the block's centre when it lies on the table
GOAL_HEIGHT_M = REST_HEIGHT_M + 0.20  # the goal is always 0.2 m above the resting block
GOAL_RANGE_M = 0.15  # goal (x, y) within this of the gripper's start (FetchPickAndPlace)
REACH_HEIGHT_M = 1.15  # highest grip point measured above the table (arm fully raised)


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


def episode_summary(records: list[dict[str, Any]]) -> dict[str, Any]:
    """Privileged summary of a pick_place episode: block and gripper tracks, grasp, heights."""
    track = object_track(records)
    goal = np.asarray(records[-1]["desired_goal"])[:3]
    block, grip = track["block"], track["grip"]
    reach = np.linalg.norm(block - grip, axis=1)
    held = held_steps(track)
    dist = np.linalg.norm(block - goal, axis=1)
    lift = block[:, 2] - REST_HEIGHT_M
    return {
        "steps": len(records), "goal": goal.round(3).tolist(),
        "block_start": block[0].round(3).tolist(), "block_end": block[-1].round(3).tolist(),
        "gripper_end": grip[-1].round(3).tolist(), "block_track": every(block),
        "gripper_track": every(grip), "min_gripper_block": round(float(reach.min()), 3),
        "min_gripper_block_step": int(reach.argmin()), "held_steps": int(held.sum()),
        "held_at_end": bool(held[-1]), "max_lift": round(float(lift.max()), 3),
        "final_lift": round(float(lift[-1]), 3), "final_distance": round(float(dist[-1]), 3),
        "min_distance": round(float(dist.min()), 3),
        "finger_width_end": round(float(track["width"][-1]), 3),
        "success": bool(dist[-1] < SUCCESS_M),
    }


def _offset_words(error: np.ndarray) -> str:
    """Returns the largest component of a position error in words ('0.12 m too low')."""
    axis = int(np.argmax(np.abs(error)))
    names = (("toward the robot", "away from the robot"),
             ("to the robot's right", "to the robot's left"), ("too low", "too high"))
    return f"{abs(error[axis]):.2f} m {names[axis][int(error[axis] > 0)]}"


def diagnose(summary: dict[str, Any]) -> str:
    """Stand-in critic: where and why a pick_place episode failed, in one or two sentences."""
    if summary["success"]:
        return "The block was raised to the goal; no failure to diagnose."
    if summary["min_gripper_block"] > 0.03:
        return (f"The gripper never reached the block: it came no closer than "
                f"{summary['min_gripper_block']:.2f} m (step {summary['min_gripper_block_step']})"
                f" and the block stayed on the table at {summary['block_end'][:2]}.")
    if summary["max_lift"] < 0.03:
        width = summary["finger_width_end"]
        fingers = ("closed on nothing" if width < 0.03 else "stayed open" if width > 0.06
                   else "closed around it but the arm did not rise")
        return (f"The gripper reached the block but never lifted it; its fingers {fingers}, so "
                f"the block is still on the table, {GOAL_HEIGHT_M - REST_HEIGHT_M:.2f} m below "
                "the goal height.")
    error = np.asarray(summary["block_end"]) - np.asarray(summary["goal"])
    if not summary["held_at_end"] and summary["final_lift"] < 0.02:
        return (f"The block was lifted to {summary['max_lift']:.2f} m above the table and then "
                f"dropped; it ended back on the table {summary['final_distance']:.2f} m from "
                "the goal.")
    return (f"The block was held and lifted but ended {summary['final_distance']:.2f} m from "
            f"the goal, {_offset_words(error)}.")


STANDIN = StandInKnowledge(
    sparse_expression="np.where(api.goal_distance(achieved, goal) < api.success_distance, "
                      "0.0, -1.0)",
    dense_terms=(
        DenseTerm("gripper_to_block", ("never reached", "reach"),
                  "-api.gripper_object_distance(achieved)", 1.0,
                  "bring the gripper to the block first"),
        DenseTerm("block_height", ("lift", "on the table", "dropped"),
                  "np.clip(api.lift_height(achieved), 0.0, api.goal_height - api.table_height)",
                  2.0, "reward raising the block off the table, up to the goal height"),
        DenseTerm("block_to_goal", ("from the goal",),
                  "-api.distance(api.object_position(achieved), api.goal_position(goal))", 1.0,
                  "dense progress of the block toward the goal"),
    ),
    diagnose=diagnose,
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
        subgoal_space=SubgoalSpace(indices=(0, 1, 2), low=(1.05, 0.40, REST_HEIGHT_M),
                                   high=(1.55, 1.10, 0.90)),
        reward_api=PickPlaceRewardAPI,
        demo_policy=pick_place_demo,
        sample_reward_inputs=sample_reward_inputs,
        standin=STANDIN,
        episode_summary=episode_summary,
        camera="free camera 1.25 m from the table centre, azimuth 150 deg, elevation -30 deg",
        tags=("manipulation", "fetch"),
        robot=OBJECT_ROBOT,
    )
)
