"""Episode replay buffers with hindsight relabelling for goal-conditioned levels, and the
high level's buffer of windows (``HighBuffer``), whose rewards are computed at sampling time.

Whole episodes are stored in preallocated arrays, so sampling a batch and relabelling it
with "future" goals (Andrychowicz et al. 2017, section 3.3) are a few vectorised indexing
operations instead of a Python loop per transition.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, NamedTuple

import numpy as np


class GoalBatch(NamedTuple):
    """A batch of goal-conditioned transitions (rewards are computed by the caller)."""

    obs: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    next_achieved: np.ndarray
    goal: np.ndarray
    relabelled: np.ndarray


class PlayedEpisode(NamedTuple):
    """One goal-conditioned episode as ``EpisodeBuffer.add_episode`` takes it."""

    obs: np.ndarray
    """Observations, (T+1, obs_dim)."""
    achieved: np.ndarray
    """Achieved goals, (T+1, goal_dim)."""
    goal: np.ndarray
    """The desired goal at each step, (T, goal_dim)."""
    action: np.ndarray
    """Actions, (T, act_dim)."""
    success: bool
    """``info["is_success"]`` at the last step."""
    terminated: bool
    """Whether the episode ended by termination (not by the time limit)."""


def play_episode(env: Any, seed: int, choose: Callable[[dict[str, np.ndarray]], np.ndarray],
                 on_step: Callable[[], None], options: dict[str, Any] | None = None
                 ) -> PlayedEpisode:
    """Plays one episode of a GoalEnv from ``env.reset(seed=seed, options=options)``, acting
    with ``choose(obs)`` and calling ``on_step()`` after every step (the harness's step
    count)."""
    obs, _ = env.reset(seed=seed, options=options)
    o, ag, g, a = [obs["observation"]], [obs["achieved_goal"]], [], []
    done, terminated, info = False, False, {}
    while not done:
        action = choose(obs)
        g.append(obs["desired_goal"])
        obs, _, terminated, truncated, info = env.step(action)
        o.append(obs["observation"])
        ag.append(obs["achieved_goal"])
        a.append(action)
        on_step()
        done = terminated or truncated
    return PlayedEpisode(np.array(o), np.array(ag), np.array(g), np.array(a),
                         bool(info.get("is_success", False)), bool(terminated))


class EpisodeBuffer:
    """A ring buffer of episodes of at most ``horizon`` steps.

    Args:
        episodes: capacity, in episodes.
        horizon: maximum steps per episode.
        obs_dim, goal_dim, act_dim: sizes of observation, goal and action vectors.
    """

    def __init__(self, episodes: int, horizon: int, obs_dim: int, goal_dim: int,
                 act_dim: int) -> None:
        self.capacity, self.horizon = episodes, horizon
        self.obs = np.zeros((episodes, horizon + 1, obs_dim), np.float32)
        self.achieved = np.zeros((episodes, horizon + 1, goal_dim), np.float32)
        self.goal = np.zeros((episodes, horizon, goal_dim), np.float32)
        self.action = np.zeros((episodes, horizon, act_dim), np.float32)
        self.length = np.zeros(episodes, np.int64)
        self.next_slot = 0
        self.size = 0

    def add_episode(self, obs: np.ndarray, achieved: np.ndarray, goal: np.ndarray,
                    action: np.ndarray) -> None:
        """Stores one episode: obs and achieved of length T+1, goal and action of length T."""
        steps = len(action)
        if not 0 < steps <= self.horizon:
            raise ValueError(f"episode of {steps} steps does not fit horizon {self.horizon}")
        i = self.next_slot
        self.obs[i, : steps + 1] = obs
        self.achieved[i, : steps + 1] = achieved
        self.goal[i, :steps] = goal
        self.action[i, :steps] = action
        self.length[i] = steps
        self.next_slot = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    @property
    def transitions(self) -> int:
        """Returns the number of stored transitions."""
        return int(self.length[: self.size].sum())

    def sample(self, batch: int, rng: np.random.Generator, future_p: float) -> GoalBatch:
        """Samples transitions; a ``future_p`` fraction gets a goal achieved later on."""
        return self.sample_at(batch, rng, future_p)[0]

    def sample_at(self, batch: int, rng: np.random.Generator, future_p: float
                  ) -> tuple[GoalBatch, np.ndarray, np.ndarray]:
        """``sample``, with each row's (episode slot, step) for arrays kept beside the buffer."""
        ep = rng.integers(0, self.size, batch)
        length = self.length[ep]
        t = (rng.random(batch) * length).astype(np.int64)
        goal = self.goal[ep, t].copy()
        relabel = rng.random(batch) < future_p
        # A future index in (t, length]: the achieved state after some later step.
        future = t + 1 + (rng.random(batch) * (length - t)).astype(np.int64)
        goal[relabel] = self.achieved[ep[relabel], future[relabel]]
        return GoalBatch(self.obs[ep, t], self.action[ep, t], self.obs[ep, t + 1],
                         self.achieved[ep, t + 1], goal, relabel), ep, t

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {"obs": self.obs[:n].copy(), "achieved": self.achieved[:n].copy(),
                "goal": self.goal[:n].copy(), "action": self.action[:n].copy(),
                "length": self.length[:n].copy(), "next_slot": self.next_slot, "size": n}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        for name in ("obs", "achieved", "goal", "action", "length"):
            getattr(self, name)[:n] = state[name]
        self.size, self.next_slot = n, int(state["next_slot"])


class HighBatch(NamedTuple):
    """A batch of high-level transitions; rewards are computed by the caller."""

    obs: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    next_achieved: np.ndarray
    start_achieved: np.ndarray
    """Achieved goal when the window starts (the origin of relative subgoals)."""
    window_achieved: np.ndarray
    """Achieved goals after each step of the window, (B, k, goal_dim)."""
    window_valid: np.ndarray
    """Which of those steps exist (the last window of an episode may be shorter), (B, k)."""
    missed_test: np.ndarray
    """Whether the window was a subgoal test whose subgoal was not reached, (B,); tests are
    chosen by a method's ``TwoLevelHooks.test_window``."""


class HighBuffer:
    """Episodes of high-level windows. Nothing reward-like is stored: the window's return
    and the program's reward are computed for each sampled goal, so a relabelled goal or a
    new reward version applies to every stored window (DESIGN.md section 1, step 3).

    Args:
        episodes: capacity in episodes.
        horizon: most steps an episode has; k: steps per window.
        obs_dim, goal_dim, act_dim: sizes of observations, goals and high-level actions.
    """

    def __init__(self, episodes: int, horizon: int, k: int, obs_dim: int, goal_dim: int,
                 act_dim: int) -> None:
        windows = -(-horizon // k)
        self.capacity, self.k = episodes, k
        self.obs = np.zeros((episodes, windows + 1, obs_dim), np.float32)
        self.goal = np.zeros((episodes, windows, goal_dim), np.float32)
        self.action = np.zeros((episodes, windows, act_dim), np.float32)
        self.achieved = np.zeros((episodes, horizon + 1, goal_dim), np.float32)
        self.length = np.zeros(episodes, np.int64)
        self.missed_test = np.zeros((episodes, windows), bool)
        self.size, self.next_slot = 0, 0

    def add_episode(self, obs: np.ndarray, goal: np.ndarray, action: np.ndarray,
                    achieved: np.ndarray, missed_test: np.ndarray | None = None) -> None:
        """Stores an episode: obs at each window start plus the last (W+1), each window's
        goal and action (W), the achieved goal at every step (T+1), and which windows were
        subgoal tests that missed their subgoal (W; none when not given)."""
        i, w, steps = self.next_slot, len(action), len(achieved) - 1
        if w != -(-steps // self.k) or len(obs) != w + 1:
            raise ValueError(f"{steps} steps make {-(-steps // self.k)} windows of {self.k}; "
                             f"got {w} actions and {len(obs)} observations")
        self.obs[i, : w + 1], self.goal[i, :w], self.action[i, :w] = obs, goal, action
        self.achieved[i, : steps + 1] = achieved
        self.length[i] = steps
        self.missed_test[i] = False
        if missed_test is not None:
            self.missed_test[i, :w] = missed_test
        self.next_slot = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator, future_p: float) -> HighBatch:
        """Samples windows; a ``future_p`` fraction gets, as its goal, the state achieved at
        the end of the same or a later window (hindsight goal transitions)."""
        ep = rng.integers(0, self.size, batch)
        length = self.length[ep]
        windows = -(-length // self.k)
        w = (rng.random(batch) * windows).astype(np.int64)
        end = np.minimum((w + 1) * self.k, length)
        goal = self.goal[ep, w].copy()
        relabel = rng.random(batch) < future_p
        later = w + (rng.random(batch) * (windows - w)).astype(np.int64)
        later_end = np.minimum((later + 1) * self.k, length)
        goal[relabel] = self.achieved[ep[relabel], later_end[relabel]]
        steps = w[:, None] * self.k + 1 + np.arange(self.k)
        valid = steps <= length[:, None]
        window = self.achieved[ep[:, None], np.minimum(steps, length[:, None])]
        return HighBatch(self.obs[ep, w], goal, self.action[ep, w], self.obs[ep, w + 1],
                         self.achieved[ep, end], self.achieved[ep, w * self.k], window, valid,
                         self.missed_test[ep, w])

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {"obs": self.obs[:n].copy(), "goal": self.goal[:n].copy(),
                "action": self.action[:n].copy(), "achieved": self.achieved[:n].copy(),
                "length": self.length[:n].copy(), "missed_test": self.missed_test[:n].copy(),
                "size": n, "next_slot": self.next_slot}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        for name in ("obs", "goal", "action", "achieved", "length"):
            getattr(self, name)[:n] = state[name]
        # Checkpoints written before subgoal testing existed have no flags: none missed.
        self.missed_test[:n] = state.get("missed_test", False)
        self.size, self.next_slot = n, int(state["next_slot"])
