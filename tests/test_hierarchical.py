"""The two-level learner, the stagnation trigger, and VGRS / llm_static / hier runs."""

import json

import numpy as np
import pytest

from benchmark.errors import RunError
from benchmark.harness.runner import RunSpec, execute, plan
from methods.core.hierarchy import HighBuffer, SubgoalMap
from methods.core.stagnation import StagnationDetector

TRIGGER = ("method.window=2", "method.level=1.0", "method.slope_eps=1.0",
           "run.total_steps=300", "run.eval_every=100")


pytestmark = pytest.mark.usefixtures("isolated_fm_cache")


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
    # Relative subgoals: an offset of at most reach x range from the window's start, clipped.
    rel = SubgoalMap(SubgoalSpace((0, 2), (0.0, -1.0), (2.0, 1.0)), reach=0.25)
    origin = np.array([1.0, 0.0])
    assert np.allclose(rel.from_action([1.0, -0.5], origin), [1.5, -0.25])
    assert np.allclose(rel.from_action([1.0, 1.0], np.array([1.9, 0.9])), [2.0, 1.0])
    assert np.allclose(rel.to_action(rel.from_action([0.3, -0.2], origin), origin), [0.3, -0.2])


def _high_buffer_with_one_episode(k=3, steps=7):
    buf = HighBuffer(episodes=2, horizon=8, k=k, obs_dim=1, goal_dim=1, act_dim=1)
    windows = -(-steps // k)
    achieved = np.arange(steps + 1, dtype=float)[:, None]  # achieved goal t after step t
    obs = np.arange(windows + 1, dtype=float)[:, None]
    buf.add_episode(obs, np.full((windows, 1), 100.0), np.zeros((windows, 1)), achieved)
    return buf


def test_high_level_windows_keep_their_steps_and_stored_goal():
    batch = _high_buffer_with_one_episode().sample(64, np.random.default_rng(0), 0.0)
    assert (batch.goal == 100.0).all()
    w = batch.obs[:, 0].astype(int)  # window index
    assert (batch.next_obs[:, 0] == w + 1).all()
    assert (batch.next_achieved[:, 0] == np.minimum(3 * (w + 1), 7)).all()
    for i in range(64):  # the achieved goals after each step of the window, the last cut short
        steps = [t for t in range(3 * w[i] + 1, 3 * w[i] + 4) if t <= 7]
        assert batch.window_achieved[i, batch.window_valid[i], 0].tolist() == steps
    assert {int(x) for x in w} == {0, 1, 2}


def test_high_level_goals_are_relabelled_with_states_reached_later():
    # Hindsight goal transitions: the goal is a window end at or after this window's end,
    # so a relabelled batch gets rewards under the sampled goal, not a stored one.
    batch = _high_buffer_with_one_episode().sample(256, np.random.default_rng(1), 1.0)
    ends = batch.goal[:, 0]
    assert set(ends.astype(int).tolist()) <= {3, 6, 7}
    assert (ends >= batch.next_achieved[:, 0]).all()
    half = _high_buffer_with_one_episode().sample(2000, np.random.default_rng(2), 0.5)
    assert 0.45 < np.mean(half.goal[:, 0] != 100.0) < 0.55


def test_old_high_level_windows_are_rewarded_by_the_current_program(tmp_path):
    # DESIGN.md 1.3: windows collected under version m are rewarded by version m+1 as soon
    # as it exists; the window's env return is recomputed for the sampled goal.
    from benchmark.context import RunContext
    from envs.base import get_task
    from methods.core.hierarchy import HierConfig, TwoLevelLearner

    seen = {}

    def program(next_achieved, subgoal, goal, env_return):
        seen["env_return"] = env_return
        return np.full(len(goal), program.value)

    program.value = -1.0
    cfg = HierConfig(hidden=16, layers=1, batch_size=32, warmup_episodes=1, high_future_p=0.5)
    ctx = RunContext(0, tmp_path, log=None)
    learner = TwoLevelLearner(get_task("reach"), cfg, ctx, np.random.default_rng(0), program)
    learner.rollout()
    assert learner._high_update()[1].tolist() == [-1.0] * 32
    program.value = 0.25  # a new version: the same stored windows, the new reward
    assert learner._high_update()[1].tolist() == [0.25] * 32
    assert ((seen["env_return"] <= 0) & (seen["env_return"] >= -cfg.k)).all()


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


def _hac_learner(tmp_path, test_rate):
    from benchmark.context import RunContext
    from envs.base import get_task
    from methods.hac import HAC, HACConfig

    cfg = HACConfig(hidden=16, layers=1, batch_size=512, warmup_episodes=0, test_rate=test_rate)
    method = HAC(get_task("reach"), cfg, RunContext(0, tmp_path, log=None))
    for _ in range(3):
        method.learner.rollout()
    return method


def test_hac_stores_no_subgoal_test_penalty_when_testing_is_off(tmp_path):
    method = _hac_learner(tmp_path, test_rate=0.0)
    assert not method.learner.high_buffer.missed_test.any()
    rewards = method.learner._high_update()[1]
    assert set(np.unique(rewards).tolist()) <= {-1.0, 0.0}


def test_hac_penalises_missed_subgoal_tests_with_minus_k(tmp_path):
    # An untrained low level misses most tested subgoals: those windows, sampled with the
    # proposed action, are rewarded -k; hindsight-action samples of them are not.
    method = _hac_learner(tmp_path, test_rate=1.0)
    missed = method.learner.high_buffer.missed_test[:3]
    assert missed.mean() > 0.5
    rewards = method.learner._high_update()[1]
    k = method.cfg.k
    assert (rewards == -k).any() and set(np.unique(rewards).tolist()) <= {-k, -1.0, 0.0}


@pytest.mark.parametrize("method", ["hier", "hac", "vgrs", "llm_static"])
def test_two_level_methods_train_with_a_demonstration(tmp_path, method):
    # The paper's setting on pick_place and kitchen: one scripted demonstration with an
    # imitation loss at the low level (the quick and paper profiles use it).
    planned = plan(RunSpec("smoke", "pick_place", method, 0,
                           ("method.demo_episodes=1", "run.total_steps=100")), tmp_path)
    assert execute(planned)["status"] == "finished"
