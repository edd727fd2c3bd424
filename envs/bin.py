"""``bin``: Fetch picks up the block and places it inside an open bin on the table.

Reference: the VGRS paper (IROS 2026, "Training Fast Robot Policies with Slow Foundation
Models"), bin task: place the block in a bin on the table.

Deviations and decisions:

- Scene: FetchPickAndPlace's with a bin (12x12 cm inside, 1 cm walls, rim 6 cm above the
  table; ``envs/assets/fetch_bin.xml``). The bin moves each episode, drawn uniformly in
  x 1.20-1.45 m, y 0.58-0.92 m, clear of the gripper grasping the block (which is drawn as
  FetchPickAndPlace draws it).
- Success (every step, and the episode's at its last step): the block rests in the bin, its
  centre within the inner footprint and within 1.5 cm of resting on the bin floor (so below
  the rim). The paper places the block "at the centre of the bin"; any place inside counts.
- ``achieved_goal`` is (block xyz, gripper xyz), as in ``pick_place``; ``desired_goal`` is
  (target, target) with target the block's centre resting at the middle of the bin floor, so
  it carries the episode's bin position to reward programs.
- 60 steps an episode; the scripted demo (grasp, lift over the rim, carry, lower, release,
  retreat) finishes in about 35 and the block has settled well before the end.
- ``save_state()`` adds the bin position (``bin_xy``, a model body position, not qpos) to the
  Fetch object state, so ``reset(options={"state": saved})`` moves the bin back too.
"""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np

from benchmark.floor.fm.observations import did_not_move, ended_off, never_rose
from envs._fetch import (
    ASSET_DIR,
    BLOCK_HALF_M,
    OBJECT_ROBOT,
    TABLE_TOP_M,
    FetchObjectEnv,
    ObjectRewardAPI,
    block_pos,
    grasp_action,
    grip_pos,
    hide_mocap_crosshair,
    holds_block,
    initialize_from_model,
    load_template,
    move_action,
)
from envs.base import DenseTerm, StandInKnowledge, SubgoalSpace, TaskSpec, register_task
from envs.scenes import BIN

ENV_ID = "rsbench/Bin-v0"
EPISODE_STEPS = 60
BIN_INNER_HALF_M = 0.06  # half the inside width of the bin
BIN_FLOOR_Z_M = TABLE_TOP_M + 0.01  # top of the bin floor
BIN_RIM_Z_M = TABLE_TOP_M + 0.06  # top of the bin walls
BIN_REST_Z_M = BIN_FLOOR_Z_M + BLOCK_HALF_M  # block centre resting on the bin floor
REST_TOLERANCE_M = 0.015  # block centre this close to resting on the floor counts as resting
BIN_LOW, BIN_HIGH = np.array([1.20, 0.58]), np.array([1.45, 0.92])  # bin centre region, m
# Least block-to-bin-centre offset at the start, along x or along y: the bin's outer half
# (7 cm) plus what reaches past the grip point while grasping (palm 4 cm along x; open
# fingers 6.4 cm along y), plus 1 cm, so grasping the block never lands on a bin wall.
BIN_CLEARANCE_M = np.array([0.12, 0.15])
CARRY_Z_M = BIN_RIM_Z_M + 0.06  # block centre height while carried toward the bin
RELEASE_Z_M = BIN_RIM_Z_M + 0.035  # block centre height where the demo lets go


class FetchBinEnv(FetchObjectEnv):
    """FetchPickAndPlace with a bin whose position is drawn every episode."""

    def __init__(self, **kwargs: Any) -> None:
        self.bin_xy = np.array([1.30, 0.75])
        super().__init__(model_path=str(ASSET_DIR / "fetch_bin.xml"), **kwargs)

    def _initialize_simulation(self) -> None:
        model = load_template("fetch_bin.xml")
        hide_mocap_crosshair(model)
        self._bin_body = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_BODY, "bin0")
        initialize_from_model(self, model)

    def _reset_sim(self) -> bool:
        super()._reset_sim()  # restores the start state and draws the block as Fetch does
        block = self._utils.get_joint_qpos(self.model, self.data, "object0:joint")[:2]
        self.bin_xy = self._draw_bin(block)
        self.model.body_pos[self._bin_body, :2] = self.bin_xy  # a static body: moved in model
        mujoco.mj_forward(self.model, self.data)
        return True

    def _draw_bin(self, block_xy: np.ndarray) -> np.ndarray:
        """Draws a bin centre in the region, clear of the gripper grasping the block."""
        for _ in range(100):
            xy = self.np_random.uniform(BIN_LOW, BIN_HIGH)
            if np.any(np.abs(xy - block_xy) >= BIN_CLEARANCE_M):
                return xy
        corners = np.array([[x, y] for x in (BIN_LOW[0], BIN_HIGH[0])
                            for y in (BIN_LOW[1], BIN_HIGH[1])])
        return corners[np.argmax(np.linalg.norm(corners - block_xy, axis=1))]

    def save_state(self) -> dict[str, np.ndarray]:
        """Returns the Fetch object state and the bin's centre (x, y) (m)."""
        return {**super().save_state(), "bin_xy": self.bin_xy.copy()}

    def _state_shapes(self) -> dict[str, tuple[int, ...]]:
        return {**super()._state_shapes(), "bin_xy": (2,)}

    def _load_state(self, state: Mapping[str, np.ndarray]) -> None:
        self.bin_xy = np.array(state["bin_xy"], dtype=np.float64)
        self.model.body_pos[self._bin_body, :2] = self.bin_xy  # before the base's mj_forward
        super()._load_state(state)

    def _sample_goal(self) -> np.ndarray:
        target = np.array([self.bin_xy[0], self.bin_xy[1], BIN_REST_Z_M])
        return np.concatenate([target, target])

    def _block_success(self, achieved: np.ndarray, desired: np.ndarray) -> np.ndarray:
        return in_bin(np.asarray(achieved)[..., :3], np.asarray(desired)[..., :3]).astype(
            np.float32)


def in_bin(block: np.ndarray, target: np.ndarray) -> np.ndarray:
    """The success rule: block centres inside the inner footprint, resting on the floor."""
    inside = np.all(np.abs(block[..., :2] - target[..., :2]) < BIN_INNER_HALF_M, axis=-1)
    return inside & (block[..., 2] < BIN_REST_Z_M + REST_TOLERANCE_M)


if ENV_ID not in gym.registry:
    gym.register(id=ENV_ID, entry_point="envs.bin:FetchBinEnv", max_episode_steps=EPISODE_STEPS)


class BinRewardAPI(ObjectRewardAPI):
    """Reward API of ``bin``: achieved rows are (block xyz, gripper xyz); goal rows repeat the
    target twice: the block's centre resting at the middle of the bin floor."""

    table_height = TABLE_TOP_M + BLOCK_HALF_M
    bin_inner_half_size = BIN_INNER_HALF_M
    bin_rim_height = BIN_RIM_Z_M
    bin_floor_height = BIN_FLOOR_Z_M

    @staticmethod
    def bin_position(goal: np.ndarray) -> np.ndarray:
        """Returns the bin target (bin centre, block resting height) (m), (N, 3), from goals."""
        return np.asarray(goal)[..., 0:3]

    @staticmethod
    def bin_distance_xy(achieved: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Returns the horizontal distance (m) from the block to the bin centre, shape (N,)."""
        return np.linalg.norm(np.asarray(achieved)[..., 0:2] - np.asarray(goal)[..., 0:2],
                              axis=-1)

    @staticmethod
    def height_above_rim(achieved: np.ndarray) -> np.ndarray:
        """Returns the block centre's height (m) above the bin rim (negative below), (N,)."""
        return np.asarray(achieved)[..., 2] - BIN_RIM_Z_M

    @staticmethod
    def inside_bin(achieved: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Returns True where the block rests inside the bin (the success rule), (N,)."""
        return in_bin(np.asarray(achieved)[..., 0:3], np.asarray(goal)[..., 0:3])


def sample_reward_inputs(n: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
    """Draws N rows: bins anywhere in their region; blocks on the table, held in the air, or
    resting in the bin (a tenth), the gripper over the table."""
    bins = np.column_stack([rng.uniform(BIN_LOW, BIN_HIGH, size=(n, 2)),
                            np.full(n, BIN_REST_Z_M)])
    centre = np.array([1.34, 0.75])
    block = np.column_stack([rng.uniform(centre - 0.15, centre + 0.15, size=(n, 2)),
                             np.full(n, TABLE_TOP_M + BLOCK_HALF_M)])
    grip = np.column_stack([rng.uniform(centre - 0.2, centre + 0.2, size=(n, 2)),
                            rng.uniform(TABLE_TOP_M + BLOCK_HALF_M, 0.8, size=n)])
    kind = rng.random(n)
    held, inside = kind < 0.45, kind > 0.9
    block[held] = grip[held]
    block[inside, :2] = bins[inside, :2] + rng.uniform(-0.03, 0.03, (int(inside.sum()), 2))
    block[inside, 2] = BIN_REST_Z_M
    sub = np.column_stack([rng.uniform(centre - 0.2, centre + 0.2, size=(n, 2)),
                           rng.uniform(BIN_REST_Z_M, 0.8, size=n)])
    return {"achieved": np.hstack([block, grip]), "subgoal": np.hstack([sub, sub]),
            "goal": np.hstack([bins, bins])}


def bin_demo(obs: dict[str, np.ndarray]) -> np.ndarray:
    """Scripted demonstration: grasp, lift over the rim, carry over the bin, lower, release,
    retreat. Stateless: it reads the phase from the observation."""
    grip, block = grip_pos(obs), block_pos(obs)
    bin_xy = np.asarray(obs["desired_goal"], dtype=float)[:2]
    over_bin = np.all(np.abs(block[:2] - bin_xy) < BIN_INNER_HALF_M)
    if over_bin and not holds_block(obs):  # released (or resting): open and back away up
        return move_action(np.array([grip[0], grip[1], CARRY_Z_M + 0.05]), grip, 1.0)
    action = grasp_action(obs)
    if action is not None:
        return action
    offset = block - grip  # aim the block, not the grip point
    if np.linalg.norm(block[:2] - bin_xy) > 0.01:
        # Climb to carry height before travelling, so the block clears the bin's walls.
        xy = bin_xy if block[2] > BIN_RIM_Z_M + 0.03 else block[:2]
        return move_action(np.array([xy[0], xy[1], CARRY_Z_M]) - offset, grip, -1.0)
    if block[2] > RELEASE_Z_M + 0.005:  # over the centre: lower to just above the rim
        return move_action(np.array([bin_xy[0], bin_xy[1], RELEASE_Z_M]) - offset, grip, -1.0)
    return move_action(grip, grip, 1.0)  # let go


def next_waypoint(obs: dict[str, Any]) -> list[float]:
    """Planner stand-in: a block subgoal above the block until held, above the bin while
    carried, then the bin target."""
    bin_target = np.asarray(obs["desired_goal"], dtype=float)[:3]
    block = block_pos(obs)
    if not holds_block(obs):
        if np.all(np.abs(block[:2] - bin_target[:2]) < BIN_INNER_HALF_M):
            return bin_target.tolist()
        return (block + np.array([0.0, 0.0, 0.10])).tolist()
    if np.linalg.norm(block[:2] - bin_target[:2]) > 0.01:
        return [bin_target[0], bin_target[1], CARRY_Z_M]
    return bin_target.tolist()


STANDIN = StandInKnowledge(
    sparse_expression="np.where(api.inside_bin(achieved, goal), 0.0, -1.0)",
    dense_terms=(
        DenseTerm("gripper_to_block",
                  "-api.gripper_object_distance(achieved)",
                  1.0,
                  "bring the gripper to the block first",
                  calls_for=(did_not_move("block"),),
                  in_instruction=r"\bpick\b"),
        DenseTerm("above_rim",
                  "np.where(api.bin_distance_xy(achieved, goal) > api.bin_inner_half_size, "
                  "np.minimum(api.height_above_rim(achieved), 0.0), 0.0)",
                  2.0,
                  "outside the bin, penalise being lower than the rim, so the block is lifted "
                  "over the walls",
                  calls_for=(did_not_move("block"), never_rose("block"))),
        DenseTerm("block_to_bin",
                  "-api.bin_distance_xy(achieved, goal)",
                  1.0,
                  "dense progress of the block toward the bin centre",
                  calls_for=(ended_off("block", "bin"),),
                  in_instruction=r"\b(inside|into|in) the bin\b"),
    ),
    policy_action=lambda obs: bin_demo(obs).tolist(),
    next_waypoint=next_waypoint,
)


TASK = register_task(
    TaskSpec(
        name="bin",
        summary="Fetch picks up the block and places it inside a bin that moves every episode",
        instruction="Pick the block and place it inside the bin.",
        env_id=ENV_ID,
        episode_steps=EPISODE_STEPS,
        # A block centre resting within this of the target is inside the footprint.
        success_threshold=BIN_INNER_HALF_M - BLOCK_HALF_M,
        # As pick_place: the block and the gripper, each entry within 2.5 cm.
        subgoal_space=SubgoalSpace(
            indices=(0, 1, 2, 3, 4, 5), low=(1.05, 0.40, BIN_FLOOR_Z_M) * 2,
            high=(1.55, 1.10, 0.90) * 2, tolerance=(BLOCK_HALF_M,) * 6),
        paper_subgoal_space=SubgoalSpace(indices=(0, 1, 2), low=(1.05, 0.40, BIN_FLOOR_Z_M),
                                         high=(1.55, 1.10, 0.90)),
        reward_api=BinRewardAPI,
        demo_policy=bin_demo,
        sample_reward_inputs=sample_reward_inputs,
        standin=STANDIN,
        palette=BIN,
        camera="free camera 1.25 m from the table centre, azimuth 150 deg, elevation -30 deg",
        tags=("manipulation", "fetch"),
        robot=OBJECT_ROBOT,
        holding=holds_block,
        finger_actions=(3,),
    )
)
