"""``vgrs``: Visually-Grounded Reward Synthesis, the suite's reference method.

Reference: "Training Fast Robot Policies with Slow Foundation Models" (VGRS), IROS 2026.
DESIGN.md section 1: (1) an LLM writes the high-level reward program R_H(achieved, subgoal,
goal) from the instruction and the task's reward API; (2) two-level SAC, the low level
goal-conditioned with HER; (3) high-level transitions are relabelled with the current
program at sampling time; (4) when the moving average eta_w of training success stagnates
below a threshold, frames of the latest failed episode go to a VLM critic, whose diagnosis
goes to the LLM, which rewrites and densifies the program (version m -> m+1), and eta_w
resets; (5) deployment uses only the two MLPs.
Deviations: frames of the failed episode are rendered by replaying it (same seed, same
actions) when the trigger fires, not recorded during training; the number of refinements
is capped (``max_versions``) so a run's model spending is bounded.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.deploy import TwoLevelPolicy
from methods.core.hierarchy import (
    TwoLevelConfig,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.reward_synthesis import FeedbackConfig, FeedbackLoop, RewardSynthesizer
from methods.core.sac import config_part


@dataclass(frozen=True)
class VGRSConfig:
    """Config of VGRS: two-level SAC, a synthesized high-level reward, refined on stagnation."""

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

    # Step 1: the synthesized program.
    max_repairs: Annotated[int, Range(ge=0)] = 2
    """Repairs asked for after a refused program before the previous version stays."""

    # Step 4, the trigger and refinement: the fields of methods/core/reward_synthesis.py's
    # FeedbackConfig.
    window: int = 20
    """Episodes in the moving average eta_w of training success."""
    slope_eps: float = 0.002
    """|slope| of eta_w (per episode) under which training counts as stagnating."""
    level: float = 0.6
    """eta_w under which a stagnation triggers a refinement."""
    max_versions: int = 5
    """Most reward versions a run may reach (version 1 included)."""
    critic_frames: int = 4
    """Frames of the failed episode shown to the critic."""

    def __post_init__(self) -> None:
        config_part(TwoLevelConfig, self)  # the shared fields' checks
        config_part(FeedbackConfig, self)
        check_ranges(self)
        if self.hindsight_actions:
            raise ValueError("hindsight_actions must be false: hindsight action transitions "
                             "are HAC's (method 'hac')")


@register_method("vgrs")
class VGRS(Method):
    """Synthesized high-level reward, refined from a VLM critic's diagnosis of failures."""

    Config = VGRSConfig
    fm_roles = ("coder", "critic")

    def __init__(self, task: TaskSpec, cfg: VGRSConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        # Step 1: the coder's program (asked for when learning starts) rewards the high level.
        self.reward = RewardSynthesizer(task, ctx, cfg.max_repairs)
        # Steps 2 and 3: two-level SAC; each sampled high-level batch is rewarded by the
        # version in force, so old windows are relabelled as soon as a new one exists.
        self.learner = TwoLevelLearner(task, cfg, ctx, self.reward)
        # Step 4: the critic diagnoses the latest failure, the coder rewrites the program.
        self.feedback = FeedbackLoop(task, ctx, cfg, self.reward)

    def learn(self, env_steps: int) -> None:
        if self.reward.program is None:
            self.reward.initial()
        self.learner.learn_chunk(env_steps, self.feedback.after_episode)
        self.ctx.log("train/reward_version", self.reward.version)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Step 5: deployment uses the two MLPs only, a new subgoal every k calls."""
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self) -> TwoLevelPolicy | None:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return {**two_level_state(self.learner), "reward": self.reward.state_dict(),
                **self.feedback.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_two_level_state(self.learner, state)
        self.reward.load_state_dict(state["reward"])
        self.feedback.load_state_dict(state)
