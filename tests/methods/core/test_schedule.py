"""The two-level update schedule (issue 17): the high level's own ratio, the paper's
n_batches per episode, and the run-id rule for fields added after results were committed."""

import dataclasses
import json
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import pytest
import torch

from benchmark.floor.context import RunContext
from benchmark.floor.errors import ConfigError
from benchmark.floor.ranges import AddedLater, Range
from benchmark.harness.config import config_identity, fields_added_later, load_profile, resolve
from benchmark.harness.runner import run_id
from envs.base import get_task
from methods import METHODS
from methods.core.hierarchy import TwoLevelConfig, TwoLevelLearner
from methods.core.schedule import due_updates

REPO = Path(__file__).resolve().parents[3]
MANIFESTS = sorted((REPO / "results" / "runs").rglob("manifest.json"))
TWO_LEVEL = [m for m in METHODS.names()
             if {"high_update_ratio", "n_batches"} <= {f.name for f in
                                                       dataclasses.fields(METHODS.get(m).Config)}]


def _learner(tmp_path, **fields):
    """A small learner on reach (50-step episodes) whose first two episodes are its warm-up
    (their steps' debt is paid after the second)."""
    fields = {"update_ratio": 0.2, **fields}  # few steps: the test stays fast
    cfg = TwoLevelConfig(hidden=8, layers=1, batch_size=16, warmup_episodes=2, **fields)
    torch.manual_seed(0)
    return TwoLevelLearner(get_task("reach"), cfg, RunContext(0, tmp_path, log=None),
                           lambda *b: b[3])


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
    b = _learner(tmp_path / "b", high_update_ratio=a.cfg.update_ratio)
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
        resolve(load_profile("smoke"), "maze", "hier", ("method.high_update_ratio=-1",))


def test_every_two_level_config_has_the_schedule_fields_marked_as_added_later():
    assert "hier" in TWO_LEVEL and "vgrs" in TWO_LEVEL
    for method in TWO_LEVEL:
        assert {"high_update_ratio", "n_batches"} <= fields_added_later(METHODS.get(method).Config)


@pytest.mark.skipif(not MANIFESTS, reason="no committed runs in this checkout")
def test_committed_runs_keep_their_run_ids():
    # The fields added after these results were written hold their defaults in them, so each
    # committed manifest's (profile, task, method, overrides) still resolves to its run id.
    for path in MANIFESTS:
        m = json.loads(path.read_text())
        profile = load_profile(m["profile"])
        cfg = resolve(profile, m["task"], m["method"], tuple(m.get("overrides", ())),
                      m.get("fm_models") or None)
        assert run_id(profile.name, m["task"], m["method"], m["seed"], cfg) == m["run_id"], path


@pytest.mark.parametrize("setting", ["method.high_update_ratio=0.1", "method.n_batches=10"])
def test_a_schedule_field_off_its_default_makes_another_run_id(setting):
    profile = load_profile("smoke")  # quick and paper take n_batches = 10 already
    default = resolve(profile, "maze", "hier")
    changed = resolve(profile, "maze", "hier", (setting,))
    name = setting.split(".")[1].split("=")[0]
    assert name not in default.identity()["method"] and name in changed.identity()["method"]
    assert name in default.to_dict()["method"]  # the manifest still shows every field
    assert run_id("smoke", "maze", "hier", 0, default) != run_id("smoke", "maze", "hier", 0,
                                                                  changed)


def test_only_marked_fields_at_their_default_leave_the_identity():
    @dataclass(frozen=True)
    class Config:
        old: Annotated[int, Range(ge=0)] = 1
        """A field the committed runs have."""
        new: Annotated[int, Range(ge=0), AddedLater()] = 0
        """A field added after them."""

    assert config_identity(Config()) == {"old": 1}
    assert config_identity(Config(old=0, new=2)) == {"old": 0, "new": 2}
