"""The two learners ``benchmark.studies.compare_sb3`` trains in chunks, and their checkpoints.

Both are set from one ``AgentConfig`` (``SHARED`` plus one update per step and a replay that
holds the run). Each can ``save`` itself into a folder after an evaluation and ``restore``
from it in a new process, so a study longer than a session goes on where it stopped, and it
goes on exactly: a resumed run trains as the uninterrupted one does
(tests/benchmark/studies/test_compare_sb3.py compares the weights).

- The suite's side stores what a suite run's checkpoint stores: the method's state, the run
  context's (step counts, seeds) and the global generators'.
- SB3's side stores its model (``save``: networks, optimizers, step and update counts), its
  HER replay (``save_replay_buffer``, which keeps each episode's start), the global
  generators, and the training env as it stands between two episodes: SB3 reset the env when
  the last one ended and holds that reset's observation as ``_last_obs``, so the restore puts
  the same MuJoCo state, goal and env generator back instead of resetting again.
"""

from __future__ import annotations

import pickle
import tempfile
from collections.abc import Callable
from pathlib import Path
from typing import Any, Protocol

import numpy as np

SHARED: dict[str, Any] = {"hidden": 256, "layers": 3, "batch": 256, "lr": 1e-3, "gamma": 0.98,
                          "tau": 0.05, "alpha": 0.05}
"""The settings both learners take (AgentConfig fields; the rest keep their defaults)."""


class Learner(Protocol):
    """One learner being trained in chunks."""

    @property
    def steps(self) -> int:
        """Environment steps taken so far."""
        ...

    def learn(self, steps: int) -> None:
        """Trains for at least ``steps`` more environment steps (whole episodes)."""
        ...

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deterministic policy's action."""
        ...

    def save(self, folder: Path) -> None:
        """Writes what ``restore`` needs into ``folder`` (between two chunks)."""
        ...

    def restore(self, folder: Path) -> None:
        """Continues from what ``save`` wrote, as if training had never stopped."""
        ...

    def close(self) -> None:
        """Releases the learner's envs and folders."""
        ...


def fetch_task(env_id: str) -> Any:
    """A TaskSpec for a Gymnasium-Robotics Fetch env (not registered as a suite task)."""
    import gymnasium as gym

    import envs  # noqa: F401  (registers Gymnasium-Robotics envs and sets MUJOCO_GL)
    from envs.base import SubgoalSpace, TaskSpec
    from envs.reach import ReachRewardAPI, reach_demo

    steps = int(gym.spec(env_id).max_episode_steps or 50)
    return TaskSpec(name=env_id, summary=env_id, instruction="", env_id=env_id,
                    episode_steps=steps, success_threshold=0.05,
                    subgoal_space=SubgoalSpace((0, 1, 2), (0, 0, 0), (1, 1, 1)),
                    reward_api=ReachRewardAPI, demo_policy=reach_demo)


def shared_agent(task: Any, steps: int) -> Any:
    """The AgentConfig both learners are set from (SHARED, one update per step, HER k=4, a
    replay of whole episodes that holds the run)."""
    from methods.core.sac import AgentConfig

    return AgentConfig(
        hidden=SHARED["hidden"], layers=SHARED["layers"], batch_size=SHARED["batch"],
        lr=SHARED["lr"], gamma=SHARED["gamma"], tau=SHARED["tau"], alpha=SHARED["alpha"],
        update_ratio=1.0, buffer_episodes=max(steps // task.episode_steps + 1, 10))


class SuiteLearner:
    """The suite's ``sac`` with a run context in a temporary folder."""

    FILE = "suite.pt"

    def __init__(self, task: Any, agent: Any, seed: int) -> None:
        from benchmark.floor.context import RunContext
        from benchmark.floor.runlog import RunLog
        from methods.sac import SAC, SACConfig

        self._folder = tempfile.TemporaryDirectory(prefix="rsbench-compare-sb3-")
        self._log = RunLog(Path(self._folder.name))
        self._log.open(None)
        self.ctx = RunContext(seed, Path(self._folder.name), self._log)
        self.method = SAC(task, SACConfig(agent=agent), self.ctx)

    @property
    def steps(self) -> int:
        """Environment steps taken so far (the run context's count)."""
        return self.ctx.env_steps

    def learn(self, steps: int) -> None:
        """Plays whole episodes, updating after each, until ``steps`` more are taken."""
        self.method.learn(steps)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deterministic policy's action."""
        return self.method.act(obs)

    def save(self, folder: Path) -> None:
        """Stores the method, the run context and the global generators (a run's checkpoint)."""
        import torch

        from benchmark.harness.runner import rng_state

        torch.save({"method": self.method.state_dict(), "ctx": self.ctx.state_dict(),
                    "rng": rng_state()}, folder / self.FILE)

    def restore(self, folder: Path) -> None:
        """Loads what ``save`` stored."""
        import torch

        from benchmark.harness.runner import set_rng_state

        state = torch.load(folder / self.FILE, weights_only=False)
        self.method.load_state_dict(state["method"])
        self.ctx.load_state_dict(state["ctx"])
        set_rng_state(state["rng"])

    def close(self) -> None:
        """Closes the run log and removes the temporary folder."""
        self._log.close()
        self._folder.cleanup()


class SB3Learner:
    """stable-baselines3 SAC + HerReplayBuffer at the suite's settings (``sb3_sac_her``)."""

    def __init__(self, task: Any, agent: Any, seed: int) -> None:
        from benchmark.studies.speed import sb3_sac_her

        self.model = sb3_sac_her(task, agent, seed, agent.buffer_episodes * task.episode_steps)

    @property
    def steps(self) -> int:
        """Environment steps taken so far (SB3's ``num_timesteps``)."""
        return int(self.model.num_timesteps)

    def learn(self, steps: int) -> None:
        """Trains ``steps`` more steps; with ``reset_num_timesteps=False`` SB3 keeps its step
        count (and so ``learning_starts``) and its last observation, so calls in a row train
        as one call does (module docstring)."""
        self.model.learn(total_timesteps=steps, reset_num_timesteps=False)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deterministic policy's action."""
        return self.model.predict(obs, deterministic=True)[0]

    def save(self, folder: Path) -> None:
        """Stores the model, its replay, the global generators and the env between episodes."""
        from benchmark.harness.runner import rng_state

        self.model.save(folder / "model.zip")
        self.model.save_replay_buffer(folder / "replay.pkl")
        env = self.model.env.envs[0].unwrapped
        with open(folder / "env.pkl", "wb") as f:
            pickle.dump({"rng": rng_state(), "physics": _physics(env), "goal": env.goal.copy(),
                         "env_rng": env.np_random.bit_generator.state}, f)

    def restore(self, folder: Path) -> None:
        """Loads what ``save`` stored into this learner's env; keeps SB3's last observation
        (``force_reset=False``), which the restored env state produced."""
        from stable_baselines3 import SAC

        from benchmark.harness.runner import set_rng_state

        env = self.model.env
        self.model = SAC.load(folder / "model.zip", env=env, device="cpu", force_reset=False)
        self.model.load_replay_buffer(folder / "replay.pkl")
        with open(folder / "env.pkl", "rb") as f:
            state = pickle.load(f)
        env.reset()  # the wrappers' bookkeeping (order, time limit) of a fresh episode
        _set_physics(env.envs[0].unwrapped, state["physics"])
        env.envs[0].unwrapped.goal = state["goal"]
        env.envs[0].unwrapped.np_random.bit_generator.state = state["env_rng"]
        set_rng_state(state["rng"])

    def close(self) -> None:
        """Closes SB3's training env."""
        self.model.env.close()


def _physics(env: Any) -> np.ndarray:
    """The simulator's full physics state (positions, velocities, mocap, time)."""
    import mujoco

    spec = mujoco.mjtState.mjSTATE_FULLPHYSICS
    state = np.empty(mujoco.mj_stateSize(env.model, spec))
    mujoco.mj_getState(env.model, env.data, state, spec)
    return state


def _set_physics(env: Any, state: np.ndarray) -> None:
    import mujoco

    mujoco.mj_setState(env.model, env.data, state, mujoco.mjtState.mjSTATE_FULLPHYSICS)
    mujoco.mj_forward(env.model, env.data)


BUILDERS: dict[str, Callable[[Any, Any, int], Learner]] = {"suite": SuiteLearner,
                                                          "sb3": SB3Learner}
