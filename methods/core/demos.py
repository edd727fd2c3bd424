"""Scripted demonstrations as the learners use them (Nair et al. 2018, "Overcoming
exploration in reinforcement learning with demonstrations"), shared by the flat and the
two-level learner so that every method given demonstrations uses them the same way.

A demonstration is one episode of the task's scripted ``demo_policy`` from a seed of the run
context's demonstration stream (never an evaluation seed). It can serve three purposes, each
a field of the ``demos`` config part:

- a behaviour-cloning loss on the acting agent's actor, optionally Q-filtered (kept only
  where the critic rates the demonstrated action above the actor's);
- transitions in the critic's batch, with hindsight relabelling like any replayed episode;
- start states: a share of training episodes starts from a state along a demonstration
  (``env.reset(options={"state": ...})`` restores its simulator state and goal);
- for a two-level learner, the same at the high level, the subgoal of each window being the
  state the demonstration reached at its end (``high_level``).

The paper's setting is one demonstration feeding a cloning loss alone (a quarter of a batch,
no relabelling, not in the critic's batch, no Q-filter, no resets).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Annotated, Any, NamedTuple, TypeVar

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.ranges import Range, check_ranges
from envs.base import EVAL_SEED_BASE, TaskSpec
from methods.core.buffers import EpisodeBuffer, GoalBatch, HighBatch, play_episode
from methods.core.sac import DemoTerm


@dataclass(frozen=True)
class DemoConfig:
    """The ``demos`` part of a learning method's config: how many scripted demonstrations it
    is given and what it does with them (none by default)."""

    episodes: Annotated[int, Range(ge=0)] = 0
    """Scripted demonstrations (paper: 1 on pick_place and kitchen, 0 elsewhere)."""
    batch_share: Annotated[float, Range(ge=0, le=1)] = 0.25
    """Demonstration transitions per gradient step, as a share of ``agent.batch_size``
    (paper: a quarter of a batch for the cloning loss)."""
    bc_weight: Annotated[float, Range(ge=0)] = 1.0
    """Weight of the behaviour-cloning loss on those transitions (paper: 1)."""
    q_filter: bool = False
    """Clone a demonstrated action only where the critic rates it above the actor's own
    (Nair et al. 2018; paper: false)."""
    in_critic: bool = False
    """Whether the demonstration transitions also join the critic's batch and the actor's
    Q term (paper: false, the cloning loss alone)."""
    relabel: bool = False
    """Whether they are relabelled with hindsight goals like replayed episodes, at
    ``agent.future_p`` (the high level's at ``two_level.high_future_p``; paper: false)."""
    high_level: bool = False
    """Two-level learners: the demonstrations also teach the high level, as windows whose
    subgoal is the state the demonstration reached at the window's end, used as the low
    level uses its transitions (paper: false, the low level alone)."""
    reset_p: Annotated[float, Range(ge=0, le=1)] = 0.0
    """Share of training episodes that start from a state along a demonstration (paper: 0)."""
    reset_within: Annotated[int, Range(ge=0)] = 0
    """Latest demonstration step such a start is drawn from (uniformly from 0); 0: any
    step of the demonstration."""
    noise: Annotated[float, Range(ge=0)] = 0.0
    """Std of Gaussian noise on the actions a demonstration executes, while its cloning label
    stays the scripted action (DART, Laskey et al. 2017): the demonstrations then show the
    way back from the drift a cloned policy makes. The critic's rows keep the executed
    actions (paper: 0, clean demonstrations)."""

    def __post_init__(self) -> None:
        check_ranges(self)


class Demonstration(NamedTuple):
    """One played scripted episode."""

    obs: np.ndarray
    """Observations, (T+1, obs_dim)."""
    achieved: np.ndarray
    """Achieved goals, (T+1, goal_dim)."""
    goal: np.ndarray
    """The desired goal at each step, (T, goal_dim)."""
    action: np.ndarray
    """Executed actions, (T, act_dim)."""
    label: np.ndarray
    """The scripted actions, the cloning labels (T, act_dim): ``action`` without ``noise``."""
    states: list[dict[str, np.ndarray]]
    """The env's saved state before each step, (T,) (``save_state``); empty when unused."""
    success: bool
    terminated: bool
    """Whether the episode ended by termination (not by the time limit)."""


def demo_seeds(ctx: RunContext, episodes: int) -> list[int]:
    """Returns the seeds of a run's demonstrations: the context's demonstration stream,
    skipping any that is an evaluation seed (so no demonstration shows an evaluated start)."""
    seeds: list[int] = []
    i = 0
    while len(seeds) < episodes:
        seed = ctx.demo_seed(i)
        if not EVAL_SEED_BASE <= seed < 2 * EVAL_SEED_BASE:
            seeds.append(seed)
        i += 1
    return seeds


def play_demonstration(env: Any, task: TaskSpec, seed: int, keep_states: bool,
                       noise: float = 0.0) -> Demonstration:
    """Plays the task's scripted demo from ``env.reset(seed=seed)``, saving the simulator
    state before every step when ``keep_states``; with ``noise``, each executed action is the
    scripted one plus Gaussian noise of that std (drawn from ``seed``), clipped to [-1, 1]."""
    states: list[dict[str, np.ndarray]] = []
    labels: list[np.ndarray] = []
    rng = np.random.default_rng(seed)

    def choose(obs: dict[str, np.ndarray]) -> np.ndarray:
        if keep_states:  # the state the demonstrated action is taken from
            states.append(env.unwrapped.save_state())
        label = np.asarray(task.demo_policy(obs), dtype=np.float32)
        labels.append(label)
        if noise <= 0:
            return label
        return np.clip(label + noise * rng.standard_normal(len(label)), -1, 1).astype(np.float32)

    ep = play_episode(env, seed, choose, lambda: None)  # not training steps
    return Demonstration(ep.obs, ep.achieved, ep.goal, ep.action, np.array(labels), states,
                         ep.success, ep.terminated)


class DemoSample(NamedTuple):
    """Demonstration transitions for one update and the cloning label of each row."""

    batch: GoalBatch
    label: np.ndarray


class Demonstrations:
    """A run's demonstrations: their replay buffer (in the learner's goal layout) and the
    start states that training episodes may reset to.

    Args:
        task: the task; cfg: the ``demos`` part; ctx: the run context (demonstration seeds).
        env: the learner's training env (played here before training starts).
        goals: a played demonstration -> (achieved, goal) in the buffer's layout: the flat
            learner keeps the env's, the low level projects onto the subgoal space and uses
            the state at each window's end as the subgoal.
    """

    def __init__(self, task: TaskSpec, cfg: DemoConfig, ctx: RunContext, env: Any,
                 goals: Callable[[Demonstration], tuple[np.ndarray, np.ndarray]]) -> None:
        self.cfg = cfg
        if cfg.reset_p > 0 and not hasattr(env.unwrapped, "save_state"):
            raise ValueError(f"task '{task.name}' cannot start an episode from a saved state "
                             "(its env has no save_state); set demos.reset_p = 0")
        self.played = [play_demonstration(env, task, seed, cfg.reset_p > 0, cfg.noise)
                       for seed in demo_seeds(ctx, cfg.episodes)]
        laid_out = [goals(demo) for demo in self.played]
        first = self.played[0]
        self.buffer = EpisodeBuffer(cfg.episodes, task.episode_steps, first.obs.shape[1],
                                    laid_out[0][0].shape[1], first.action.shape[1])
        self.labels = np.zeros_like(self.buffer.action)  # beside the buffer, slot by slot
        for slot, (demo, (achieved, goal)) in enumerate(zip(self.played, laid_out)):
            self.buffer.add_episode(demo.obs, achieved, goal, demo.action)
            self.labels[slot, :len(demo.label)] = demo.label

    @property
    def successes(self) -> int:
        """How many demonstrations ended in success."""
        return sum(d.success for d in self.played)

    def batch_size(self, batch: int) -> int:
        """Demonstration transitions per gradient step of ``batch`` replayed ones."""
        return int(round(self.cfg.batch_share * batch))

    def sample(self, batch: int, rng: np.random.Generator, future_p: float) -> DemoSample:
        """Samples demonstration transitions, relabelled at ``future_p`` if ``relabel``, with
        their cloning labels."""
        rows, ep, t = self.buffer.sample_at(self.batch_size(batch), rng,
                                            future_p if self.cfg.relabel else 0.0)
        return DemoSample(rows, self.labels[ep, t])

    def start_state(self, rng: np.random.Generator) -> dict[str, np.ndarray] | None:
        """Draws whether the next training episode starts along a demonstration, and from
        which state; None: a normal start."""
        if self.cfg.reset_p <= 0 or rng.random() >= self.cfg.reset_p:
            return None
        demo = self.played[int(rng.integers(len(self.played)))]
        last = len(demo.states) - 1
        if self.cfg.reset_within:
            last = min(last, self.cfg.reset_within)
        return demo.states[int(rng.integers(last + 1))]


Batch = TypeVar("Batch", GoalBatch, HighBatch)


def joined(replay: Batch, demo: Batch) -> Batch:
    """Returns a replayed batch with demonstration rows appended (they join the critic)."""
    return type(replay)(*(np.concatenate([a, b]) for a, b in zip(replay, demo)))


def with_demonstrations(cfg: DemoConfig, replay: Batch, demo: Batch,
                        inputs: Callable[[np.ndarray, np.ndarray], np.ndarray],
                        label: np.ndarray | None = None) -> tuple[Batch, DemoTerm]:
    """Returns one update's batch (the demonstration rows appended where ``in_critic``) and
    its cloning term on them; ``inputs`` maps (observations, goals) to normalised inputs;
    ``label``: the actions to clone (default: the rows' own)."""
    batch = joined(replay, demo) if cfg.in_critic else replay
    return batch, DemoTerm(inputs(demo.obs, demo.goal),
                           demo.action if label is None else label, cfg.bc_weight,
                           cfg.q_filter)
