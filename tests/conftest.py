"""Shared fixtures: a test-only learning method that exercises torch state in checkpoints."""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

from benchmark.floor import numerics

# Runs in this process compute with portable numerics, as `rsbench run` does; pinned before
# NumPy and torch load (benchmark/floor/numerics.py).
numerics.pin_process(True)

import numpy as np  # noqa: E402
import pytest  # noqa: E402
import torch  # noqa: E402

os.environ.setdefault("MUJOCO_GL", "egl")

from envs import TASKS  # noqa: E402
from methods.base import METHODS, Method  # noqa: E402


def contract_pairs() -> list[tuple[str, str]]:
    """(method, task) for every registered method on each contract task it supports."""
    from methods import METHODS

    return [(m, t) for m in METHODS.names() for t in contract_tasks()
            if METHODS.get(m).supports(TASKS.get(t)) is None]


def contract_tasks() -> list[str]:
    """The suite's own tasks plus the Meta-World adapter's representative ones.

    Per-method and per-task tests over all 50 adapter tasks would take minutes; three of
    them (tagged ``representative``) stand for the adapter. check_env still runs on all.
    """
    return [name for name in TASKS.names()
            if "adapter" not in TASKS.get(name).tags or "representative" in TASKS.get(name).tags]



@pytest.fixture
def server(monkeypatch):
    """A real OpenAI-compatible server on 127.0.0.1 (tests/fm_server.py); the provider's key
    variable is set to a dummy."""
    from fm_server import FakeOpenAI

    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    srv = FakeOpenAI().start()
    yield srv
    srv.stop()


@pytest.fixture
def isolated_fm_cache(tmp_path, monkeypatch):
    """Points the FM gateway's default store and cassettes at the test's own folder, so a
    test neither reads the committed cassettes nor writes the local cache."""
    monkeypatch.setattr("benchmark.floor.fm.store.DEFAULT_CACHE", tmp_path / "fm-cache")
    monkeypatch.setattr("benchmark.floor.fm.store.DEFAULT_CASSETTES", tmp_path / "cassettes")

@dataclass(frozen=True)
class TinyConfig:
    """Config of the test learner."""

    lr: float = 1e-2
    """Adam learning rate."""


class TinyLearner(Method):
    """A test learner with a network, an optimiser, a buffer and global-RNG use.

    Its evaluations depend on all of them, so a resume that loses any piece of state (model,
    optimiser moments, buffer, torch/NumPy/Python RNGs, counters) changes its evals.csv.
    """

    Config = TinyConfig
    name = "tiny"

    def __init__(self, task, cfg, ctx) -> None:
        super().__init__(task, cfg, ctx)
        self.env = task.make_env()
        self.net = torch.nn.Sequential(torch.nn.Linear(16, 32), torch.nn.Tanh(),
                                       torch.nn.Linear(32, 4))
        self.opt = torch.optim.Adam(self.net.parameters(), lr=cfg.lr)
        self.buffer: list[np.ndarray] = []
        self.episodes = 0

    @staticmethod
    def _x(obs) -> torch.Tensor:
        flat = np.concatenate([obs["observation"], obs["achieved_goal"], obs["desired_goal"]])
        return torch.as_tensor(flat, dtype=torch.float32)

    def learn(self, env_steps: int) -> None:
        taken = 0
        while taken < env_steps:
            obs, _ = self.env.reset(seed=self.ctx.episode_seed(self.episodes))
            done = False
            while not done:
                with torch.no_grad():
                    action = self.net(self._x(obs)) + 0.3 * torch.randn(4)  # global torch RNG
                obs, _, term, trunc, _ = self.env.step(action.clamp(-1, 1).numpy())
                self.buffer.append(self._x(obs).numpy())
                taken += 1
                self.ctx.count_steps()
                done = term or trunc
            self.episodes += 1
            idx = np.random.randint(0, len(self.buffer), size=32)  # global NumPy RNG
            batch = torch.as_tensor(np.stack([self.buffer[i] for i in idx]))
            loss = (self.net(batch)[:, :3] - batch[:, 13:16] + batch[:, 10:13]).pow(2).mean()
            self.opt.zero_grad()
            loss.backward()
            self.opt.step()
            self.ctx.log("train/loss", loss.item())

    def act(self, obs) -> np.ndarray:
        with torch.no_grad():
            return self.net(self._x(obs)).clamp(-1, 1).numpy()

    def state_dict(self) -> dict[str, Any]:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict(),
                "buffer": list(self.buffer), "episodes": self.episodes}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
        self.buffer = list(state["buffer"])
        self.episodes = state["episodes"]


@pytest.fixture
def tiny_method():
    """Registers the test learner as method 'tiny' for the duration of a test."""
    METHODS._items["tiny"] = TinyLearner  # test-only registration, removed afterwards
    yield "tiny"
    METHODS._items.pop("tiny", None)


@dataclass(frozen=True)
class AskerConfig:
    """Config of the test FM user."""

    prompt: str = "reward please"
    """Prompt prefix."""


class Asker(Method):
    """A test method that asks the coder once per chunk through ``ctx.fm``."""

    Config = AskerConfig
    name = "asker"
    fm_roles = ("coder",)

    def __init__(self, task, cfg, ctx) -> None:
        super().__init__(task, cfg, ctx)
        self.chunks = 0

    def learn(self, env_steps: int) -> None:
        self.chunks += 1
        answer = self.ctx.fm.complete(
            "coder", [{"role": "user", "content": f"{self.cfg.prompt} {self.chunks}"}],
            context={"task": self.task.name, "stage": "initial", "version": self.chunks})
        self.ctx.log("train/answer_chars", len(answer.text))
        self.ctx.count_steps(env_steps)

    def act(self, obs) -> np.ndarray:
        return self.task.demo_policy(obs)

    def state_dict(self) -> dict[str, Any]:
        return {"chunks": self.chunks}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.chunks = state["chunks"]


@pytest.fixture
def asker_method():
    """Registers the FM-using test method as 'asker' for the duration of a test."""
    METHODS._items["asker"] = Asker
    yield "asker"
    METHODS._items.pop("asker", None)
