"""The two-level learner, the stagnation trigger, and VGRS / llm_static / hier runs."""

import copy
import dataclasses
import json

import numpy as np
import pytest
import torch
from run_files import reproducible_events

from benchmark.floor.context import RunContext
from benchmark.floor.errors import RunError
from benchmark.harness.config import flat_config
from benchmark.harness.run_folder import CHECKPOINT, EVENTS, LOCK, MANIFEST
from benchmark.harness.runner import RunSpec, execute, plan
from envs.base import get_task
from methods import METHODS
from methods.core.buffers import HighBuffer
from methods.core.deploy import SubgoalMap
from methods.core.hierarchy import TwoLevelConfig, TwoLevelHooks, TwoLevelLearner
from methods.core.sac import AgentConfig
from methods.core.stagnation import StagnationDetector

TRIGGER = ("feedback.window=2", "feedback.level=1.0", "feedback.slope_eps=1.0",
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


def _reproducible(run_dir):
    """Every file of a run folder, byte for byte, but those a replay writes anew by design:
    the manifest (when the run was made, and with which --fm-mode), the checkpoint (git-ignored)
    and the lock. The events are compared whole, less the measured-time kinds
    (MEASURED_EVENTS) and the FM calls' ``cached`` flag (asked live, then replayed)."""
    skip = {MANIFEST, CHECKPOINT, LOCK, EVENTS}
    out = {p.relative_to(run_dir).as_posix(): p.read_bytes() for p in sorted(run_dir.rglob("*"))
           if p.is_file() and p.name not in skip}
    out[EVENTS] = [{k: v for k, v in e.items() if k != "cached"}
                   for e in reproducible_events(run_dir)]
    return out


def test_stagnation_fires_on_a_flat_low_average_and_then_resets():
    flat = StagnationDetector(window=5, slope_eps=0.01, level=0.5)
    fired = [flat.update(0.0) for _ in range(12)]
    assert fired == [False] * 4 + [True] + [False] * 4 + [True] + [False] * 2
    rising = StagnationDetector(window=5, slope_eps=0.01, level=0.9)
    assert not any(rising.update(float(i % 2 or i > 3)) for i in range(10))
    high = StagnationDetector(window=5, slope_eps=0.01, level=0.5)
    assert not any(high.update(1.0) for _ in range(10))  # flat, but above the level
    # What the events report is eta_w at the moment it fired, not after the reset.
    some = StagnationDetector(window=2, slope_eps=1.0, level=0.9)
    assert [some.update(x) for x in (1.0, 0.0)] == [False, True]
    assert some.fired_eta == 0.5 and some.eta == 0.0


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
    seen = {}

    def program(next_achieved, subgoal, goal, env_return):
        seen["env_return"] = env_return
        return np.full(len(goal), program.value)

    program.value = -1.0
    agent = AgentConfig(hidden=16, layers=1, batch_size=32, warmup_episodes=1)
    cfg = TwoLevelConfig(high_future_p=0.5)
    learner = TwoLevelLearner(get_task("reach"), agent, cfg, RunContext(0, tmp_path, log=None),
                              program)
    learner.rollout()
    assert learner._high_update()[1].tolist() == [-1.0] * 32
    program.value = 0.25  # a new version: the same stored windows, the new reward
    assert learner._high_update()[1].tolist() == [0.25] * 32
    assert ((seen["env_return"] <= 0) & (seen["env_return"] >= -cfg.k)).all()


@pytest.mark.slow
def test_vgrs_refines_on_stagnation_and_replays_identically(tmp_path):
    # maze_wall: a task whose frames the critic stand-in can read (reach has no palette).
    spec = RunSpec("smoke", "maze_wall", "vgrs", 0,
                   TRIGGER + ("run.total_steps=480", "run.eval_every=240"))
    first = plan(spec, tmp_path / "a")
    manifest = execute(first)
    assert manifest["fm_models"] == {"coder": "surrogate/coder", "critic": "surrogate/critic"}
    versions = [e["version"] for e in _events(first.run_dir, "reward_version")]
    assert versions[0] == 1 and len(versions) >= 2 and versions == sorted(versions)
    stagnations = _events(first.run_dir, "stagnation")
    assert stagnations and all(s["diagnosis"].startswith("The gripper") for s in stagnations)
    # The frames the critic saw are kept, small, for the run's report: 4 per diagnosis.
    kept = sorted(p.name for p in (first.run_dir / "critic_frames").glob("*.png"))
    assert kept == sorted(f"{s['step']}_{i}.png" for s in stagnations for i in range(4))
    replay = plan(spec, tmp_path / "b")
    execute(replay, fm_mode="replay")
    assert _reproducible(replay.run_dir) == _reproducible(first.run_dir)
    assert "reward_versions/attempts.jsonl" in _reproducible(first.run_dir)
    assert not any(e["cached"] for e in _events(first.run_dir, "fm_call"))
    assert all(e["cached"] for e in _events(replay.run_dir, "fm_call"))
    keys = lambda d: [e["key"] for e in _events(d, "fm_call")]  # noqa: E731
    assert keys(replay.run_dir) == keys(first.run_dir)


@pytest.mark.slow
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


def _train_values(run_dir, name):
    rows = [r.split(",") for r in (run_dir / "train.csv").read_text().splitlines()[1:]]
    return [float(value) for _, n, value in rows if n == name]


def test_the_low_levels_own_success_is_logged_with_the_distance_it_ends_at(tmp_path):
    """subgoal_reached is the share of windows ending within subgoal_eps of their subgoal:
    with eps larger than the whole subgoal space every window reaches it, and with a tiny
    eps none does."""
    runs = {}
    for eps in ("10.0", "1e-9"):
        planned = plan(RunSpec("smoke", "reach", "hier", 0, (f"two_level.subgoal_eps={eps}",)),
                       tmp_path / eps)
        execute(planned)
        runs[eps] = planned.run_dir
    assert set(_train_values(runs["10.0"], "train/subgoal_reached")) == {1.0}
    assert set(_train_values(runs["10.0"], "train/subgoal_asked")) == {0.0}
    assert not _train_values(runs["10.0"], "train/asked_reached")  # nothing was asked
    assert set(_train_values(runs["1e-9"], "train/subgoal_reached")) == {0.0}
    assert set(_train_values(runs["1e-9"], "train/subgoal_asked")) == {1.0}
    assert set(_train_values(runs["1e-9"], "train/asked_reached")) == {0.0}
    # The gap is logged in units of the reach test (here eps): less than a metre either way.
    gaps = _train_values(runs["1e-9"], "train/subgoal_gap")
    assert len(gaps) == 2 and all(0 < g * 1e-9 < 1 for g in gaps)
    assert all(0 < g * 10.0 < 1 for g in _train_values(runs["10.0"], "train/subgoal_gap"))


def test_a_method_without_an_accepted_first_program_fails_clearly(tmp_path, monkeypatch):
    from benchmark.floor.fm import standins as surrogate

    monkeypatch.setattr(surrogate, "compose_program",
                        lambda *a, **k: "import os\ndef compute_reward(a, s, g, api):\n    "
                                        "return os.getpid()\n")
    planned = plan(RunSpec("smoke", "reach", "llm_static", 0), tmp_path)
    with pytest.raises(RunError, match="no initial reward program was accepted after 2"):
        execute(planned)
    assert len(list((planned.run_dir / "reward_versions").glob("v1_attempt*.py"))) == 3


def _hac_learner(tmp_path, test_rate):
    from methods.hac import HAC, HACConfig

    cfg = flat_config(HACConfig, hidden=16, layers=1, batch_size=512, warmup_episodes=0,
                      test_rate=test_rate)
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
    k = method.cfg.two_level.k
    assert (rewards == -k).any() and set(np.unique(rewards).tolist()) <= {-k, -1.0, 0.0}


@pytest.mark.parametrize("method", ["hier", "hac", "vgrs", "llm_static"])
def test_two_level_methods_train_with_a_demonstration(tmp_path, method):
    # One scripted demonstration used every way (cloning with the Q-filter, in the critic's
    # batch with relabelling, and episodes that start along it).
    planned = plan(RunSpec("smoke", "pick_place", method, 0,
                           ("demos.episodes=1", "demos.q_filter=true", "demos.in_critic=true",
                            "demos.relabel=true", "demos.reset_p=0.5", "run.total_steps=100")),
                   tmp_path)
    assert execute(planned)["status"] == "finished"


def test_a_propose_hook_replaces_the_high_level(tmp_path):
    # A fixed proposer (direct_vlm's planner) sets every window's subgoal, in training and
    # deployment; the high level is never trained and there is no two-MLP deployed form.
    task = get_task("maze")
    point = np.array([9.0, 0.6])  # outside the subgoal space: clipped to its bounds
    agent = AgentConfig(hidden=16, layers=1, batch_size=32, warmup_episodes=0)
    learner = TwoLevelLearner(task, agent, TwoLevelConfig(), RunContext(0, tmp_path, log=None),
                              lambda *b: b[3], TwoLevelHooks(propose=lambda obs: point))
    high = [p.detach().clone() for p in learner.high.actor.parameters()]
    episode = learner.rollout()
    losses = learner.train(episode.steps)
    clipped = np.clip(point, task.subgoal_space.low, task.subgoal_space.high)
    assert np.allclose(learner.low_buffer.goal[0, : episode.steps], clipped)
    assert losses and all(set(x) == {"low_critic"} for x in losses)
    assert all(torch.equal(a, b) for a, b in zip(high, learner.high.actor.parameters()))
    obs, _ = task.make_env().reset(seed=0)
    learner.act(obs)
    assert np.allclose(learner._deploy[1], clipped) and learner.deployed() is None


TWO_LEVEL_ONLY = ["hier", "saga", "vgrs", "llm_static", "vlm_only", "eureka", "direct_vlm"]


@pytest.mark.parametrize("method", TWO_LEVEL_ONLY)
def test_hindsight_actions_are_hacs_own_field(method):
    # The mechanism is HAC's alone, so only HAC's config has the field.
    assert "hindsight_actions" not in {f.name for f in
                                       dataclasses.fields(METHODS.get(method).Config)}
    assert METHODS.get("hac").Config().hindsight_actions is True


# The key names of a two-level learner's checkpoint, as every stored run has them.
# high_update_debt came with high_update_ratio (issue 17); a state without it still loads.
LEARNER_KEYS = ["low", "high", "low_buffer", "high_buffer", "norms", "episodes", "update_debt",
                "high_update_debt"]
HIGH_BUFFER_KEYS = ["obs", "goal", "action", "achieved", "length", "missed_test", "size",
                    "next_slot"]
METHOD_KEYS = {"hier": ["learner", "rng"], "hac": ["learner", "rng"],
               "eureka": ["learner", "rng", "reward", "stagnation", "last_failure",
                          "reflection"],
               "saga": ["learner", "rng", "disc", "disc_rng"],
               "llm_static": ["learner", "rng", "reward"],
               "vgrs": ["learner", "rng", "reward", "stagnation", "last_failure"],
               "vlm_only": ["learner", "rng", "reward", "stagnation", "last_failure"],
               "direct_vlm": ["learner", "rng", "calls", "bad_answers"]}


@pytest.mark.parametrize("method", sorted(METHOD_KEYS))
def test_checkpoints_keep_the_key_names_of_stored_runs(tmp_path, method):
    # Resuming a stored run reads its checkpoint's keys by name.
    config = METHODS.get(method).Config
    values = {"frame_size": 0} if method == "direct_vlm" else {}
    agent = METHODS.get(method)(get_task("reach"),
                                flat_config(config, hidden=16, layers=1, **values),
                                RunContext(0, tmp_path, log=None))
    state = agent.state_dict()
    assert list(state) == METHOD_KEYS[method]
    assert list(state["learner"]) == LEARNER_KEYS
    assert list(state["learner"]["high_buffer"]) == HIGH_BUFFER_KEYS


def test_a_checkpoint_in_the_stored_layout_resumes_identically(tmp_path):
    # A state written with the stored layout's names, down to the high buffer, loads into a
    # fresh method, and training then continues as the original's does.
    a = _hac_learner(tmp_path / "a", test_rate=0.5)
    learner = a.learner
    buffer = learner.high_buffer
    old = {"learner": {
        "low": learner.low.state_dict(), "high": learner.high.state_dict(),
        "low_buffer": learner.low_buffer.state_dict(),
        "high_buffer": {"obs": buffer.obs[:3], "goal": buffer.goal[:3],
                        "action": buffer.action[:3], "achieved": buffer.achieved[:3],
                        "length": buffer.length[:3], "missed_test": buffer.missed_test[:3],
                        "size": 3, "next_slot": 3},
        "norms": [n.state_dict() for n in (learner.obs_norm, learner.goal_norm,
                                           learner.sub_norm)],
        "episodes": 3, "update_debt": learner.update_debt},
        "rng": learner.rng.bit_generator.state}
    old = copy.deepcopy(old)
    b = _hac_learner(tmp_path / "b", test_rate=0.5)
    b.load_state_dict(old)
    assert np.array_equal(b.learner.high_buffer.missed_test[:3], buffer.missed_test[:3])
    torch.manual_seed(0)
    first = a.learner._high_update()[1]
    torch.manual_seed(0)
    assert np.array_equal(b.learner._high_update()[1], first)
    # Checkpoints from before subgoal testing have no flags: none of their windows missed.
    del old["learner"]["high_buffer"]["missed_test"]
    b.load_state_dict(old)
    assert not b.learner.high_buffer.missed_test.any()

