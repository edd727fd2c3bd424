"""``dac``: Discriminator-Actor-Critic, off-policy adversarial imitation of one demonstration.

Reference: Kostrikov, Agrawal, Dwibedi, Levine and Tompson, "Discriminator-Actor-Critic:
Addressing Sample Inefficiency and Reward Bias in Adversarial Imitation Learning", ICLR 2019.
Its mechanisms, as built here:

- absorbing-state wrapper (section 4.2): every stored state gets one indicator entry (0 for
  real states). An episode that ends by termination gets one transition from its last state
  into the absorbing state (zeros, indicator 1) and one absorbing self-loop; an episode cut by
  the time limit is stored as it is and bootstrapped (``AbsorbingBuffer.add_episode``). All
  transitions, absorbing ones included, are bootstrapped: the value of the absorbing state is
  learned through the discriminator's reward, which removes the survival/termination bias;
- a discriminator D(state with indicator, goal, action) with gradient penalty (section 4.1;
  methods/core/discriminator.py): the demonstration's transitions are positive, the policy's
  replay negative;
- the reward log D - log(1 - D) (D's logit) of each sampled policy batch is computed by the
  current discriminator at every update, never stored (section 4.3);
- off-policy learning: the actor-critic learns from its whole replay buffer, the
  discriminator trains on replay against expert batches.

Deviations: SAC is the learner (the suite's), not TD3, with the suite's exploration
(random_eps, noise_eps, random_fingers) instead of TD3's Gaussian noise; one demonstration by
default (the scripted ``task.demo_policy`` from the first seed of the demonstration stream that
is not an evaluation seed, methods/core/demos.py), all of its transitions used (no
subsampling of expert trajectories, which the paper applies to many demonstrations); goals
differ between episodes, so ``desired_goal`` is an input of the actor, the critics and the
discriminator (the paper's tasks have one goal); no HER (the reward is the discriminator's).
Decisions the paper leaves open: absorbing transitions take the zero action; the absorbing
state keeps its episode's goal (one absorbing state per goal of the goal-conditioned MDP); its
observation part is zero after normalisation (the running normaliser never sees it, and the
indicator entry is not normalised); demonstration states update the normalisers and their
steps are not counted as environment steps (they are given data, as in the two-level
methods' demonstrations); replay sampling is uniform over transitions, so the two extra
transitions of a terminated episode are not over-weighted; the discriminator has the agent's
network shape; per chunk of updates, discriminator steps are interleaved before SAC steps,
each SAC step rewarded by the discriminator as it is then; rewards and targets are not clipped.

The ``demos`` part is the one every learner shares (methods/core/demos.py): ``episodes`` is
the expert data (at least one), and its other levers put DAC on the footing of the other
flat learners where a profile sets them: a share of training episodes starting along a
demonstration (``reset_p``), demonstration transitions in SAC's batch (``in_critic``,
rewarded by the discriminator like every other row), and a (Q-filtered) cloning loss
(``bc_weight``, 0 by default: DAC imitates through its discriminator alone). Hindsight
relabelling (``relabel``) is refused: DAC's reward is its discriminator's, not a goal's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any, NamedTuple

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.buffers import play_episode
from methods.core.demos import DemoConfig, Demonstrations, with_demonstrations
from methods.core.deploy import NumpyActor
from methods.core.discriminator import Discriminator
from methods.core.normalizer import Normalizer
from methods.core.sac import AgentConfig, SACAgent, explore


@dataclass(frozen=True)
class DACConfig:
    """Config of DAC (the SAC fields configure the actor-critic; HER's future_p is unused)."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """The SAC+HER learner (methods/core/sac.py)."""
    grad_penalty: Annotated[float, Range(ge=0)] = 10.0
    """Weight of the discriminator's gradient penalty (paper: 10)."""
    disc_lr: Annotated[float, Range(gt=0)] = 1e-3
    """Adam learning rate of the discriminator."""
    disc_updates: Annotated[float, Range(ge=0)] = 1.0
    """Discriminator gradient steps per environment step (SAC's are ``update_ratio``)."""
    demos: DemoConfig = field(default_factory=lambda: DemoConfig(episodes=1, bc_weight=0.0))
    """The scripted demonstrations that form the expert data (the task's single one), and
    what else the learner does with them (methods/core/demos.py; no cloning loss here)."""

    def __post_init__(self) -> None:
        check_ranges(self)
        if self.demos.episodes < 1:
            raise ValueError("demos.episodes must be >= 1 for dac: DAC imitates a "
                             f"demonstration (got {self.demos.episodes})")
        if self.demos.relabel:
            raise ValueError("demos.relabel must be false for dac: its reward is the "
                             "discriminator's, so there is no goal reward to relabel with")
        if self.demos.noise > 0:
            raise ValueError("demos.noise must be 0 for dac: its discriminator rates the "
                             "expert's executed actions, which noise would make no longer "
                             "the expert's")


class DACBatch(NamedTuple):
    """Transitions with indicator-wrapped states (last entry 1: the absorbing state)."""

    obs: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray


class AbsorbingBuffer:
    """A ring buffer of episodes wrapped with DAC's absorbing state (section 4.2).

    Args:
        episodes: capacity, in episodes.
        horizon: most real steps an episode has.
        obs_dim, goal_dim, act_dim: sizes of the raw observation, goal and action.
    """

    def __init__(self, episodes: int, horizon: int, obs_dim: int, goal_dim: int,
                 act_dim: int) -> None:
        self.capacity, self.horizon = episodes, horizon
        rows = horizon + 2  # a terminated episode adds the step into absorbing and the loop
        self.obs = np.zeros((episodes, rows + 1, obs_dim + 1), np.float32)
        self.goal = np.zeros((episodes, rows, goal_dim), np.float32)
        self.action = np.zeros((episodes, rows, act_dim), np.float32)
        self.length = np.zeros(episodes, np.int64)
        self.next_slot, self.size = 0, 0

    def add_episode(self, obs: np.ndarray, goal: np.ndarray, action: np.ndarray,
                    terminated: bool) -> None:
        """Stores an episode: obs of length T+1, goal and action of length T. If it ended by
        termination, appends (last state -> absorbing) and (absorbing -> absorbing), both
        with the zero action and the episode's last goal: T+2 transitions, else T."""
        steps = len(action)
        if not 0 < steps <= self.horizon or len(obs) != steps + 1 or len(goal) != steps:
            raise ValueError(f"an episode needs T+1 observations and T goals and actions with "
                             f"0 < T <= {self.horizon}; got {len(obs)}, {len(goal)}, {steps}")
        i = self.next_slot
        self.obs[i], self.goal[i], self.action[i] = 0.0, 0.0, 0.0
        self.obs[i, : steps + 1, :-1] = obs  # indicator 0: real states
        self.goal[i, :steps], self.action[i, :steps] = goal, action
        if terminated:
            self.obs[i, steps + 1 : steps + 3, -1] = 1.0  # absorbing: zeros, indicator 1
            self.goal[i, steps : steps + 2] = goal[-1]
            steps += 2
        self.length[i] = steps
        self.next_slot = (i + 1) % self.capacity
        self.size = min(self.size + 1, self.capacity)

    @property
    def transitions(self) -> int:
        """Returns the number of stored transitions."""
        return int(self.length[: self.size].sum())

    def episode(self, i: int) -> DACBatch:
        """Returns all transitions of stored episode slot ``i``, in order."""
        n = self.length[i]
        return DACBatch(self.obs[i, :n], self.goal[i, :n], self.action[i, :n],
                        self.obs[i, 1 : n + 1])

    def sample(self, batch: int, rng: np.random.Generator) -> DACBatch:
        """Samples transitions uniformly over all stored transitions (not over episodes)."""
        ends = np.cumsum(self.length[: self.size])
        flat = rng.integers(0, ends[-1], batch)
        ep = np.searchsorted(ends, flat, side="right")
        t = flat - (ends[ep] - self.length[ep])
        return DACBatch(self.obs[ep, t], self.goal[ep, t], self.action[ep, t],
                        self.obs[ep, t + 1])

    def state_dict(self) -> dict[str, Any]:
        n = self.size
        return {"obs": self.obs[:n].copy(), "goal": self.goal[:n].copy(),
                "action": self.action[:n].copy(), "length": self.length[:n].copy(),
                "next_slot": self.next_slot, "size": n}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        n = int(state["size"])
        for name in ("obs", "goal", "action", "length"):
            getattr(self, name)[:n] = state[name]
        self.size, self.next_slot = n, int(state["next_slot"])


class DeployedDAC:
    """The deployed actor as NumPy products on [observation, indicator 0, goal]."""

    def __init__(self, actor: Any, obs_norm: Normalizer, goal_norm: Normalizer) -> None:
        # A fresh Normalizer is the identity (mean 0, std 1): the indicator is not normalised.
        self.actor = NumpyActor(actor, (obs_norm, Normalizer(1), goal_norm))

    def reset(self) -> None:
        """A flat policy has no memory."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.actor(np.concatenate((obs["observation"], [0.0], obs["desired_goal"])))


@register_method("dac")
class DAC(Method):
    """Discriminator-Actor-Critic: SAC on a discriminator's reward, absorbing states."""

    Config = DACConfig

    def __init__(self, task: TaskSpec, cfg: DACConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.env = task.make_env()
        space = self.env.observation_space
        obs_dim, goal_dim = space["observation"].shape[0], space["desired_goal"].shape[0]
        self.act_dim = self.env.action_space.shape[0]
        self.obs_norm, self.goal_norm = Normalizer(obs_dim), Normalizer(goal_dim)
        horizon = task.episode_steps
        self.buffer = AbsorbingBuffer(cfg.agent.buffer_episodes, horizon, obs_dim, goal_dim,
                                      self.act_dim)
        self.expert = AbsorbingBuffer(cfg.demos.episodes, horizon, obs_dim, goal_dim,
                                      self.act_dim)
        in_dim = obs_dim + 1 + goal_dim
        # The reward is a learned logit of unknown range: no target clipping.
        self.agent = SACAgent(in_dim, self.act_dim, cfg.agent.sac_params(), ctx.device)
        self.disc = Discriminator(in_dim + self.act_dim, cfg.agent.hidden, cfg.agent.layers,
                                  cfg.agent.activation, cfg.disc_lr, cfg.grad_penalty, ctx.device)
        self.rng = ctx.child_rng(0)
        self.episodes, self.update_debt, self.disc_debt = 0, 0.0, 0.0
        self.fingers = () if cfg.agent.random_fingers else task.finger_actions
        self.demos = Demonstrations(task, cfg.demos, ctx, self.env,
                                    lambda demo: (demo.achieved, demo.goal))
        self._add_demonstrations()

    def _input(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        """[normalised observation, indicator, normalised goal] of wrapped states (..., D+1).

        The absorbing state's observation part is zero in the normalised space, so it is one
        fixed point whatever the running statistics are."""
        real, flag = obs[..., :-1], obs[..., -1:]
        x = self.obs_norm(real) * (1.0 - flag)
        return np.concatenate([x, flag, self.goal_norm(goal)], -1).astype(np.float32)

    def _wrap(self, observation: np.ndarray) -> np.ndarray:
        """A real observation with indicator 0."""
        return np.concatenate([observation, np.zeros((*observation.shape[:-1], 1))], -1)

    def _disc_input(self, b: DACBatch) -> np.ndarray:
        return np.concatenate([self._input(b.obs, b.goal), b.action], -1)

    def _add_demonstrations(self) -> None:
        """Stores the played scripted demonstration(s) as the expert data."""
        for demo in self.demos.played:
            self.expert.add_episode(demo.obs, demo.goal, demo.action, demo.terminated)
            self.obs_norm.update(demo.obs)
            self.goal_norm.update(demo.goal)

    def _rollout(self) -> tuple[int, float]:
        """Plays one exploring episode and stores it, wrapped; returns (steps, success)."""
        warm = self.episodes < self.cfg.agent.warmup_episodes

        def choose(obs: dict[str, np.ndarray]) -> np.ndarray:
            x = self._input(self._wrap(obs["observation"]), obs["desired_goal"])
            agent = self.cfg.agent
            return explore(self.agent, x, self.rng, agent.random_eps, agent.noise_eps,
                           self.act_dim, warmup=warm, keep=self.fingers)

        start = self.demos.start_state(self.rng)
        ep = play_episode(self.env, self.ctx.episode_seed(self.episodes), choose,
                          self.ctx.count_steps, None if start is None else {"state": start})
        # Gymnasium: terminated is a true end (absorbing), truncated a time limit (bootstrap).
        self.buffer.add_episode(ep.obs, ep.goal, ep.action, ep.terminated)
        self.obs_norm.update(ep.obs)
        self.goal_norm.update(ep.goal)
        self.episodes += 1
        return len(ep.action), float(ep.success)

    def reward(self, b: DACBatch) -> np.ndarray:
        """DAC's reward log D - log(1 - D) of a batch under the current discriminator."""
        return self.disc.log_ratio(self._disc_input(b)).astype(np.float32)

    def _disc_step(self) -> dict[str, float]:
        """One discriminator step: expert transitions positive, policy replay negative."""
        expert = self.expert.sample(self.cfg.agent.batch_size, self.rng)
        policy = self.buffer.sample(self.cfg.agent.batch_size, self.rng)
        return self.disc.update(self._disc_input(expert), self._disc_input(policy), self.rng)

    def _sac_step(self) -> dict[str, float]:
        """One SAC step on a replay batch rewarded by the discriminator as it is now; every
        transition is bootstrapped (truncations and absorbing transitions alike). Expert
        transitions join the batch (``demos.in_critic``) and feed the cloning loss
        (``demos.bc_weight``) where the ``demos`` part asks for them."""
        size, demos = self.cfg.agent.batch_size, self.cfg.demos
        b, demo = self.buffer.sample(size, self.rng), None
        if demos.in_critic or demos.bc_weight > 0:
            expert = self.expert.sample(self.demos.batch_size(size), self.rng)
            b, demo = with_demonstrations(demos, b, expert, self._input)
        reward = self.reward(b)
        out = self.agent.update(self._input(b.obs, b.goal), b.action, reward,
                                self._input(b.next_obs, b.goal), demo=demo)
        out["disc_reward"] = float(reward.mean())
        return out

    def _train(self, steps: int) -> tuple[list[dict[str, float]], list[dict[str, float]]]:
        """Takes ``disc_updates`` discriminator and ``update_ratio`` SAC steps per env step,
        the discriminator's spread evenly before the SAC steps they precede."""
        # As in flat SAC, warm-up steps add to the debt that is paid once learning starts.
        self.disc_debt += steps * self.cfg.disc_updates
        self.update_debt += steps * self.cfg.agent.update_ratio
        if self.episodes < self.cfg.agent.warmup_episodes:
            return [], []
        n_disc, n_sac = int(self.disc_debt), int(self.update_debt)
        self.disc_debt -= n_disc
        self.update_debt -= n_sac
        disc, sac = [], []
        for j in range(max(n_sac, 1)):
            due = n_disc if n_sac == 0 else (j + 1) * n_disc // n_sac
            while len(disc) < due:
                disc.append(self._disc_step())
            if j < n_sac:
                sac.append(self._sac_step())
        return disc, sac

    def learn(self, env_steps: int) -> None:
        """Plays whole episodes, updating after each, until ``env_steps`` steps are taken."""
        taken, successes, disc, sac = 0, [], [], []
        while taken < env_steps:
            steps, success = self._rollout()
            taken += steps
            successes.append(success)
            d, s = self._train(steps)
            disc, sac = disc + d, sac + s
        self.ctx.log("train/success_rate", float(np.mean(successes)))
        for name, rows in (("disc_loss", disc), ("disc_acc", disc), ("disc_reward", sac),
                           ("critic_loss", sac), ("actor_loss", sac), ("bc_kept", sac)):
            values = [x[name] for x in rows if name in x]  # bc_kept: Q-filtered demos only
            if values:
                self.ctx.log(f"train/{name}", float(np.mean(values)))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deterministic actor's action on the real (indicator 0) state."""
        x = self._input(self._wrap(obs["observation"]), obs["desired_goal"])
        return self.agent.act(x, True)

    def deployed(self) -> DeployedDAC:
        return DeployedDAC(self.agent.actor, self.obs_norm, self.goal_norm)

    def state_dict(self) -> dict[str, Any]:
        return {"agent": self.agent.state_dict(), "disc": self.disc.state_dict(),
                "buffer": self.buffer.state_dict(), "expert": self.expert.state_dict(),
                "obs_norm": self.obs_norm.state_dict(), "goal_norm": self.goal_norm.state_dict(),
                "rng": self.rng.bit_generator.state, "episodes": self.episodes,
                "update_debt": self.update_debt, "disc_debt": self.disc_debt}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.agent.load_state_dict(state["agent"])
        self.disc.load_state_dict(state["disc"])
        self.buffer.load_state_dict(state["buffer"])
        self.expert.load_state_dict(state["expert"])
        self.obs_norm.load_state_dict(state["obs_norm"])
        self.goal_norm.load_state_dict(state["goal_norm"])
        self.rng.bit_generator.state = state["rng"]
        self.episodes = state["episodes"]
        self.update_debt, self.disc_debt = state["update_debt"], state["disc_debt"]
