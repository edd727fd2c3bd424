"""The two-level learner, the stagnation trigger, and VGRS / llm_static / hier runs."""

import json

import numpy as np
import pytest

from benchmark.errors import RunError
from benchmark.runner import RunSpec, execute, plan
from methods.core.hierarchy import HighBuffer, SubgoalMap
from methods.core.stagnation import StagnationDetector

TRIGGER = ("method.window=2", "method.level=1.0", "method.slope_eps=1.0",
           "run.total_steps=300", "run.eval_every=100")


@pytest.fixture(autouse=True)
def _isolated_cache(tmp_path, monkeypatch):
    monkeypatch.setattr("benchmark.fm.store.DEFAULT_CACHE", tmp_path / "fm-cache")
    monkeypatch.setattr("benchmark.fm.store.DEFAULT_CASSETTES", tmp_path / "cassettes")


def _events(run_dir, kind=None):
    events = [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]
    return [e for e in events if kind is None or e["kind"] == kind]


def _files(run_dir):
    out = {n: (run_dir / n).read_bytes() for n in ("evals.csv", "train.csv")}
    for path in sorted((run_dir / "reward_versions").glob("*.py")):
        out[path.name] = path.read_bytes()
    return out


def test_stagnation_fires_on_a_flat_low_average_and_then_resets():
    flat = StagnationDetector(window=5, slope_eps=0.01, level=0.5)
    fired = [flat.update(0.0) for _ in range(12)]
    assert fired == [False] * 4 + [True] + [False] * 4 + [True] + [False] * 2
    rising = StagnationDetector(window=5, slope_eps=0.01, level=0.9)
    assert not any(rising.update(float(i % 2 or i > 3)) for i in range(10))
    high = StagnationDetector(window=5, slope_eps=0.01, level=0.5)
    assert not any(high.update(1.0) for _ in range(10))  # flat, but above the level


def test_subgoal_map_round_trips_and_embeds():
    from envs.base import SubgoalSpace

    m = SubgoalMap(SubgoalSpace((0, 2), (0.0, -1.0), (2.0, 1.0)))
    assert np.allclose(m.from_action([-1.0, 1.0]), [0.0, 1.0])
    assert np.allclose(m.to_action(m.from_action([0.3, -0.2])), [0.3, -0.2])
    assert np.allclose(m.embed(np.array([5.0, 6.0]), np.array([1.0, 2.0, 3.0])), [5, 2, 6])


def test_high_level_buffer_stores_no_reward():
    # Rewards are computed by the current program when a batch is sampled (DESIGN.md 1.3).
    assert "reward" not in HighBuffer.FIELDS


def test_vgrs_refines_on_stagnation_and_replays_identically(tmp_path):
    spec = RunSpec("smoke", "reach", "vgrs", 0, TRIGGER)
    first = plan(spec, tmp_path / "a")
    manifest = execute(first)
    assert manifest["fm_models"] == {"coder": "surrogate/coder", "critic": "surrogate/critic"}
    versions = [e["version"] for e in _events(first.run_dir, "reward_version")]
    assert versions[0] == 1 and len(versions) >= 3 and versions == sorted(versions)
    stagnations = _events(first.run_dir, "stagnation")
    assert stagnations and all(s["diagnosis"].startswith("The gripper") for s in stagnations)
    replay = plan(spec, tmp_path / "b")
    execute(replay, fm_mode="replay")
    assert _files(replay.run_dir) == _files(first.run_dir)
    assert all(e["cached"] for e in _events(replay.run_dir, "fm_call"))
    keys = lambda d: [e["key"] for e in _events(d, "fm_call")]  # noqa: E731
    assert keys(replay.run_dir) == keys(first.run_dir)


def test_vgrs_resumes_exactly_after_an_interruption(tmp_path):
    spec = RunSpec("smoke", "reach", "vgrs", 1, TRIGGER)
    whole = plan(spec, tmp_path / "whole")
    execute(whole)
    cut = plan(spec, tmp_path / "cut")
    seen = []

    def interrupt(state, step, total):
        seen.append(step)
        if len(seen) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        execute(cut, interrupt)
    execute(cut)
    assert _files(cut.run_dir) == _files(whole.run_dir)


def test_llm_static_never_refines(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "llm_static", 0, ("run.total_steps=200",)),
                   tmp_path)
    execute(planned)
    assert [e["version"] for e in _events(planned.run_dir, "reward_version")] == [1]
    assert not _events(planned.run_dir, "stagnation")


def test_hier_logs_the_mean_high_level_reward(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "hier", 0), tmp_path)
    execute(planned)
    rows = (planned.run_dir / "train.csv").read_text()
    assert "train/high_reward" in rows


def test_a_method_without_an_accepted_first_program_fails_clearly(tmp_path, monkeypatch):
    from benchmark.fm import surrogate

    monkeypatch.setattr(surrogate, "compose_program",
                        lambda *a, **k: "import os\ndef compute_reward(a, s, g, api):\n    "
                                        "return os.getpid()\n")
    planned = plan(RunSpec("smoke", "reach", "llm_static", 0), tmp_path)
    with pytest.raises(RunError, match="no initial reward program was accepted after 2"):
        execute(planned)
    assert len(list((planned.run_dir / "reward_versions").glob("v1_attempt*.py"))) == 3
