"""``raps``: SAC over a library of parameterised action primitives.

Reference: Dalal, Pathak and Salakhutdinov, "Accelerating Robotic Reinforcement Learning via
Parameterized Action Primitives", NeurIPS 2021. The agent acts in the space of primitives run
by closed-loop controllers (methods/raps/primitives.py: ``move_delta``, ``lift``, ``drop``,
``grasp``, ``open``, ``angled_forward`` and ``rotate``, each where the task's robot supports
it; ``TaskSpec.robot`` says how its hand is read and driven). Its action vector
is [one score per primitive, then every primitive's arguments]; the primitive executed is the
argmax of the scores, with its own slice of the arguments (the paper's parameterisation).
One high-level transition per primitive call: its reward is the sum of the environment's
rewards over the primitive's env steps, its next state the observation after it. Episodes
run to the env's time limit, which may cut the last primitive short.

Deviations from the paper:

- the learner is SAC (the suite's, methods/core/sac.py) on the normalised observation and
  desired goal; the paper reports Dreamer, RAD and PPO;
- the controllers stop early when their target is reached (``position_tol_m``) instead of
  always running a fixed number of steps, up to ``primitive_steps``;
- hindsight relabelling (HER "future", fraction ``future_p``, AgentConfig's 0.8 by default):
  the paper's tasks have fixed goals and no relabelling; ours draw a goal every episode and
  are rewarded -1/0, so without it the high level sees almost no reward. A relabelled
  transition's reward is recomputed over every env step of its primitive for the new goal
  (``compute_reward`` on the achieved goals after each step); the others keep the rewards
  the env returned (so the kitchen's order rule and Meta-World's own success count);
- exploration is the suite's ``explore`` on the whole high-level vector (uniform with
  probability ``random_eps`` or during warm-up, else a policy sample plus Gaussian noise).

Decisions the paper leaves open:

- the discount applies once per primitive call (the primitive-level MDP), not per env step;
- gradient steps: ``update_ratio`` per env step by default, so the compute per env step
  equals flat SAC's; ``updates_per_primitive`` counts them per primitive call instead;
- a primitive always takes at least one env step (a target that already holds still
  advances the episode), and the finger state (open/closed) persists between primitives;
- Meta-World episodes that terminate at success end the last transition without bootstrap;
- replay holds ``buffer_episodes x episode_steps`` primitive calls at most (each call is at
  least one env step), in arrays grown as they fill;
- ``act`` keeps the current primitive's controller between calls and asks the policy for a
  new primitive when it finishes; ``reset_episode`` forgets it. No deployed NumPy form: the
  controllers are part of the policy.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from typing import Annotated, Any, NamedTuple

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.normalizer import Normalizer
from methods.core.sac import AgentConfig, SACAgent, explore
from methods.core.schedule import due_updates
from methods.raps.primitives import PrimitiveExecutor, PrimitiveLibrary


@dataclass(frozen=True)
class RAPSConfig:
    """Config of RAPS: SAC on the primitive-level MDP."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """The SAC+HER learner (methods/core/sac.py)."""
    primitive_steps: Annotated[int, Range(ge=1)] = 15
    """Most env steps one primitive's controller runs."""
    position_tol_m: Annotated[float, Range(gt=0)] = 0.01
    """Distance (m) under which a primitive's hand target counts as reached."""
    updates_per_primitive: bool = False
    """Count ``update_ratio`` per primitive call instead of per env step."""

    def __post_init__(self) -> None:
        check_ranges(self)


class PrimitiveBatch(NamedTuple):
    """Sampled primitive calls; ``reward`` is already computed for the sampled goals."""

    obs: np.ndarray
    goal: np.ndarray
    action: np.ndarray
    next_obs: np.ndarray
    reward: np.ndarray
    done: np.ndarray


class PrimitiveBuffer:
    """A ring of primitive calls, each with the achieved goals after its env steps.

    Calls are stored with a global index; each knows the global index of its episode's
    last call, so a "future" goal is the state achieved after this or a later call of the
    same episode (still stored: the ring keeps the newest calls).
    """

    FIELDS = ("obs", "goal", "action", "next_obs", "next_achieved", "window", "steps",
              "env_return", "terminated", "episode_end")

    def __init__(self, capacity: int, k: int) -> None:
        self.capacity, self.k = capacity, k
        self.data: dict[str, np.ndarray] = {}
        self.added = 0

    @property
    def size(self) -> int:
        return min(self.added, self.capacity)

    def _reserve(self, rows: dict[str, np.ndarray], needed: int) -> None:
        length = len(self.data["obs"]) if self.data else 0
        if needed <= length:
            return
        length = min(self.capacity, max(needed, 2 * length, 1024))
        for name, x in rows.items():
            grown = np.zeros((length, *x.shape[1:]), x.dtype)
            if name in self.data:
                grown[: len(self.data[name])] = self.data[name]
            self.data[name] = grown

    def add_episode(self, **rows: np.ndarray) -> None:
        """Stores one episode's calls (every field of ``FIELDS`` but ``episode_end``)."""
        n = len(rows["action"])
        rows["episode_end"] = np.full(n, self.added + n - 1, np.int64)
        self._reserve(rows, min(self.capacity, self.added + n))
        slots = (self.added + np.arange(n)) % self.capacity
        for name, x in rows.items():
            self.data[name][slots] = x
        self.added += n

    def sample(self, batch: int, rng: np.random.Generator, future_p: float,
               reward_fn: Callable[[np.ndarray, np.ndarray, Any], np.ndarray]
               ) -> PrimitiveBatch:
        """Samples calls; a ``future_p`` fraction gets a goal achieved later in its episode,
        and its reward is recomputed over the call's env steps for that goal."""
        d = self.data
        slot = rng.integers(0, self.size, batch)
        first = self.added - self.size  # global index of the oldest stored call
        index = first + (slot - first) % self.capacity
        end = d["episode_end"][slot]
        future = index + (rng.random(batch) * (end - index + 1)).astype(np.int64)
        relabel = rng.random(batch) < future_p
        goal = d["goal"][slot].copy()
        goal[relabel] = d["next_achieved"][future[relabel] % self.capacity]
        reward = d["env_return"][slot].copy()
        if relabel.any():
            window = d["window"][slot[relabel]]  # (R, k, goal_dim)
            r, k, g = window.shape
            step_r = reward_fn(window.reshape(r * k, g), np.repeat(goal[relabel], k, 0), None)
            valid = np.arange(k) < d["steps"][slot[relabel]][:, None]
            reward[relabel] = (np.asarray(step_r).reshape(r, k) * valid).sum(-1)
        done = d["terminated"][slot] & ~relabel
        return PrimitiveBatch(d["obs"][slot], goal, d["action"][slot], d["next_obs"][slot],
                              reward.astype(np.float32), done.astype(np.float32))

    def state_dict(self) -> dict[str, Any]:
        return {"data": {k: v[: self.size].copy() for k, v in self.data.items()},
                "added": self.added}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.added = int(state["added"])
        self.data = {k: v.copy() for k, v in state["data"].items()}


@register_method("raps")
class RAPS(Method):
    """RAPS: SAC choosing parameterised primitives (argmax of scores, then that one's args)."""

    Config = RAPSConfig

    def __init__(self, task: TaskSpec, cfg: RAPSConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        if task.robot is None:
            raise ValueError(f"raps drives a robot hand through primitives, but task "
                             f"'{task.name}' has no TaskSpec.robot; give its TaskSpec a "
                             f"RobotControl (envs/base.py) or pick another method")
        self.env = task.make_env()
        self.compute_reward = self.env.unwrapped.compute_reward
        space = self.env.observation_space
        obs_dim, goal_dim = space["observation"].shape[0], space["desired_goal"].shape[0]
        self.library = PrimitiveLibrary(task.robot, self.env.action_space.shape[0])
        self.act_dim = self.library.action_dim
        self.runner = PrimitiveExecutor(self.library, cfg.primitive_steps, cfg.position_tol_m)
        self.deploy = PrimitiveExecutor(self.library, cfg.primitive_steps, cfg.position_tol_m)
        self.obs_norm, self.goal_norm = Normalizer(obs_dim), Normalizer(goal_dim)
        self.buffer = PrimitiveBuffer(cfg.agent.buffer_episodes * task.episode_steps,
                                      cfg.primitive_steps)
        # A call's reward lies in [-primitive_steps, 0], discounted once per call.
        clip = (-cfg.primitive_steps / (1.0 - cfg.agent.gamma), 0.0)
        self.agent = SACAgent(obs_dim + goal_dim, self.act_dim, cfg.agent.sac_params(False, clip),
                              ctx.device)
        self.rng = ctx.child_rng(0)
        self.episodes = 0
        self.update_debt = 0.0

    def _input(self, obs: np.ndarray, goal: np.ndarray) -> np.ndarray:
        return np.concatenate([self.obs_norm(obs), self.goal_norm(goal)], -1).astype(np.float32)

    def _call(self, obs: dict[str, np.ndarray], action: np.ndarray) -> dict[str, Any]:
        """Runs one primitive to its end (or the time limit); returns what it saw."""
        index = self.runner.start(obs, action)
        window, env_return, done, terminated, info = [], 0.0, False, False, {}
        while not done and (low := self.runner.step(obs)) is not None:
            obs, reward, terminated, truncated, info = self.env.step(low)
            self.ctx.count_steps()
            window.append(obs["achieved_goal"])
            env_return += float(reward)
            done = terminated or truncated
        return {"obs": obs, "index": index, "window": window, "return": env_return,
                "done": done, "terminated": terminated, "reached": self.runner.reached,
                "success": bool(info.get("is_success", False))}

    def _rollout(self) -> dict[str, Any]:
        """Plays one training episode of primitive calls and stores it."""
        cfg, k = self.cfg, self.cfg.primitive_steps
        obs, _ = self.env.reset(seed=self.ctx.episode_seed(self.episodes))
        self.runner.reset()
        rows: dict[str, list] = {name: [] for name in PrimitiveBuffer.FIELDS[:-1]}
        chosen, reached, achieved, steps, done, call = [], [], [], 0, False, {}
        while not done:
            x = self._input(obs["observation"], obs["desired_goal"])
            action = explore(self.agent, x, self.rng, cfg.agent.random_eps, cfg.agent.noise_eps,
                             self.act_dim, warmup=self.episodes < cfg.agent.warmup_episodes)
            call = self._call(obs, action)
            window = np.zeros((k, len(obs["achieved_goal"])), np.float32)
            window[: len(call["window"])] = call["window"]
            for name, value in (("obs", obs["observation"]), ("goal", obs["desired_goal"]),
                                ("action", action), ("next_obs", call["obs"]["observation"]),
                                ("next_achieved", call["obs"]["achieved_goal"]),
                                ("window", window), ("steps", len(call["window"])),
                                ("env_return", call["return"]),
                                ("terminated", call["terminated"])):
                rows[name].append(value)
            achieved.append(obs["achieved_goal"])
            chosen.append(call["index"])
            reached.append(call["reached"])
            steps += len(call["window"])
            obs, done = call["obs"], call["done"]
        arrays = {name: np.array(v, dtype=bool if name == "terminated" else np.float32)
                  for name, v in rows.items()}
        arrays["steps"] = arrays["steps"].astype(np.int64)
        self.buffer.add_episode(**arrays)
        self.obs_norm.update(np.concatenate([arrays["obs"], arrays["next_obs"][-1:]]))
        self.goal_norm.update(np.concatenate([arrays["goal"], np.array(achieved),
                                              arrays["next_achieved"][-1:]]))
        self.episodes += 1
        return {"steps": steps, "calls": len(chosen), "success": float(call["success"]),
                "chosen": chosen, "reached": reached}

    def _train(self, units: int) -> list[dict[str, float]]:
        """Takes ``update_ratio`` gradient steps per unit (env step or primitive call)."""
        due, self.update_debt = due_updates(self.update_debt, units, self.cfg.agent.update_ratio,
                                            self.episodes >= self.cfg.agent.warmup_episodes)
        losses = []
        for _ in range(due):
            b = self.buffer.sample(self.cfg.agent.batch_size, self.rng, self.cfg.agent.future_p,
                                   self.compute_reward)
            losses.append(self.agent.update(self._input(b.obs, b.goal), b.action, b.reward,
                                            self._input(b.next_obs, b.goal), done=b.done))
        return losses

    def learn(self, env_steps: int) -> None:
        """Plays whole episodes, updating after each, until ``env_steps`` steps are taken."""
        taken, successes, chosen, reached, calls, losses = 0, [], [], [], 0, []
        while taken < env_steps:
            episode = self._rollout()
            taken += episode["steps"]
            calls += episode["calls"]
            successes.append(episode["success"])
            chosen += episode["chosen"]
            reached += episode["reached"]
            unit = "calls" if self.cfg.updates_per_primitive else "steps"
            losses += self._train(episode[unit])
        self.ctx.log("train/success_rate", float(np.mean(successes)))
        counts = np.bincount(chosen, minlength=len(self.library.names)) / len(chosen)
        for name, frac in zip(self.library.names, counts):
            self.ctx.log(f"train/primitive_{name}_frac", float(frac))
        self.ctx.log("train/primitive_reached_frac", float(np.mean(reached)))
        self.ctx.log("train/steps_per_primitive", taken / calls)
        if losses:
            self.ctx.log("train/critic_loss", float(np.mean([x["critic_loss"] for x in losses])))
            self.ctx.log("train/actor_loss", float(np.mean([x["actor_loss"] for x in losses])))

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the current primitive's next action; a finished one is followed by the
        deterministic policy's next choice (tanh of the Gaussian mean)."""
        low = self.deploy.step(obs)
        if low is None:
            x = self._input(obs["observation"], obs["desired_goal"])
            self.deploy.start(obs, self.agent.act(x, True))
            low = self.deploy.step(obs)
        return low

    def reset_episode(self) -> None:
        self.deploy.reset()

    def state_dict(self) -> dict[str, Any]:
        return {"agent": self.agent.state_dict(), "buffer": self.buffer.state_dict(),
                "obs_norm": self.obs_norm.state_dict(), "goal_norm": self.goal_norm.state_dict(),
                "rng": self.rng.bit_generator.state, "episodes": self.episodes,
                "update_debt": self.update_debt}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.agent.load_state_dict(state["agent"])
        self.buffer.load_state_dict(state["buffer"])
        self.obs_norm.load_state_dict(state["obs_norm"])
        self.goal_norm.load_state_dict(state["goal_norm"])
        self.rng.bit_generator.state = state["rng"]
        self.episodes, self.update_debt = state["episodes"], state["update_debt"]
