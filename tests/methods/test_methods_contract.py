"""Contract tests run over every registered method on every registered task."""

from pathlib import Path

import numpy as np
import pytest
from conftest import contract_pairs

from benchmark.floor.context import RunContext
from benchmark.floor.runlog import RunLog
from benchmark.harness.config import load_profile, resolve
from envs import TASKS
from methods import METHODS

PAIRS = contract_pairs()


def _make(method: str, task: str, tmp_path: Path, seed: int = 0):
    cfg = resolve(load_profile("smoke"), task, method)
    log = RunLog(tmp_path)
    log.open(None)
    ctx = RunContext(seed, tmp_path, log)
    return METHODS.get(method)(TASKS.get(task), cfg.method, ctx), ctx


@pytest.mark.parametrize("method,task", PAIRS)
def test_learn_counts_at_least_the_steps_asked(method, task, tmp_path):
    agent, ctx = _make(method, task, tmp_path)
    agent.learn(10)
    assert ctx.env_steps >= 10


@pytest.mark.parametrize("method,task", PAIRS)
def test_act_returns_an_action_in_the_action_space(method, task, tmp_path):
    agent, _ = _make(method, task, tmp_path)
    env = TASKS.get(task).make_env()
    obs, _ = env.reset(seed=0)
    action = agent.act(obs)
    assert env.action_space.contains(np.asarray(action, dtype=env.action_space.dtype))


@pytest.mark.parametrize("method,task", PAIRS)
def test_state_dict_round_trip_continues_identically(method, task, tmp_path):
    a, ctx_a = _make(method, task, tmp_path / "a")
    a.learn(60)
    state = a.state_dict()
    b, ctx_b = _make(method, task, tmp_path / "b", seed=1)  # different seed: state must win
    b.load_state_dict(state)
    ctx_b.load_state_dict(ctx_a.state_dict())
    obs, _ = TASKS.get(task).make_env().reset(seed=3)
    assert np.array_equal(a.act(obs), b.act(obs))
