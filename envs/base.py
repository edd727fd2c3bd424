"""The task contract (DESIGN.md section 4, "Task"): a TaskSpec per task, found by name."""

from __future__ import annotations

import hashlib
from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Any

import gymnasium as gym
import numpy as np

from benchmark.floor.fm.request import Frame, canonical_json
from benchmark.floor.fm.standins import STANDIN_TASKS, DenseTerm, StandInKnowledge
from benchmark.floor.fm.vision import Palette
from benchmark.floor.registry import Registry
from benchmark.floor.reward_code.signature import RewardSignature

TASKS: Registry[TaskSpec] = Registry("task")

__all__ = ["TASKS", "DenseTerm", "HandState", "RewardSignature", "RobotControl",
           "StandInKnowledge", "SubgoalSpace", "TaskSpec", "get_task", "register_task"]

# Eval episode seeds are fixed per task and far from any training seed, so every method is
# evaluated on the same start states (DESIGN.md section 5).
EVAL_SEED_BASE = 1_000_000


@dataclass(frozen=True)
class SubgoalSpace:
    """Which entries of the achieved state a subgoal addresses, and their bounds."""

    indices: tuple[int, ...]
    """Indices into ``achieved_goal`` that a subgoal sets."""
    low: tuple[float, ...]
    """Lower bound of each addressed entry (metres or radians)."""
    high: tuple[float, ...]
    """Upper bound of each addressed entry."""
    tolerance: tuple[float, ...] = ()
    """How close (in each entry's units) an achieved entry must come to the subgoal's for the
    low level to have reached it: ``|s'[i] - g[i]| <= tolerance[i]`` for every entry (the
    reach test, ``SubgoalMap.reached``); empty: 0.05 for every entry."""
    units: tuple[str, ...] = ()
    """Each entry's unit ("m", "rad"), for prompts and docs; empty: metres."""

    def __post_init__(self) -> None:
        n = len(self.indices)
        for name in ("low", "high", "tolerance", "units"):
            size = len(getattr(self, name))
            if size != n and not (size == 0 and name in ("tolerance", "units")):
                raise ValueError(f"SubgoalSpace.{name} has {size} entries for {n} indices")
        if any(t <= 0 for t in self.tolerance):
            raise ValueError(f"SubgoalSpace.tolerance must be positive, got {self.tolerance}")

    @property
    def tolerances(self) -> tuple[float, ...]:
        """The reach tolerance of every entry (``tolerance``, or 0.05 each)."""
        return self.tolerance or (DEFAULT_TOLERANCE,) * len(self.indices)


DEFAULT_TOLERANCE = 0.05
"""The reach tolerance of a subgoal entry whose space states none (metres)."""


@dataclass(frozen=True)
class HandState:
    """A robot hand as closed-loop controllers see it in one observation."""

    position: np.ndarray
    """Hand position (m): (x, y, z), or (x, y) where the hand moves in the plane."""
    fingers: float
    """Finger opening (the robot's units: metres, or a normalised 0-1); nan if none."""
    rotation: np.ndarray | None = None
    """Hand orientation (3x3, columns: the hand's axes in the world frame) where the robot
    commands one, else None."""


@dataclass(frozen=True)
class RobotControl:
    """How closed-loop controllers (parameterised action primitives) read and drive a hand.

    A controller plans a target (a hand position, an orientation where the robot has one, a
    finger state) and asks ``command`` for one action toward it every env step, reading the
    hand again with ``read`` after each.
    """

    act_dim: int
    """Size of the env's action vector that ``command`` fills."""
    read: Callable[[dict[str, np.ndarray]], HandState]
    """Observation dict -> the hand's state."""
    command: Callable[[dict[str, np.ndarray], HandState, np.ndarray, np.ndarray | None, bool],
                      np.ndarray]
    """(observation, its ``read``, target position (m), target orientation (3x3) or None,
    fingers closed) -> one action (float32, in [-1, 1]) toward the target."""
    primitives: tuple[tuple[str, tuple[float, ...]], ...]
    """The primitives the hand supports, each with the largest magnitude (m or rad) of each of
    its arguments: ``move_delta`` (one displacement per axis of ``HandState.position``),
    ``lift`` / ``drop`` (a height), ``angled_forward`` (a distance, a yaw), ``rotate`` (a
    wrist turn; needs ``rotation_error``), ``grasp`` / ``open`` (none; need
    ``finger_settle``)."""
    finger_settle: float = 0.0
    """Change of ``HandState.fingers`` per step under which the fingers count as settled
    (``grasp`` / ``open`` stop); 0 for a hand without fingers."""
    rotation_error: Callable[[np.ndarray, np.ndarray], float] | None = None
    """(orientation, target orientation) -> the angle (rad) between them, where the hand's
    orientation is commanded; else None."""


@dataclass(frozen=True)
class TaskSpec:
    """Everything a method and the harness need to know about one task."""

    name: str
    """Short name used on the command line (``reach``, ``maze``, ...)."""
    summary: str
    """One line for ``rsbench list``."""
    instruction: str
    """Language instruction handed to reward coders."""
    env_id: str
    """Registered Gymnasium id (``rsbench/Reach-v0``); dynamics changes bump the version."""
    episode_steps: int
    """Steps per episode (the env's time limit)."""
    success_threshold: float
    """Distance (m) under which ``achieved_goal`` counts as reaching ``desired_goal``."""
    subgoal_space: SubgoalSpace
    """The space the high level of a hierarchical method proposes subgoals in: states the
    low level can reach by its own actions within a window (``two_level.subgoals =
    "reachable"``, the default)."""
    reward_api: Callable[[], Any]
    """Builds the object handed to synthesized reward code."""
    demo_policy: Callable[[dict[str, np.ndarray]], np.ndarray]
    """Scripted demonstration policy: observation dict -> action."""
    sample_reward_inputs: Callable[[int, np.random.Generator], dict[str, np.ndarray]] | None = None
    """Draws N realistic inputs for reward programs (keys: ``reward_signature.array_args``);
    the sandbox probes programs on them when no recorded states are at hand."""
    reward_signature: RewardSignature = field(default_factory=RewardSignature)
    """The function synthesized high-level reward programs define."""
    standin: StandInKnowledge | None = None
    """Knowledge of the offline stand-in models for this task."""
    palette: Palette | None = None
    """What the task's frames look like (``envs/scenes.py``): the colours the critic prompt
    states (``$scene``) and the only scene knowledge of the critic stand-in; None where none
    was measured (the critic stand-in then recognises nothing)."""
    camera: str = "external"
    """Camera name (or description) used for frames."""
    tags: tuple[str, ...] = field(default_factory=tuple)
    """Free-form tags ("sanity", "long-horizon", ...)."""
    robot: RobotControl | None = None
    """How closed-loop primitive controllers read and drive the task's robot; None where the
    task has none (methods that act through primitives then refuse the task)."""
    paper_subgoal_space: SubgoalSpace | None = None
    """The VGRS paper's subgoal space where it differs from ``subgoal_space``
    (``two_level.subgoals = "paper"``); None: the same."""
    holding: Callable[[dict[str, np.ndarray]], bool] | None = None
    """Observation -> whether the robot holds the object; the two-level learner splits its
    low-level diagnostics by it at each window's start. None where nothing is held."""
    finger_actions: tuple[int, ...] = ()
    """Entries of the action vector that drive the fingers (exploration can leave them to
    the policy, ``agent.random_fingers``)."""

    def subgoals(self, name: str) -> SubgoalSpace:
        """Returns the subgoal space ``name``: "reachable" (``subgoal_space``) or "paper"."""
        if name == "reachable":
            return self.subgoal_space
        if name == "paper":
            return self.paper_subgoal_space or self.subgoal_space
        raise ValueError(f"unknown subgoal space '{name}' for task '{self.name}': "
                         "choose 'reachable' or 'paper'")

    def make_env(self, render_mode: str | None = None, size: int = 0) -> gym.Env:
        """Creates the task's env with its time limit (frames of ``size`` pixels, if given)."""
        kwargs = {"width": size, "height": size} if size else {}
        return gym.make(self.env_id, max_episode_steps=self.episode_steps, render_mode=render_mode,
                        **kwargs)

    def eval_seeds(self, episodes: int) -> list[int]:
        """Returns the fixed env seeds of the first ``episodes`` evaluation episodes."""
        return [EVAL_SEED_BASE + i for i in range(episodes)]


def register_task(spec: TaskSpec) -> TaskSpec:
    """Registers a task spec under its name and returns it."""
    TASKS.add(spec.name, spec)
    STANDIN_TASKS.add(spec.name, spec)
    return spec


def get_task(name: str) -> TaskSpec:
    """Returns the registered task ``name`` (importing the task package first)."""
    import envs  # noqa: F401  (importing the package registers every task)

    return TASKS.get(name)


FRAME_SOURCE_VERSION = 1
"""Part of every frame's source key: raise it when a task's scene changes how it looks, so
that frames of the new look are new requests to a model."""


def frame_source(task: TaskSpec, size: int, **inputs: Any) -> str:
    """Returns the key of a frame: the SHA-256 of what rendered it (the task, its scene and
    camera, the frame size, and ``inputs``: the simulator inputs that led to the state, such
    as the episode's seed and actions), which no rendering difference between CPUs changes."""
    digest = hashlib.sha256(canonical_json({
        "version": FRAME_SOURCE_VERSION, "task": task.name, "env": task.env_id,
        "camera": task.camera, "palette": repr(task.palette), "size": size}).encode())
    for name in sorted(inputs):
        value = np.ascontiguousarray(inputs[name])
        digest.update(f"{name}:{value.dtype.str}:{value.shape}:".encode())
        digest.update(value.tobytes())
    return digest.hexdigest()


@dataclass
class EpisodeRecord:
    """One played episode: per-step observations and info, and frames if rendered."""

    records: list[dict[str, Any]]
    frames: list[np.ndarray]
    success: bool
    frame_sources: list[str] = field(default_factory=list)
    """Each frame's ``frame_source`` (the seed and the actions up to it)."""

    def keyed_frames(self) -> list[Frame]:
        """The frames as requests key them: by what rendered them, not by their pixels."""
        return [Frame(pixels, source) for pixels, source in zip(self.frames, self.frame_sources)]


def render_frame(env: gym.Env) -> np.ndarray:
    """``env.render()`` as an array, with the env's own GL context made current first.

    Freeing any off-screen context (another env's ``close``, or the collector finalising a
    renderer) calls ``eglReleaseThread``, which leaves no context current in the thread; an env
    rendered after that reads back an all-black frame, since Gymnasium makes a renderer's
    context current only when it holds several viewers. An env exposes its MuJoCo renderer as
    ``mujoco_renderer`` (the wrappers of other suites' envs pass theirs on).
    """
    viewer = getattr(getattr(env.unwrapped, "mujoco_renderer", None), "viewer", None)
    if viewer is not None:
        viewer.make_context_current()
    return np.asarray(env.render())


def record_episode(task: TaskSpec,
                   policy: Callable[[dict[str, np.ndarray]], np.ndarray] | None,
                   seed: int, n_frames: int = 0, size: int = 256) -> EpisodeRecord:
    """Plays one episode, keeping every step's observation and info and ``n_frames`` frames.

    Args:
        task: the task.
        policy: observation dict -> action; None plays uniform random actions seeded by ``seed``.
        seed: the env seed of the episode.
        n_frames: evenly spaced frames to render off-screen (``MUJOCO_GL=egl`` without a screen).
        size: frame width and height in pixels.
    """
    env = task.make_env(render_mode="rgb_array" if n_frames else None,
                        size=size if n_frames else 0)
    keep = set(np.linspace(0, task.episode_steps - 1, n_frames).round().astype(int).tolist())
    records, frames, sources, info = [], [], [], {}
    actions: list[np.ndarray] = []
    if policy is None:
        rng = np.random.default_rng(seed)
        space = env.action_space
        policy = lambda obs: rng.uniform(space.low, space.high).astype(space.dtype)  # noqa: E731
    try:
        obs, info = env.reset(seed=seed)
        for step in range(task.episode_steps):
            if step in keep:
                frames.append(render_frame(env))
                sources.append(frame_source(task, size, seed=np.int64(seed), step=np.int64(step),
                                            actions=np.asarray(actions, dtype=np.float64)))
            action = policy(obs)
            actions.append(np.asarray(action, dtype=np.float64))
            obs, _, terminated, truncated, info = env.step(action)
            record = {k: np.asarray(v).tolist() for k, v in obs.items()}
            record["info"] = {k: np.asarray(v).tolist() for k, v in info.items()
                              if isinstance(v, (bool, int, float, np.ndarray, np.generic))}
            records.append(record)
            if terminated or truncated:
                break
    finally:
        env.close()
    return EpisodeRecord(records, frames, bool(info.get("is_success", False)), sources)
