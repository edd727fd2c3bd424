"""``hier``: two-level SAC whose high level is rewarded with the environment's own reward.

Reference: the HIER baseline of the VGRS paper (IROS 2026), a two-level goal-conditioned
hierarchy in the style of Levy et al. (HAC, 2019) and Nachum et al. (HIRO, 2018) without
their corrections: the high level proposes a subgoal every ``k`` steps and is rewarded with
the sum of environment rewards over those steps; the low level is goal-conditioned SAC+HER.
Deviations: none beyond the shared learner's (methods/core/hierarchy.py).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import numpy as np

from benchmark.floor.context import RunContext
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.deploy import TwoLevelPolicy
from methods.core.hierarchy import (
    TwoLevelConfig,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.sac import config_part


@dataclass(frozen=True)
class HierConfig:
    """Config of HIER: the two-level learner with nothing added."""

    # SAC, at both levels: the fields of methods/core/sac.py's AgentConfig (a test checks
    # that every copy agrees with them).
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

    # The two-level learner: the fields of methods/core/hierarchy.py's TwoLevelConfig.
    k: int = 10
    """Low-level steps per subgoal."""
    subgoal_eps: float = 0.05
    """Distance under which the low level has reached its subgoal (reward 0, else -1)."""
    subgoal_reach: float = 0.3
    """0: a high-level action addresses the whole subgoal space; f > 0: it is an offset from
    where the window starts of at most f times each subgoal entry's range (relative subgoals
    as in HIRO, Nachum et al. 2018), so proposals stay within the low level's k steps."""
    demo_episodes: int = 0
    """Scripted demonstrations for the low level's imitation loss (paper: 1 on pick_place
    and kitchen)."""
    bc_weight: float = 1.0
    """Weight of the behaviour-cloning term when demonstrations are used."""
    high_future_p: float = 0.8
    """Fraction of sampled high-level windows whose goal is replaced by a state achieved at
    the end of the same or a later window (hindsight goal transitions, Levy et al. 2019);
    the window's return and the program's reward are computed for that goal."""
    high_update_ratio: float = 0.0
    """Gradient steps of the high level per environment step; 0: as ``update_ratio`` (one
    high-level step per low-level step, the schedule before issue 17). One per high-level
    transition is update_ratio / k."""
    n_batches: int = 0
    """0: the per-step ratios above; n > 0: n gradient steps at each level after every
    training episode, whatever its length (the paper's n_batches, with n_cycles 1)."""
    hindsight_actions: bool = False
    """Must stay false: hindsight action transitions are HAC's (methods/hac.py); the field
    is kept so that this method's run ids stay as they were."""

    def __post_init__(self) -> None:
        config_part(TwoLevelConfig, self)  # the shared fields' checks
        if self.hindsight_actions:
            raise ValueError("hindsight_actions must be false: hindsight action transitions "
                             "are HAC's (method 'hac')")


@register_method("hier")
class Hier(Method):
    """Two-level SAC; high-level reward = sum of environment rewards over k steps."""

    Config = HierConfig

    def __init__(self, task: TaskSpec, cfg: HierConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.learner = TwoLevelLearner(task, cfg, ctx, self.high_reward)

    @staticmethod
    def high_reward(next_achieved: np.ndarray, subgoal: np.ndarray, goal: np.ndarray,
                    env_return: np.ndarray) -> np.ndarray:
        """The window's summed environment reward (for the sampled, possibly relabelled,
        goal)."""
        return env_return

    def learn(self, env_steps: int) -> None:
        self.learner.learn_chunk(env_steps)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deployment: the two MLPs only, a new subgoal every k calls."""
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self) -> TwoLevelPolicy | None:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return two_level_state(self.learner)

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_two_level_state(self.learner, state)
