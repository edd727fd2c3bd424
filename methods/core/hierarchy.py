"""Two-level goal-conditioned RL (DESIGN.md section 1, step 2), shared by hierarchical methods.

The high level proposes a subgoal every ``k`` steps in the task's subgoal space; the low level
is goal-conditioned SAC rewarded -1 until it reaches the subgoal (``SubgoalMap.reached``: every
entry within its tolerance, or the paper's ``||s'[idx] - subgoal|| <= eps``) and relabelled
with HER. Demonstrations (methods/core/demos.py) teach the low level.
High-level transitions keep what a reward needs (the achieved state after the window, the
subgoal, the goal, the window's environment return), and their reward is computed **when a
batch is sampled**, by the method's ``high_reward``: so transitions collected under reward
version m are relabelled with version m+1 as soon as it exists (step 3).

A method holds a ``TwoLevelLearner`` and joins its own mechanism to it through the named
hooks of ``TwoLevelHooks``; nothing here knows which method it serves.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import Annotated, Any, NamedTuple, cast

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.core.buffers import EpisodeBuffer, HighBatch, HighBuffer
from methods.core.demos import (
    DemoConfig,
    Demonstration,
    Demonstrations,
    with_demonstrations,
)
from methods.core.deploy import SubgoalMap, TwoLevelPolicy
from methods.core.normalizer import Normalizer
from methods.core.sac import ActorTerm, AgentConfig, SACAgent, explore
from methods.core.schedule import due_updates

# (next_achieved (N, D), subgoal (N, D), goal (N, D), env_return (N,)) -> rewards (N,)
HighReward = Callable[[np.ndarray, np.ndarray, np.ndarray, np.ndarray], np.ndarray]


@dataclass
class EpisodeLog:
    """What a method may want to know about one training episode."""

    seed: int
    steps: int
    success: bool
    actions: np.ndarray
    subgoal_gaps: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    """How far each window ended from its subgoal, in reach-test units (``SubgoalMap.gap``:
    the low level's own success is a gap of at most 1)."""
    subgoal_asks: np.ndarray = field(default_factory=lambda: np.zeros(0, np.float32))
    """How far each window started from its subgoal, in the same units (what it asked)."""
    held: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    """Whether the robot held the object at each window's start (``TaskSpec.holding``);
    empty where the task has no such test."""


@dataclass(frozen=True)
class TwoLevelConfig:
    """The ``two_level`` part of a hierarchical method's config: what the two-level learner
    adds to the ``agent`` part (which configures both of its SAC agents)."""

    k: Annotated[int, Range(ge=1)] = 10
    """Low-level steps per subgoal."""
    subgoals: str = "reachable"
    """The subgoal space: "reachable", the task's ``subgoal_space`` (states the low level
    moves by its own actions, e.g. gripper and block), or "paper", the VGRS paper's
    (``TaskSpec.paper_subgoal_space``, e.g. the block alone)."""
    subgoal_eps: Annotated[float, Range(ge=0)] = 0.0
    """0: the low level has reached its subgoal when every entry is within the space's
    tolerance for it (metres, radians); e > 0: when the Euclidean distance over all entries
    is at most e (paper: 0.05)."""
    subgoal_reach: Annotated[float, Range(ge=0, le=1)] = 0.3
    """0: a high-level action addresses the whole subgoal space; f > 0: it is an offset from
    where the window starts of at most f times each subgoal entry's range (relative subgoals
    as in HIRO, Nachum et al. 2018), so proposals stay within the low level's k steps."""
    high_random_eps: Annotated[float, Range(ge=0, le=1)] = 0.2
    """Probability of a uniformly random high-level action while training (paper: 0.2, as
    the low level's ``agent.random_eps``)."""
    high_noise_eps: Annotated[float, Range(ge=0)] = 0.05
    """Std of the Gaussian noise on high-level actions while training (paper: 0.05)."""
    hindsight_share: Annotated[float, Range(ge=0, le=1)] = 0.0
    """Share of sampled high-level windows whose action becomes the subgoal the low level
    reached (HAC's hindsight action transitions, Levy et al. 2019), so the high level learns
    what its proposals lead to; hac sets its own (``hac.hindsight_actions``; paper: 0)."""
    high_reward_bounds: bool = True
    """Clip the high-level critic's targets to the returns its batch's rewards allow
    (``SACParams.reward_bounds``). Without it the high-level critic diverged on pick_place
    (critic loss 1e10 at 20k steps and 1e15 at 120k; issue 29), its actor's pre-tanh means
    reaching 74."""
    high_future_p: Annotated[float, Range(ge=0, le=1)] = 0.8
    """Fraction of sampled high-level windows whose goal is replaced by a state achieved at
    the end of the same or a later window (hindsight goal transitions, Levy et al. 2019);
    the window's return and the program's reward are computed for that goal."""
    high_gamma: Annotated[float, Range(ge=0, lt=1)] = 0.0
    """Discount of the high level, per window; 0: the agent's ``gamma`` (paper). A window is
    ``k`` steps, so the high level's episodes are a few transitions long (5 on pick_place)
    and a discount near 1 makes its values mostly a bootstrapped constant."""
    high_update_ratio: Annotated[float, Range(ge=0)] = 0.0
    """Gradient steps of the high level per environment step; 0: as ``agent.update_ratio``
    (one high-level step per low-level step). One per high-level transition is
    update_ratio / k."""
    n_batches: Annotated[int, Range(ge=0)] = 0
    """0: the per-step ratios above; n > 0: n gradient steps at each level after every
    training episode, whatever its length (the paper's n_batches, with n_cycles 1)."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.subgoals not in ("reachable", "paper"):
            raise ValueError(f"subgoals must be 'reachable' or 'paper', got '{self.subgoals}'")
        if self.n_batches and self.high_update_ratio:
            raise ValueError("high_update_ratio applies to the per-step schedule; with "
                             f"n_batches = {self.n_batches} leave it 0")


class HighTargets(NamedTuple):
    """What one high-level update trains on, beyond the batch's observations and goals."""

    action: np.ndarray
    """High-level actions, (B, subgoal_dim)."""
    reward: np.ndarray
    """Their rewards, (B,) float32."""
    done: np.ndarray | None
    """Transitions not bootstrapped, (B,); None: all are."""


# The rewards of a sampled batch for given high-level actions, (B, subgoal_dim) -> (B,).
RewardOf = Callable[[np.ndarray], np.ndarray]


@dataclass(frozen=True)
class TwoLevelHooks:
    """Where a method's own mechanism joins the two-level learner; each hook is optional and
    the learner without any is plain two-level SAC."""

    propose: Callable[[dict[str, np.ndarray]], np.ndarray] | None = None
    """A fixed subgoal proposer replacing the high level: observation -> a point of the
    subgoal space (the learner clips it to the bounds). Called at every window's start, in
    training and deployment; the high level is then never trained."""
    test_window: Callable[[bool], bool] | None = None
    """Called at every training window's start with whether the learner is warming up;
    True makes the window a subgoal test: the low level acts without exploration, and
    whether it missed the subgoal is stored with the window (``HighBatch.missed_test``). The
    hook may draw from ``learner.rng``: it is called after the window's proposal is drawn."""
    high_targets: Callable[[HighBatch, RewardOf], HighTargets] | None = None
    """Turns a sampled high-level batch into the update's actions, rewards and terminals,
    given the function that rewards the batch for any actions. It may draw from
    ``learner.rng``. None: the stored actions, their rewards, every transition bootstrapped."""
    actor_term: ActorTerm | None = None
    """An extra loss on the high-level actor (normalised inputs, sampled actions) -> scalar
    tensor, added at every high-level update."""


def _joined(obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
    """Returns normalised [observation, goal] as float32 (copied only when not already)."""
    return np.concatenate([obs, goal], -1).astype(np.float32, copy=False)


class TwoLevelLearner:
    """A high-level and a low-level SAC agent trained together on one task.

    Args:
        task: the task.
        agent: the ``agent`` part of the method's config (both SAC agents).
        cfg: the ``two_level`` part.
        ctx: the run context (episode seeds, step counting, logging, device).
        high_reward: computes high-level rewards of a sampled batch (see ``HighReward``).
        hooks: the method's mechanisms (see ``TwoLevelHooks``).
        env: the training env (default: a new one of the task without rendering).
        demos: the ``demos`` part: the low level's demonstrations (default: none).

    Attributes:
        rng: the learner's generator (exploration and sampling, and the hooks' draws), the
            run context's stream 0; ``two_level_state`` saves it.
    """

    def __init__(self, task: TaskSpec, agent: AgentConfig, cfg: TwoLevelConfig,
                 ctx: RunContext, high_reward: HighReward, hooks: TwoLevelHooks | None = None,
                 env: Any = None, demos: DemoConfig | None = None) -> None:
        self.agent, self.cfg = agent, cfg
        self.task, self.ctx, self.high_reward = task, ctx, high_reward
        self.hooks = hooks if hooks is not None else TwoLevelHooks()
        self.rng = ctx.child_rng(0)
        self.env: Any = cast(Any, env if env is not None else task.make_env())  # a GoalEnv
        self.env_reward = self.env.unwrapped.compute_reward
        space: Any = self.env.observation_space  # a GoalEnv Dict space
        self.obs_dim = space["observation"].shape[0]
        self.goal_dim = space["desired_goal"].shape[0]
        self.act_dim = self.env.action_space.shape[0]
        self.sub = SubgoalMap(task.subgoals(cfg.subgoals), cfg.subgoal_reach, cfg.subgoal_eps)
        self.fingers = () if agent.random_fingers else task.finger_actions
        self.obs_norm, self.goal_norm = Normalizer(self.obs_dim), Normalizer(self.goal_dim)
        self.sub_norm = Normalizer(self.sub.dim)
        # The low level's rewards are -1/0, so its targets are clipped to [-1/(1-gamma), 0].
        low_clip = (-1.0 / (1.0 - agent.gamma), 0.0)
        self.low = SACAgent(self.obs_dim + self.sub.dim, self.act_dim,
                            agent.sac_params(target_clip=low_clip), ctx.device)
        high_agent = replace(agent, gamma=cfg.high_gamma) if cfg.high_gamma else agent
        self.high = SACAgent(self.obs_dim + self.goal_dim, self.sub.dim,
                             high_agent.sac_params(reward_bounds=cfg.high_reward_bounds),
                             ctx.device)
        horizon = task.episode_steps
        self.low_buffer = EpisodeBuffer(agent.buffer_episodes, horizon, self.obs_dim, self.sub.dim,
                                        self.act_dim)
        self.high_buffer = HighBuffer(agent.buffer_episodes, horizon, cfg.k, self.obs_dim,
                                      self.goal_dim, self.sub.dim)
        self.episodes, self.update_debt, self.high_update_debt = 0, 0.0, 0.0
        self._deploy: tuple[int, np.ndarray] | None = None
        self.demos: Demonstrations | None = None
        if demos is not None and demos.episodes:
            self.demos = Demonstrations(task, demos, ctx, self.env, self._demo_goals)
            self.obs_norm.update(np.concatenate([d.obs for d in self.demos.played]))
            self.sub_norm.update(np.concatenate([self.sub.project(d.achieved)
                                                 for d in self.demos.played]))
        self.high_demos: HighBuffer | None = None
        if self.demos is not None and self.demos.cfg.high_level:
            self.high_demos = HighBuffer(len(self.demos.played), horizon, cfg.k, self.obs_dim,
                                         self.goal_dim, self.sub.dim)
            for demo in self.demos.played:
                self.high_demos.add_episode(*self._demo_windows(demo))

    def low_input(self, obs: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        """Returns the low level's normalised input [observation, subgoal]."""
        return _joined(self.obs_norm(obs), self.sub_norm(subgoal))

    def high_input(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """Returns the high level's normalised input [observation, goal]."""
        return _joined(self.obs_norm(obs), self.goal_norm(goal))

    def _update_inputs(self, obs: np.ndarray, next_obs: np.ndarray, goal: np.ndarray,
                       goal_norm: Normalizer) -> tuple[np.ndarray, np.ndarray]:
        """Returns a batch's inputs before and after its transitions, the goal normalised once."""
        g = goal_norm(goal)
        return _joined(self.obs_norm(obs), g), _joined(self.obs_norm(next_obs), g)

    def rollout(self) -> EpisodeLog:
        """Plays one training episode with exploration at both levels and stores it."""
        cfg, warm = self.cfg, self.episodes < self.agent.warmup_episodes
        seed = self.ctx.episode_seed(self.episodes)
        start = self.demos.start_state(self.rng) if self.demos is not None else None
        obs, _ = self.env.reset(seed=seed, options=None if start is None else {"state": start})
        o, ag, subs, acts, info = [obs["observation"]], [obs["achieved_goal"]], [], [], {}
        high_o, high_g, high_a, missed, gaps, asks, held = [], [], [], [], [], [], []
        t, done, testing = 0, False, False
        while not done:
            if t % cfg.k == 0:
                subgoal, action = self._propose(obs, warm)
                asks.append(self.sub.gap(self.sub.project(obs["achieved_goal"]), subgoal))
                if self.task.holding is not None:
                    held.append(self.task.holding(obs))
                high_o.append(obs["observation"])
                high_g.append(obs["desired_goal"])
                high_a.append(action)
                testing = self.hooks.test_window is not None and self.hooks.test_window(warm)
            x = self.low_input(obs["observation"], subgoal)
            if testing:  # a subgoal test: the low level acts without exploration
                action = self.low.act(x, True)
            else:
                action = explore(self.low, x, self.rng, self.agent.random_eps, self.agent.noise_eps,
                                 self.act_dim, warm, self.fingers)
            obs, _, terminated, truncated, info = self.env.step(action)
            self.ctx.count_steps()
            o.append(obs["observation"])
            ag.append(obs["achieved_goal"])
            subs.append(subgoal)
            acts.append(action)
            t, done = t + 1, terminated or truncated
            if t % cfg.k == 0 or done:
                gap = self.sub.gap(self.sub.project(obs["achieved_goal"]), subgoal)
                missed.append(testing and gap > 1.0)
                gaps.append(gap)
        high_o.append(obs["observation"])
        self.high_buffer.add_episode(np.array(high_o), np.array(high_g), np.array(high_a),
                                     np.array(ag), np.array(missed))
        achieved_low = self.sub.project(np.array(ag))
        self.low_buffer.add_episode(np.array(o), achieved_low, np.array(subs), np.array(acts))
        self.obs_norm.update(np.array(o))
        self.goal_norm.update(np.array(ag))
        self.sub_norm.update(np.concatenate([achieved_low, np.array(subs)]))
        self.episodes += 1
        return EpisodeLog(seed, t, bool(info.get("is_success", False)), np.array(acts),
                          np.array(gaps, np.float32), np.array(asks, np.float32),
                          np.array(held, bool))

    def _propose(self, obs: dict[str, np.ndarray], warm: bool) -> tuple[np.ndarray, np.ndarray]:
        """Returns a training window's subgoal and high-level action (the proposer's
        subgoal, expressed as an action, when a ``propose`` hook replaces the high level)."""
        origin = self.sub.project(obs["achieved_goal"])
        if self.hooks.propose is not None:
            subgoal = np.clip(self.hooks.propose(obs), self.sub.low, self.sub.high)
            return subgoal, self.sub.to_action(subgoal, origin).astype(np.float32)
        action = explore(self.high, self.high_input(obs["observation"], obs["desired_goal"]),
                         self.rng, self.cfg.high_random_eps, self.cfg.high_noise_eps,
                         self.sub.dim, warm)
        return self.sub.from_action(action, origin), action

    def _demo_goals(self, demo: Demonstration) -> tuple[np.ndarray, np.ndarray]:
        """A demonstration in the low level's layout: its achieved states in the subgoal
        space, and as each step's subgoal the state at the end of its window (hindsight)."""
        achieved = self.sub.project(demo.achieved)
        steps = len(demo.action)
        ends = np.minimum((np.arange(steps) // self.cfg.k + 1) * self.cfg.k, steps)
        return achieved, achieved[ends]

    def _demo_windows(self, demo: Demonstration
                      ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """A demonstration as high-level windows (``HighBuffer.add_episode``'s observations,
        goals, actions and achieved states): each window's action proposes the state the
        demonstration reached at the window's end."""
        steps, k = len(demo.action), self.cfg.k
        starts = np.arange(0, steps, k)
        ends = np.minimum(starts + k, steps)
        achieved = self.sub.project(demo.achieved)
        action = self.sub.to_action(achieved[ends], achieved[starts]).astype(np.float32)
        obs = np.concatenate([demo.obs[starts], demo.obs[-1:]])
        return obs, demo.goal[starts], action, demo.achieved

    def train(self, steps: int) -> list[dict[str, float]]:
        """Takes the gradient steps that ``steps`` env steps owe each level (``n_batches``,
        ``update_ratio``, ``high_update_ratio``), a low-level step before each high-level one."""
        low_due, high_due = self._due(steps)
        if self.hooks.propose is not None:  # no high level to train
            high_due = 0
        losses = []
        for i in range(max(low_due, high_due)):
            out: dict[str, float] = {}
            if i < low_due:
                low = self._low_update()
                out["low_critic"] = low["critic_loss"]
                if "bc_kept" in low:
                    out["bc_kept"] = low["bc_kept"]
            if i < high_due:
                high, high_r = self._high_update()
                out.update(high_critic=high["critic_loss"], high_reward=float(np.mean(high_r)))
            losses.append(out)
        return losses

    def _due(self, steps: int) -> tuple[int, int]:
        """Returns the (low, high) gradient steps owed after ``steps`` env steps."""
        cfg, ready = self.cfg, self.episodes >= self.agent.warmup_episodes
        if cfg.n_batches:
            return (cfg.n_batches, cfg.n_batches) if ready else (0, 0)
        due, self.update_debt = due_updates(self.update_debt, steps, self.agent.update_ratio,
                                                ready)
        if not cfg.high_update_ratio:  # today's schedule: one high step per low step
            return due, due
        high_due, self.high_update_debt = due_updates(self.high_update_debt, steps,
                                                      cfg.high_update_ratio, ready)
        return due, high_due

    def _low_update(self) -> dict[str, float]:
        """One low-level step on a HER batch, with the demonstrations' part (cloning, and
        their transitions in the batch where ``demos.in_critic``)."""
        agent = self.agent
        b = self.low_buffer.sample(agent.batch_size, self.rng, agent.future_p)
        demo = None
        if self.demos is not None:
            d = self.demos.sample(agent.batch_size, self.rng, agent.future_p)
            b, demo = with_demonstrations(self.demos.cfg, b, d.batch, self.low_input, d.label)
        # DESIGN.md section 1: the low level is rewarded -1 until it reaches the subgoal.
        reward = self.sub.reached(b.next_achieved, b.goal).astype(np.float32) - 1.0
        x, next_x = self._update_inputs(b.obs, b.next_obs, b.goal, self.sub_norm)
        return self.low.update(x, b.action, reward, next_x, demo=demo)

    def high_rewards(self, h: HighBatch, action: np.ndarray) -> np.ndarray:
        """Returns the rewards of a sampled batch for high-level ``action``, by
        ``high_reward`` for the batch's (possibly relabelled) goals; ``env_return`` is the
        window's environment return for them."""
        origin = self.sub.project(h.start_achieved)
        b, k, d = h.window_achieved.shape
        step_r = self.env_reward(h.window_achieved.reshape(b * k, d),
                                 np.repeat(h.goal, k, axis=0), None).reshape(b, k)
        env_return = (step_r * h.window_valid).sum(-1)
        subgoal = self.sub.embed(self.sub.from_action(action, origin), h.next_achieved)
        return np.asarray(self.high_reward(h.next_achieved, subgoal, h.goal, env_return),
                          dtype=np.float32)

    def hindsight_actions(self, h: HighBatch, share: float) -> tuple[np.ndarray, np.ndarray]:
        """Hindsight action transitions (Levy et al. 2019, section 4.2): a ``share`` of the
        batch's windows take, as their action, the subgoal the low level reached, as if the
        high level had proposed it. Returns the actions and which were replaced; draws from
        ``rng`` only when ``share`` > 0."""
        if share <= 0:
            return h.action, np.zeros(len(h.action), bool)
        origin = self.sub.project(h.start_achieved)
        reached = self.sub.to_action(self.sub.project(h.next_achieved), origin)
        swap = self.rng.random(len(h.action)) < share
        return np.where(swap[:, None], reached, h.action).astype(np.float32), swap

    def _high_update(self) -> tuple[dict[str, float], np.ndarray]:
        """One high-level step on a sampled batch; returns the losses and the rewards."""
        h = self.high_buffer.sample(self.agent.batch_size, self.rng, self.cfg.high_future_p)
        demo = None
        if self.high_demos is not None and self.demos is not None:
            cfg = self.demos.cfg
            d = self.high_demos.sample(self.demos.batch_size(self.agent.batch_size), self.rng,
                                       self.cfg.high_future_p if cfg.relabel else 0.0)
            h, demo = with_demonstrations(cfg, h, d, self.high_input)
        if self.hooks.high_targets is not None:
            action, reward, done = self.hooks.high_targets(h, lambda a: self.high_rewards(h, a))
        else:  # the actions as stored (or, at hindsight_share, as reached), every one bootstrapped
            action, _ = self.hindsight_actions(h, self.cfg.hindsight_share)
            reward, done = self.high_rewards(h, action), None
        x, next_x = self._update_inputs(h.obs, h.next_obs, h.goal, self.goal_norm)
        out = self.high.update(x, action, reward, next_x, done=done, demo=demo,
                               actor_term=self.hooks.actor_term)
        return out, reward

    def learn_chunk(self, env_steps: int,
                    on_episode: Callable[[EpisodeLog], None] | None = None) -> None:
        """Plays whole episodes, training after each, until ``env_steps`` steps are taken;
        logs training success and the mean high-level reward (the densification figure's
        input) for the chunk, and the low level's own success (a flat curve is then
        diagnosed by level): the share of windows that reached their subgoal, the mean gap
        they ended at (reach-test units), the share of windows whose subgoal asked for a
        change (did not pass the reach test where the window started), and the share of
        those that got it (a subgoal that asks for nothing is reached by leaving the
        subgoal's entries alone, e.g. not touching a block); where the task says when the
        object is held, the reach shares again for windows that started holding it
        (``_held``) and not (``_free``). ``on_episode`` sees every episode before its
        gradient steps."""
        taken, successes, losses, gaps, asks, held = 0, [], [], [], [], []
        while taken < env_steps:
            episode = self.rollout()
            taken += episode.steps
            successes.append(float(episode.success))
            gaps.append(episode.subgoal_gaps)
            asks.append(episode.subgoal_asks)
            held.append(episode.held)
            if on_episode is not None:
                on_episode(episode)
            losses += self.train(episode.steps)
        self.ctx.log("train/success_rate", float(np.mean(successes)))
        gap, ask = np.concatenate(gaps), np.concatenate(asks)
        self.ctx.log("train/subgoal_gap", float(np.mean(gap)))
        self.ctx.log("train/subgoal_asked", float(np.mean(ask > 1.0)))
        self._log_reached("", gap, ask)
        if self.task.holding is not None:
            was_held = np.concatenate(held)
            self.ctx.log("train/held_share", float(np.mean(was_held)))
            self._log_reached("_held", gap[was_held], ask[was_held])
            self._log_reached("_free", gap[~was_held], ask[~was_held])
        for name in ("high_reward", "low_critic", "high_critic", "bc_kept"):
            values = [x[name] for x in losses if name in x]  # a level may have had no step
            if values:
                self.ctx.log(f"train/{name}", float(np.mean(values)))

    def _log_reached(self, suffix: str, gap: np.ndarray, ask: np.ndarray) -> None:
        """Logs the share of windows that reached their subgoal and the share of those whose
        subgoal asked for a change that got it (gaps and asks in reach-test units)."""
        if len(gap):
            self.ctx.log(f"train/subgoal_reached{suffix}", float(np.mean(gap <= 1.0)))
        if np.any(ask > 1.0):
            self.ctx.log(f"train/asked_reached{suffix}", float(np.mean(gap[ask > 1.0] <= 1.0)))

    def reset_episode(self) -> None:
        """Forgets the deployed policy's current subgoal (a new episode starts)."""
        self._deploy = None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deterministic two-level deployment: a new subgoal every k calls."""
        if self._deploy is None or self._deploy[0] % self.cfg.k == 0:
            if self.hooks.propose is not None:
                subgoal = np.clip(self.hooks.propose(obs), self.sub.low, self.sub.high)
            else:
                high_a = self.high.act(self.high_input(obs["observation"], obs["desired_goal"]),
                                       True)
                subgoal = self.sub.from_action(high_a, self.sub.project(obs["achieved_goal"]))
            self._deploy = (0, subgoal)
        t, subgoal = self._deploy
        self._deploy = (t + 1, subgoal)
        return self.low.act(self.low_input(obs["observation"], subgoal), True)

    def deployed(self) -> TwoLevelPolicy | None:
        """Returns the two-level policy as NumPy matrix products (methods/core/deploy.py);
        None when a ``propose`` hook replaces the high level (its subgoals come from
        outside the two networks)."""
        if self.hooks.propose is not None:
            return None
        norms = (self.obs_norm, self.goal_norm, self.sub_norm)
        return TwoLevelPolicy(self.high.actor, self.low.actor, norms, self.sub, self.cfg.k)

    def state_dict(self) -> dict[str, Any]:
        """Returns both agents, the buffers, the normalisers and the counters (the generator
        is saved beside it, see ``two_level_state``)."""
        state = {"low": self.low.state_dict(), "high": self.high.state_dict(),
                 "low_buffer": self.low_buffer.state_dict(),
                 "high_buffer": self.high_buffer.state_dict(),
                 "norms": [n.state_dict() for n in (self.obs_norm, self.goal_norm, self.sub_norm)],
                 "episodes": self.episodes, "update_debt": self.update_debt,
                 "high_update_debt": self.high_update_debt}
        return state

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores what ``state_dict`` returned."""
        self.low.load_state_dict(state["low"])
        self.high.load_state_dict(state["high"])
        self.low_buffer.load_state_dict(state["low_buffer"])
        self.high_buffer.load_state_dict(state["high_buffer"])
        for norm, s in zip((self.obs_norm, self.goal_norm, self.sub_norm), state["norms"]):
            norm.load_state_dict(s)
        self.episodes, self.update_debt = state["episodes"], state["update_debt"]
        # Checkpoints from before high_update_ratio existed owe the high level nothing apart.
        self.high_update_debt = state.get("high_update_debt", 0.0)


def two_level_state(learner: TwoLevelLearner) -> dict[str, Any]:
    """Returns a two-level method's checkpoint: ``learner`` (networks, optimisers, buffers,
    normalisers, counters) and ``rng`` (its generator); a method adds its own keys."""
    return {"learner": learner.state_dict(), "rng": learner.rng.bit_generator.state}


def load_two_level_state(learner: TwoLevelLearner, state: dict[str, Any]) -> None:
    """Restores what ``two_level_state`` returned."""
    learner.load_state_dict(state["learner"])
    learner.rng.bit_generator.state = state["rng"]
