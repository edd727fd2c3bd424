"""``sac``: flat SAC with hindsight experience replay on the sparse task reward.

Reference: Haarnoja et al., "Soft Actor-Critic Algorithms and Applications", 2018, with HER
(Andrychowicz et al., "Hindsight Experience Replay", NeurIPS 2017, "future" strategy). The
sanity baseline of the suite: one goal-conditioned policy, no hierarchy, no reward synthesis.
Deviations: exploration mixes SAC's own sampling with the HER baselines' random_eps and
noise_eps (as the VGRS paper's table lists them); gradient steps are taken after each episode
(``update_ratio`` per environment step) rather than after every step, which gives the same
update count with fewer switches between acting and learning.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmark.floor.context import RunContext
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.deploy import FlatPolicy
from methods.core.flat import FlatGoalLearner
from methods.core.sac import AgentConfig, config_part


@dataclass(frozen=True)
class SACConfig:
    """Config of flat SAC+HER."""

    # SAC+HER: the fields of methods/core/sac.py's AgentConfig (a test checks that every
    # copy agrees with them).
    hidden: int = 256
    """Units per hidden layer (paper: 512)."""
    layers: int = 3
    """Hidden layers of actors and critics (paper: 3)."""
    activation: str = "relu"
    """Hidden activation: relu, tanh or elu (paper: tanh)."""
    lr: float = 1e-3
    """Adam learning rate (paper: 1e-3)."""
    batch_size: int = 256
    """Transitions per gradient step (paper: 1024)."""
    gamma: float = 0.98
    """Discount factor."""
    tau: float = 0.05
    """Polyak rate of the target critics."""
    alpha: float = 0.05
    """Entropy temperature (initial value when learned; paper: 0.05 fixed)."""
    future_p: float = 0.8
    """HER: fraction of sampled transitions relabelled with a future achieved goal (k=4)."""
    random_eps: float = 0.2
    """Probability of a uniformly random action while training (paper: 0.2)."""
    noise_eps: float = 0.05
    """Std of Gaussian noise added to policy actions while training (paper: 0.05)."""
    update_ratio: float = 1.0
    """Gradient steps per environment step."""
    buffer_episodes: int = 5_000
    """Replay capacity in episodes."""
    warmup_episodes: int = 2
    """Episodes of random actions before learning starts."""

    learn_alpha: bool = False
    """Learn the temperature toward entropy -|A|."""

    def __post_init__(self) -> None:
        config_part(AgentConfig, self)  # the shared fields' checks


@register_method("sac")
class SAC(Method):
    """Flat SAC+HER on the sparse task reward; the sanity baseline."""

    Config = SACConfig

    def __init__(self, task: TaskSpec, cfg: SACConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        # -1/0 rewards: returns lie in [-1/(1-gamma), 0], so targets are clipped there.
        self.learner = FlatGoalLearner(task, cfg, ctx, None, (-1.0 / (1.0 - cfg.gamma), 0.0),
                                       cfg.learn_alpha)

    def learn(self, env_steps: int) -> None:
        """Plays whole episodes, updating after each, until ``env_steps`` steps are taken."""
        self.learner.learn_chunk(env_steps)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deterministic policy's action (tanh of the Gaussian mean)."""
        return self.learner.act(obs)

    def deployed(self) -> FlatPolicy:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return self.learner.state_dict()

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.learner.load_state_dict(state)
