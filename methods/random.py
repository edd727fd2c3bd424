"""``random``: uniform random actions, the lower bound every table can show.

Reference: none; a baseline by construction. It "trains" by playing random episodes so the
harness's schedule, logging and checkpointing are exercised like any other method's.
Deviations: none.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.base import Method, register_method


@dataclass(frozen=True)
class RandomConfig:
    """Config of the random policy."""

    action_scale: Annotated[float, Range(gt=0, le=1)] = 1.0
    """Fraction of the action box that actions are drawn from (1.0: all of it)."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("random")
class RandomPolicy(Method):
    """Uniform random actions over the action box; the lower bound."""

    Config = RandomConfig

    def __init__(self, task: TaskSpec, cfg: RandomConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.env = task.make_env()
        space = self.env.action_space
        self.low = np.asarray(space.low, dtype=np.float32) * cfg.action_scale
        self.high = np.asarray(space.high, dtype=np.float32) * cfg.action_scale
        self.train_rng = ctx.child_rng(0)
        self.act_rng = ctx.child_rng(1)  # separate stream: evaluation never shifts training
        self.episodes = 0

    def _sample(self, rng: np.random.Generator) -> np.ndarray:
        return rng.uniform(self.low, self.high).astype(np.float32)

    def learn(self, env_steps: int) -> None:
        """Plays whole random episodes until at least ``env_steps`` steps are taken."""
        taken, returns, successes = 0, [], []
        while taken < env_steps:
            self.env.reset(seed=self.ctx.episode_seed(self.episodes))
            total, done, info = 0.0, False, {}
            while not done:
                _, reward, terminated, truncated, info = self.env.step(self._sample(self.train_rng))
                total += float(reward)
                taken += 1
                self.ctx.count_steps()
                done = terminated or truncated
            self.episodes += 1
            returns.append(total)
            successes.append(float(bool(info.get("is_success", False))))
        self.ctx.log("train/episode_return", float(np.mean(returns)))
        self.ctx.log("train/success_rate", float(np.mean(successes)))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns a random action (from the evaluation stream)."""
        return self._sample(self.act_rng)

    def state_dict(self) -> dict[str, Any]:
        return {
            "episodes": self.episodes,
            "train_rng": self.train_rng.bit_generator.state,
            "act_rng": self.act_rng.bit_generator.state,
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.episodes = int(state["episodes"])
        self.train_rng.bit_generator.state = state["train_rng"]
        self.act_rng.bit_generator.state = state["act_rng"]
