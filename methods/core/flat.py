"""Single-level goal-conditioned SAC with HER, shared by the flat methods.

Whole episodes go into an EpisodeBuffer; a sampled batch is relabelled with future goals
(HER) and rewarded **at sampling time** by the method's reward (the task's sparse reward,
or a synthesized program), so a relabelled goal always gets the reward it deserves.
Gradient steps are taken after each episode, ``update_ratio`` per environment step.
Demonstrations (methods/core/demos.py) are used as by the two-level learner's low level.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import Any, cast

import numpy as np

from benchmark.floor.context import RunContext
from envs.base import TaskSpec
from methods.core.buffers import EpisodeBuffer, play_episode
from methods.core.demos import DemoConfig, Demonstrations, with_demonstrations
from methods.core.deploy import FlatPolicy
from methods.core.normalizer import Normalizer
from methods.core.sac import AgentConfig, SACAgent, explore
from methods.core.schedule import due_updates

# (next_achieved (N, D), goal (N, D)) -> rewards (N,)
FlatReward = Callable[[np.ndarray, np.ndarray], np.ndarray]


class FlatGoalLearner:
    """One goal-conditioned SAC agent, its replay, normalisers and generator.

    Args:
        task: the task.
        cfg: the ``agent`` part of the method's config.
        ctx: the run context (episode seeds, step counting, logging, device).
        reward: rewards of a sampled batch; None: the task's own sparse reward.
        target_clip: bounds of the critic's targets (None: unclipped).
        learn_alpha: learn the temperature toward entropy -|A|.
        demos: the ``demos`` part (default: none).
    """

    def __init__(self, task: TaskSpec, cfg: AgentConfig, ctx: RunContext,
                 reward: FlatReward | None = None,
                 target_clip: tuple[float, float] | None = None,
                 learn_alpha: bool = False, demos: DemoConfig | None = None) -> None:
        self.cfg = part = cfg
        self.ctx = ctx
        self.env: Any = cast(Any, task.make_env())  # a GoalEnv: compute_reward via unwrapped
        env_reward = self.env.unwrapped.compute_reward
        self.reward = reward or (lambda achieved, goal: env_reward(achieved, goal, None))
        space: Any = self.env.observation_space  # a GoalEnv Dict space
        obs_dim, goal_dim = space["observation"].shape[0], space["desired_goal"].shape[0]
        self.act_dim = self.env.action_space.shape[0]
        self.obs_norm, self.goal_norm = Normalizer(obs_dim), Normalizer(goal_dim)
        self.buffer = EpisodeBuffer(part.buffer_episodes, task.episode_steps, obs_dim,
                                    goal_dim, self.act_dim)
        self.agent = SACAgent(obs_dim + goal_dim, self.act_dim,
                              part.sac_params(learn_alpha, target_clip), ctx.device)
        self.rng = ctx.child_rng(0)
        self.episodes, self.update_debt = 0, 0.0
        self.fingers = () if cfg.random_fingers else task.finger_actions
        self.demos: Demonstrations | None = None
        if demos is not None and demos.episodes:
            self.demos = Demonstrations(task, demos, ctx, self.env,
                                        lambda demo: (demo.achieved, demo.goal))
            self.obs_norm.update(np.concatenate([d.obs for d in self.demos.played]))
            self.goal_norm.update(np.concatenate([np.concatenate([d.goal, d.achieved])
                                                  for d in self.demos.played]))

    def _input(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return np.concatenate([self.obs_norm(obs), self.goal_norm(goal)], -1).astype(np.float32)

    def _explore(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        x = self._input(obs["observation"], obs["desired_goal"])
        return explore(self.agent, x, self.rng, self.cfg.random_eps, self.cfg.noise_eps,
                       self.act_dim, self.episodes < self.cfg.warmup_episodes, self.fingers)

    def rollout(self) -> tuple[int, float]:
        """Plays one exploring episode and stores it; returns (steps, success)."""
        start = self.demos.start_state(self.rng) if self.demos is not None else None
        ep = play_episode(self.env, self.ctx.episode_seed(self.episodes), self._explore,
                          self.ctx.count_steps, None if start is None else {"state": start})
        self.buffer.add_episode(ep.obs, ep.achieved, ep.goal, ep.action)
        self.obs_norm.update(ep.obs)
        self.goal_norm.update(np.concatenate([ep.goal, ep.achieved]))
        self.episodes += 1
        return len(ep.action), float(ep.success)

    def train(self, steps: int) -> list[dict[str, float]]:
        """Takes ``update_ratio`` gradient steps per environment step, once warmed up."""
        cfg = self.cfg
        due, self.update_debt = due_updates(self.update_debt, steps, cfg.update_ratio,
                                            self.episodes >= cfg.warmup_episodes)
        losses = []
        for _ in range(due):
            b = self.buffer.sample(cfg.batch_size, self.rng, cfg.future_p)
            demo = None
            if self.demos is not None:
                d = self.demos.sample(cfg.batch_size, self.rng, cfg.future_p)
                b, demo = with_demonstrations(self.demos.cfg, b, d.batch, self._input, d.label)
            reward = np.asarray(self.reward(b.next_achieved, b.goal), dtype=np.float32)
            out = self.agent.update(self._input(b.obs, b.goal), b.action, reward,
                                    self._input(b.next_obs, b.goal), demo=demo)
            losses.append({**out, "reward_mean": float(reward.mean())})
        return losses

    def learn_chunk(self, env_steps: int,
                    names: Sequence[str] = ("critic_loss", "actor_loss")) -> None:
        """Plays whole episodes, updating after each, until ``env_steps`` steps are taken;
        logs training success and the means of ``names`` over the chunk's updates (and the
        share of demonstrated actions the Q-filter kept, where it filters)."""
        taken, successes, losses = 0, [], []
        while taken < env_steps:
            steps, success = self.rollout()
            taken += steps
            successes.append(success)
            losses += self.train(steps)
        self.ctx.log("train/success_rate", float(np.mean(successes)))
        for name in (*names, "bc_kept") if losses else ():
            values = [x[name] for x in losses if name in x]  # bc_kept: Q-filtered demos only
            if values:
                self.ctx.log(f"train/{name}", float(np.mean(values)))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deterministic policy's action (tanh of the Gaussian mean)."""
        return self.agent.act(self._input(obs["observation"], obs["desired_goal"]), True)

    def deployed(self) -> FlatPolicy:
        """Returns the policy as NumPy matrix products (methods/core/deploy.py)."""
        return FlatPolicy(self.agent.actor, self.obs_norm, self.goal_norm)

    def state_dict(self) -> dict[str, Any]:
        """Returns the agent, replay, normalisers, generator and counters."""
        return {"agent": self.agent.state_dict(), "buffer": self.buffer.state_dict(),
                "obs_norm": self.obs_norm.state_dict(), "goal_norm": self.goal_norm.state_dict(),
                "rng": self.rng.bit_generator.state, "episodes": self.episodes,
                "update_debt": self.update_debt}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores what ``state_dict`` returned."""
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict(state["buffer"])
        self.obs_norm.load_state_dict(state["obs_norm"])
        self.goal_norm.load_state_dict(state["goal_norm"])
        self.rng.bit_generator.state = state["rng"]
        self.episodes, self.update_debt = state["episodes"], state["update_debt"]
