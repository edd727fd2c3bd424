"""Two-level goal-conditioned RL (DESIGN.md section 1, step 2), shared by hierarchical methods.

The high level proposes a subgoal every ``k`` steps in the task's subgoal space; the low level
is goal-conditioned SAC rewarded ``-1[||s'[idx] - subgoal|| > eps]`` and relabelled with HER.
High-level transitions keep what a reward needs (the achieved state after the window, the
subgoal, the goal, the window's environment return), and their reward is computed **when a
batch is sampled**, by the method's ``high_reward``: so transitions collected under reward
version m are relabelled with version m+1 as soon as it exists (step 3).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np

from envs.base import SubgoalSpace, TaskSpec
from methods.core.buffers import EpisodeBuffer
from methods.core.normalizer import Normalizer
from methods.core.sac import AgentConfig, SACAgent, SACParams, explore

# (next_achieved (N, D), subgoal (N, D), goal (N, D), env_return (N,)) -> rewards (N,)
HighReward = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass(frozen=True)
class HierParams:
    """Numbers of the two-level learner (filled from a method's config)."""

    k: int = 10
    subgoal_eps: float = 0.05
    sac: SACParams = SACParams()
    batch_size: int = 256
    future_p: float = 0.8
    random_eps: float = 0.2
    noise_eps: float = 0.05
    update_ratio: float = 1.0
    buffer_episodes: int = 5_000
    warmup_episodes: int = 2
    demo_episodes: int = 0
    bc_weight: float = 1.0
    hindsight_actions: bool = False


class SubgoalMap:
    """Maps high-level actions in [-1, 1] to subgoals and subgoals into achieved-goal vectors."""

    def __init__(self, space: SubgoalSpace) -> None:
        self.idx = np.asarray(space.indices)
        self.low, self.high = np.asarray(space.low), np.asarray(space.high)

    @property
    def dim(self) -> int:
        return len(self.idx)

    def from_action(self, action: np.ndarray) -> np.ndarray:
        return self.low + (np.asarray(action) + 1.0) * 0.5 * (self.high - self.low)

    def to_action(self, subgoal: np.ndarray) -> np.ndarray:
        scaled = 2.0 * (np.asarray(subgoal) - self.low) / (self.high - self.low) - 1.0
        return np.clip(scaled, -1.0, 1.0)

    def project(self, achieved: np.ndarray) -> np.ndarray:
        """Returns the subgoal-space entries of achieved-goal vectors."""
        return np.asarray(achieved)[..., self.idx]

    def embed(self, subgoal: np.ndarray, achieved: np.ndarray) -> np.ndarray:
        """Returns achieved-goal vectors with the subgoal's entries written in."""
        full = np.array(achieved, dtype=np.float64, copy=True)
        full[..., self.idx] = subgoal
        return full


class HighBuffer:
    """Ring buffer of high-level transitions; rewards are computed at sampling time."""

    FIELDS = ("obs", "goal", "action", "next_obs", "next_achieved", "subgoal", "env_return")

    def __init__(self, capacity: int, obs_dim: int, goal_dim: int, act_dim: int) -> None:
        dims = {"obs": obs_dim, "goal": goal_dim, "action": act_dim, "next_obs": obs_dim,
                "next_achieved": goal_dim, "subgoal": goal_dim, "env_return": 0}
        self.data = {k: np.zeros((capacity, d) if d else capacity, np.float32)
                     for k, d in dims.items()}
        self.capacity, self.size, self.next = capacity, 0, 0

    def add(self, **row: np.ndarray) -> None:
        for k in self.FIELDS:
            self.data[k][self.next] = row[k]
        self.next = (self.next + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    def sample(self, batch: int, rng: np.random.Generator) -> dict[str, np.ndarray]:
        idx = rng.integers(0, self.size, batch)
        return {k: v[idx] for k, v in self.data.items()}

    def state_dict(self) -> dict[str, Any]:
        return {"data": {k: v[: self.size].copy() for k, v in self.data.items()},
                "size": self.size, "next": self.next}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.size, self.next = int(state["size"]), int(state["next"])
        for k, v in state["data"].items():
            self.data[k][: self.size] = v


@dataclass
class EpisodeLog:
    """What a method may want to know about one training episode."""

    seed: int
    steps: int
    success: bool
    actions: np.ndarray


class TwoLevelLearner:
    """A high-level and a low-level SAC agent trained together on one task.

    Args:
        task: the task.
        p: hyperparameters.
        ctx: the run context (episode seeds, step counting, device).
        rng: the method's generator (exploration and sampling); the caller saves its state.
        high_reward: computes high-level rewards of a sampled batch (see ``HighReward``).
    """

    def __init__(self, task: TaskSpec, p: HierParams, ctx: Any, rng: np.random.Generator,
                 high_reward: HighReward) -> None:
        self.task, self.p, self.ctx, self.rng, self.high_reward = task, p, ctx, rng, high_reward
        self.env = task.make_env()
        space = self.env.observation_space
        self.obs_dim = space["observation"].shape[0]
        self.goal_dim = space["desired_goal"].shape[0]
        self.act_dim = self.env.action_space.shape[0]
        self.sub = SubgoalMap(task.subgoal_space)
        self.obs_norm, self.goal_norm = Normalizer(self.obs_dim), Normalizer(self.goal_dim)
        self.sub_norm = Normalizer(self.sub.dim)
        self.low = SACAgent(self.obs_dim + self.sub.dim, self.act_dim,
                            _clipped(p.sac), ctx.device)
        self.high = SACAgent(self.obs_dim + self.goal_dim, self.sub.dim, p.sac, ctx.device)
        horizon = task.episode_steps
        self.low_buffer = EpisodeBuffer(p.buffer_episodes, horizon, self.obs_dim, self.sub.dim,
                                        self.act_dim)
        windows = p.buffer_episodes * (-(-horizon // p.k)) * (2 if p.hindsight_actions else 1)
        self.high_buffer = HighBuffer(windows, self.obs_dim, self.goal_dim, self.sub.dim)
        self.demo_buffer: EpisodeBuffer | None = None
        self.episodes, self.update_debt = 0, 0.0
        self._deploy: tuple[int, np.ndarray] | None = None

    def _low_in(self, obs: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        return np.concatenate([self.obs_norm(obs), self.sub_norm(subgoal)], -1).astype(np.float32)

    def _high_in(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return np.concatenate([self.obs_norm(obs), self.goal_norm(goal)], -1).astype(np.float32)

    def rollout(self) -> EpisodeLog:
        """Plays one training episode with exploration at both levels and stores it."""
        p, warm = self.p, self.episodes < self.p.warmup_episodes
        seed = self.ctx.episode_seed(self.episodes)
        obs, _ = self.env.reset(seed=seed)
        o, ag, subs, acts, info = [obs["observation"]], [obs["achieved_goal"]], [], [], {}
        t, done, window_return, start = 0, False, 0.0, obs
        while not done:
            if t % p.k == 0:
                start, window_return = obs, 0.0
                high_a = explore(self.high, self._high_in(obs["observation"], obs["desired_goal"]),
                                 self.rng, p.random_eps, p.noise_eps, self.sub.dim, warm)
                subgoal = self.sub.from_action(high_a)
            action = explore(self.low, self._low_in(obs["observation"], subgoal), self.rng,
                             p.random_eps, p.noise_eps, self.act_dim, warm)
            obs, reward, terminated, truncated, info = self.env.step(action)
            self.ctx.count_steps()
            window_return += float(reward)
            o.append(obs["observation"])
            ag.append(obs["achieved_goal"])
            subs.append(subgoal)
            acts.append(action)
            t, done = t + 1, terminated or truncated
            if t % p.k == 0 or done:
                self.high_buffer.add(
                    obs=start["observation"], goal=start["desired_goal"], action=high_a,
                    next_obs=obs["observation"], next_achieved=obs["achieved_goal"],
                    subgoal=self.sub.embed(subgoal, obs["achieved_goal"]),
                    env_return=window_return)
                if p.hindsight_actions:
                    # HAC's hindsight action transition (Levy et al. 2019, section 4.2): as
                    # if the high level had proposed the state the low level reached.
                    reached = self.sub.project(obs["achieved_goal"])
                    self.high_buffer.add(
                        obs=start["observation"], goal=start["desired_goal"],
                        action=self.sub.to_action(reached), next_obs=obs["observation"],
                        next_achieved=obs["achieved_goal"],
                        subgoal=self.sub.embed(reached, obs["achieved_goal"]),
                        env_return=window_return)
        achieved_low = self.sub.project(np.array(ag))
        self.low_buffer.add_episode(np.array(o), achieved_low, np.array(subs), np.array(acts))
        self.obs_norm.update(np.array(o))
        self.goal_norm.update(np.array(ag))
        self.sub_norm.update(np.concatenate([achieved_low, np.array(subs)]))
        self.episodes += 1
        return EpisodeLog(seed, t, bool(info.get("is_success", False)), np.array(acts))

    def add_demonstrations(self, episodes: int) -> None:
        """Plays the task's scripted demo; its steps, with hindsight subgoals (the achieved
        state at the end of each window), become behaviour-cloning data for the low level."""
        self.demo_buffer = EpisodeBuffer(episodes, self.task.episode_steps, self.obs_dim,
                                         self.sub.dim, self.act_dim)
        for i in range(episodes):
            obs, _ = self.env.reset(seed=self.ctx.episode_seed(-1 - i))
            o, ag, acts, done = [obs["observation"]], [obs["achieved_goal"]], [], False
            while not done:
                action = np.asarray(self.task.demo_policy(obs), dtype=np.float32)
                obs, _, terminated, truncated, _ = self.env.step(action)
                o.append(obs["observation"])
                ag.append(obs["achieved_goal"])
                acts.append(action)
                done = terminated or truncated
            achieved = self.sub.project(np.array(ag))
            ends = np.minimum((np.arange(len(acts)) // self.p.k + 1) * self.p.k, len(acts))
            self.demo_buffer.add_episode(np.array(o), achieved, achieved[ends], np.array(acts))
            self.obs_norm.update(np.array(o))
            self.sub_norm.update(achieved)

    def train(self, steps: int) -> list[dict[str, float]]:
        """Takes ``update_ratio`` gradient steps per environment step at each level."""
        p = self.p
        self.update_debt += steps * p.update_ratio
        losses = []
        while self.update_debt >= 1.0 and self.episodes >= p.warmup_episodes:
            self.update_debt -= 1.0
            b = self.low_buffer.sample(p.batch_size, self.rng, p.future_p)
            bc = None
            if self.demo_buffer is not None:
                d = self.demo_buffer.sample(p.batch_size // 4, self.rng, 0.0)
                bc = (self._low_in(d.obs, d.goal), d.action)
            # DESIGN.md section 1: the low level is rewarded -1[||s' - g|| > eps].
            reached = np.linalg.norm(b.next_achieved - b.goal, axis=-1) <= p.subgoal_eps
            reward = reached.astype(np.float32) - 1.0
            low = self.low.update(self._low_in(b.obs, b.goal), b.action, reward,
                                  self._low_in(b.next_obs, b.goal), bc=bc, bc_weight=p.bc_weight)
            h = self.high_buffer.sample(p.batch_size, self.rng)
            high_r = self.high_reward(h["next_achieved"], h["subgoal"], h["goal"], h["env_return"])
            high = self.high.update(self._high_in(h["obs"], h["goal"]), h["action"], high_r,
                                    self._high_in(h["next_obs"], h["goal"]))
            losses.append({"low_critic": low["critic_loss"], "high_critic": high["critic_loss"],
                           "high_reward": float(np.mean(high_r))})
        return losses

    def learn_chunk(self, env_steps: int,
                    on_episode: Callable[[EpisodeLog], None] | None = None) -> None:
        """Plays whole episodes, training after each, until ``env_steps`` steps are taken;
        logs training success and the mean high-level reward (the densification figure's
        input) for the chunk. ``on_episode`` sees every episode (VGRS's trigger)."""
        taken, successes, losses = 0, [], []
        while taken < env_steps:
            episode = self.rollout()
            taken += episode.steps
            successes.append(float(episode.success))
            if on_episode is not None:
                on_episode(episode)
            losses += self.train(episode.steps)
        self.ctx.log("train/success_rate", float(np.mean(successes)))
        for name in ("high_reward", "low_critic", "high_critic") if losses else ():
            self.ctx.log(f"train/{name}", float(np.mean([x[name] for x in losses])))

    def reset_episode(self) -> None:
        """Forgets the deployed policy's current subgoal (a new episode starts)."""
        self._deploy = None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deterministic two-level deployment: a new subgoal every k calls."""
        if self._deploy is None or self._deploy[0] % self.p.k == 0:
            high_a = self.high.act(self._high_in(obs["observation"], obs["desired_goal"]), True)
            self._deploy = (0, self.sub.from_action(high_a))
        t, subgoal = self._deploy
        self._deploy = (t + 1, subgoal)
        return self.low.act(self._low_in(obs["observation"], subgoal), True)

    def state_dict(self) -> dict[str, Any]:
        state = {"low": self.low.state_dict(), "high": self.high.state_dict(),
                 "low_buffer": self.low_buffer.state_dict(),
                 "high_buffer": self.high_buffer.state_dict(),
                 "norms": [n.state_dict() for n in (self.obs_norm, self.goal_norm, self.sub_norm)],
                 "episodes": self.episodes, "update_debt": self.update_debt}
        if self.demo_buffer is not None:
            state["demo_buffer"] = self.demo_buffer.state_dict()
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.low.load_state_dict(state["low"])
        self.high.load_state_dict(state["high"])
        self.low_buffer.load_state_dict(state["low_buffer"])
        self.high_buffer.load_state_dict(state["high_buffer"])
        for norm, s in zip((self.obs_norm, self.goal_norm, self.sub_norm), state["norms"]):
            norm.load_state_dict(s)
        if "demo_buffer" in state and self.demo_buffer is not None:
            self.demo_buffer.load_state_dict(state["demo_buffer"])
        self.episodes, self.update_debt = state["episodes"], state["update_debt"]


def _clipped(params: SACParams) -> SACParams:
    """The low level's SAC: -1/0 rewards, so targets are clipped to [-1/(1-gamma), 0]."""
    from dataclasses import replace

    return replace(params, target_clip=(-1.0 / (1.0 - params.gamma), 0.0))


@dataclass(frozen=True)
class HierConfig(AgentConfig):
    """Config fields every two-level method shares (a method's Config may add its own).

    The SAC fields (networks, batch, exploration, replay) apply to both levels.
    """

    k: int = 10
    """Low-level steps per subgoal."""
    subgoal_eps: float = 0.05
    """Distance under which the low level has reached its subgoal (reward 0, else -1)."""
    demo_episodes: int = 0
    """Scripted demonstrations for the low level's imitation loss (paper: 1 on pick_place
    and kitchen)."""
    bc_weight: float = 1.0
    """Weight of the behaviour-cloning term when demonstrations are used."""
    hindsight_actions: bool = False
    """Also store each high-level transition with the subgoal the low level actually
    reached as its action (HAC's hindsight action transitions); off in the paper's setup."""

    def __post_init__(self) -> None:
        super().__post_init__()
        if self.k < 1:
            raise ValueError(f"k must be >= 1, got {self.k}")

    def params(self) -> HierParams:
        """Returns the learner's numbers."""
        return HierParams(self.k, self.subgoal_eps, self.sac_params(), self.batch_size,
                          self.future_p, self.random_eps, self.noise_eps, self.update_ratio,
                          self.buffer_episodes, self.warmup_episodes, self.demo_episodes,
                          self.bc_weight, self.hindsight_actions)
