"""The two-level update schedule: the high level's own ratio, the paper's n_batches per
episode, and how schedule fields enter the run id."""

import dataclasses
import json
from pathlib import Path

import pytest
import torch

from benchmark.floor.context import RunContext
from benchmark.floor.errors import ConfigError
from benchmark.harness.config import IDENTITY_SCHEMA, flat_config, load_profile, resolve
from benchmark.harness.reproduce import replan
from benchmark.harness.runner import run_id
from envs.base import get_task
from methods import METHODS
from methods.core.hierarchy import TwoLevelConfig, TwoLevelLearner
from methods.core.schedule import due_updates

REPO = Path(__file__).resolve().parents[3]
MANIFESTS = sorted((REPO / "results" / "runs").rglob("manifest.json"))
TWO_LEVEL = [m for m in METHODS.names()
             if "two_level" in {f.name for f in dataclasses.fields(METHODS.get(m).Config)}]


def _learner(tmp_path, **fields):
    """A small learner on reach (50-step episodes) whose first two episodes are its warm-up
    (their steps' debt is paid after the second)."""
    fields = {"update_ratio": 0.2, **fields}  # few steps: the test stays fast
    cfg = flat_config(METHODS.get("hier").Config, hidden=8, layers=1, batch_size=16,
                      warmup_episodes=2, **fields)
    torch.manual_seed(0)
    return TwoLevelLearner(get_task("reach"), cfg.agent, cfg.two_level,
                           RunContext(0, tmp_path, log=None), lambda *b: b[3])


def _levels(losses):
    """Returns (low steps, high steps) taken, from ``train``'s losses."""
    return (sum("low_critic" in x for x in losses), sum("high_critic" in x for x in losses))


def _play(learner, episodes):
    out = []
    for _ in range(episodes):
        out.append(_levels(learner.train(learner.rollout().steps)))
    return out


def test_due_updates_pays_whole_steps_and_carries_the_fraction():
    assert due_updates(0.0, 25, 0.1, True) == (2, pytest.approx(0.5))
    assert due_updates(0.5, 5, 0.1, True)[0] == 1
    assert due_updates(0.0, 50, 1.0, False) == (0, 50.0)  # warming up: the debt waits


def test_the_default_schedule_is_an_explicit_equal_high_ratio(tmp_path):
    # high_update_ratio 0 (the default) and high_update_ratio = update_ratio take the same
    # steps in the same order: the same draws, the same networks, bit for bit.
    a = _learner(tmp_path / "a")
    played = _play(a, 3)  # (the actors draw from torch's generator: one learner at a time)
    b = _learner(tmp_path / "b", high_update_ratio=a.agent.update_ratio)
    assert _play(b, 3) == played == [(0, 0), (20, 20), (10, 10)]
    for x, y in ((a.low, b.low), (a.high, b.high)):
        for p, q in zip([*x.actor.parameters(), *x.critic.parameters()],
                        [*y.actor.parameters(), *y.critic.parameters()]):
            assert torch.equal(p, q)


def test_one_high_level_step_per_high_level_transition(tmp_path):
    learner = _learner(tmp_path, high_update_ratio=0.02)  # update_ratio 0.2 / k = 10
    assert learner.task.episode_steps == 50
    assert _play(learner, 3) == [(0, 0), (20, 2), (10, 1)]
    assert learner.state_dict()["high_update_debt"] == learner.high_update_debt


def test_n_batches_takes_n_steps_per_level_after_each_episode(tmp_path):
    learner = _learner(tmp_path, n_batches=3)
    assert _play(learner, 3) == [(0, 0), (3, 3), (3, 3)]  # the first: warm-up
    assert learner.update_debt == 0.0  # the per-step debt is not kept alongside


def test_n_batches_and_a_high_ratio_are_refused_together():
    with pytest.raises(ValueError, match="n_batches = 10 leave it 0"):
        TwoLevelConfig(n_batches=10, high_update_ratio=0.1)
    with pytest.raises(ConfigError, match="high_update_ratio"):
        resolve(load_profile("smoke"), "maze", "hier", ("two_level.high_update_ratio=-1",))


@pytest.mark.skipif(not MANIFESTS, reason="no committed runs in this checkout")
def test_committed_runs_of_an_older_schema_are_named_as_such(tmp_path):
    # Runs committed before configs were built from parts carry no identity_schema (1): their
    # ids differ from this tree's, and reproduce says why instead of replaying them.
    older = [p for p in MANIFESTS if json.loads(p.read_text()).get("identity_schema", 1) == 1]
    for path in older[:: max(1, len(older) // 6)]:
        planned, problem = replan(path.parent, tmp_path)
        assert problem is not None and "older run" in problem and "schema 1" in problem, path


@pytest.mark.parametrize("setting", ["two_level.high_update_ratio=0.1", "two_level.n_batches=10"])
def test_a_schedule_field_off_its_default_makes_another_run_id(setting):
    profile = load_profile("smoke")  # quick and paper take n_batches = 10 already
    default = resolve(profile, "maze", "hier")
    changed = resolve(profile, "maze", "hier", (setting,))
    name = setting.split(".")[1].split("=")[0]
    assert name in default.identity()["method"]["two_level"]  # every field, defaults too
    assert default.identity()["schema"] == IDENTITY_SCHEMA
    assert run_id("smoke", "maze", "hier", 0, default) != run_id("smoke", "maze", "hier", 0,
                                                                  changed)
