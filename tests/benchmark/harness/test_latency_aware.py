"""Latency-aware evaluation (``run.latency_aware``, issue 16): a model in the control loop
holds its last answer while a call is in flight."""

import csv
import json
import math
import sys

import numpy as np
import pytest
from waiting import run_command

from benchmark.floor.context import RunContext
from benchmark.floor.errors import ConfigError
from benchmark.floor.fm.config import FMConfig
from benchmark.floor.fm.gateway import FMGateway
from benchmark.floor.runlog import RunLog, read_events
from benchmark.harness.config import load_profile, resolve
from benchmark.harness.evaluation import control_period_s
from benchmark.harness.results import final_success, load_manifests, load_results, markdown_table
from benchmark.harness.runner import RunSpec, execute, plan, run_id
from envs import get_task
from methods import get_method
from methods.core.model_in_loop import ControlAnswer, HeldAnswers, LatencyClock

pytestmark = pytest.mark.usefixtures("isolated_fm_cache")

TINY = ("run.total_steps=0", "run.eval_episodes=2")


def _evals(run_dir):
    with open(run_dir / "evals.csv") as f:
        return list(csv.DictReader(f))


def _run(tmp_path, name, task, method, *overrides):
    planned = plan(RunSpec("smoke", task, method, 0, overrides), out=tmp_path / name)
    assert execute(planned, fm_mode="auto")["status"] == "finished"
    return planned.run_dir


def test_latency_aware_changes_caps_success_on_pick_place_and_leaves_sacs_unchanged(tmp_path):
    plain = _run(tmp_path, "cap", "pick_place", "cap", *TINY)
    held = _run(tmp_path, "cap_held", "pick_place", "cap", *TINY, "run.latency_aware=true")
    (row,), (held_row,) = _evals(plain), _evals(held)
    assert "latency_aware_success" not in row
    # The ordinary protocol is unchanged; the scripted controller, 1 s late, no longer lifts
    # the block in a 50-step (2 s) episode.
    assert held_row["success_rate"] == row["success_rate"] == "1.0"
    assert held_row["latency_aware_success"] == "0.0"
    manifest = json.loads((held / "manifest.json").read_text())
    assert manifest["final"]["latency_aware_success"] == 0.0
    (event,) = [json.loads(x) for x in (held / "events.jsonl").read_text().splitlines()
                if '"latency_aware_eval"' in x]
    assert event["held_steps_median"] == 25 and event["control_period_s"] == 0.04

    sac = ("run.total_steps=100", "run.eval_every=100", "run.eval_episodes=1")
    off = _run(tmp_path, "sac", "pick_place", "sac", *sac)
    on = _run(tmp_path, "sac_held", "pick_place", "sac", *sac, "run.latency_aware=true")
    for name in ("evals.csv", "train.csv"):
        assert (on / name).read_bytes() == (off / name).read_bytes(), name
    assert _untimed_events(on) == _untimed_events(off)


def test_the_results_table_shows_both_successes_and_names_the_scripted_stand_in(tmp_path):
    run = _run(tmp_path, "cap_held", "pick_place", "cap", *TINY, "run.latency_aware=true")
    table = final_success(load_results(run), load_manifests(run))
    assert table["latency_aware"].tolist() == [0.0] and table["mean"].tolist() == [1.0]
    text = markdown_table(table)
    assert "latency-aware success (%)" in text.splitlines()[0]
    assert "| cap (scripted stand-in) | 100.0 | - | - | 1 | 0: 100 | 0.0 |" in text


def _answer(vector, latency_s, standin=False):
    return ControlAnswer(np.array([vector], dtype=float), latency_s, False, standin)


def test_a_call_is_in_flight_for_ceil_latency_over_the_control_period():
    clock = LatencyClock(control_period_s=0.04, standin_latency_s=1.0)
    assert clock.held_steps(_answer(0, 0.1)) == 3  # 2.5 periods
    assert clock.held_steps(_answer(0, 0.08)) == 2  # exactly 2, not 3 from float noise
    assert clock.held_steps(_answer(0, 0.0)) == 0
    assert clock.held_steps(_answer(0, 1e-4, standin=True)) == 25  # the stand-in's 1 s
    asked = []

    def ask(obs):
        asked.append(obs)
        return _answer(10 * len(asked), 0.1)

    held = HeldAnswers(clock, 1, idle=lambda obs: np.array([-1.0]))
    applied = [float(held.step(t, ask)[0]) for t in range(8)]
    # Asked at steps 0, 3 and 6; each answer is applied from 3 steps after it was asked.
    assert asked == [0, 3, 6] and held.held == [3, 3, 3]
    assert applied == [-1, -1, -1, 10, 10, 10, 20, 20]
    held.reset()
    assert float(held.step(0, ask)[0]) == -1  # a new episode holds still again

    every = HeldAnswers(clock, 4, idle=lambda obs: np.array([-1.0]))
    asked.clear()
    [every.step(t, ask) for t in range(9)]
    assert asked == [0, 4, 8]  # a planner's window of 4 steps is longer than the latency


def test_zero_latency_is_the_ordinary_protocol(tmp_path):
    ordinary = _run(tmp_path, "a", "maze", "cap", "run.total_steps=0", "run.eval_episodes=1")
    zero = _run(tmp_path, "b", "maze", "cap", "run.total_steps=0", "run.eval_episodes=1",
                "run.latency_aware=true", "fm.standin_latency_s=0")
    (row,), (held,) = _evals(ordinary), _evals(zero)
    assert held["latency_aware_success"] == row["success_rate"] == held["success_rate"]


def test_a_live_models_recorded_latency_is_used_not_the_stand_ins(tmp_path, server):
    server.answer, server.delay_s = "```json\n[0.5, 0.0]\n```", 0.05
    cfg = FMConfig(policy_model="openai/m", api_base=server.base_url, standin_latency_s=1.0)
    log = RunLog(tmp_path)
    log.open(None)
    ctx = RunContext(0, tmp_path, log, fm_factory=lambda on_call: FMGateway(
        cfg, "auto", store=tmp_path / "cache", cassettes=tmp_path / "none", on_call=on_call))
    task = get_task("maze")
    cap = get_method("cap")(task, get_method("cap").Config(), ctx)
    env = task.make_env()
    held = cap.hold_for_latency(LatencyClock(control_period_s(env), cfg.standin_latency_s))
    obs, _ = env.reset(seed=0)
    cap.reset_episode()
    for _ in range(95):  # within one episode; the first call also pays litellm's import
        obs, *_ = env.step(cap.act(obs))
        if len(held.held) == 4:
            break
    log.close()
    # Each answer's latency as the cache recorded it, from the run's fm_call events.
    recorded = [e["latency_s"] for e in read_events(tmp_path, "fm_call")]
    # Under load a call can take long enough that fewer than four fit in the episode.
    assert len(recorded) == len(held.held) >= 2 and min(recorded) >= 0.05
    assert held.held == [math.ceil(round(x / 0.04, 9)) for x in recorded]
    assert max(held.held) < 25  # not the stand-in's 1 s
    assert cap.hold_for_latency(None) is None and cap.held is None


def test_direct_vlm_holds_its_waypoint_while_the_planner_thinks(tmp_path):
    run = _run(tmp_path, "dv", "maze", "direct_vlm", "run.total_steps=0",
               "run.eval_episodes=1", "run.latency_aware=true")
    (row,) = _evals(run)
    assert "latency_aware_success" in row
    (event,) = [json.loads(x) for x in (run / "events.jsonl").read_text().splitlines()
                if '"latency_aware_eval"' in x]
    steps = get_task("maze").episode_steps
    # One call per 25 steps (the stand-in's 1 s), not one per k = 10.
    assert event["held_steps_median"] == 25 and event["calls"] == math.ceil(steps / 25)


def test_every_task_has_a_control_period():
    for name, dt in [("pick_place", 0.04), ("maze", 0.04), ("kitchen", 0.08),
                     ("mw/reach-v3", 0.0125)]:
        env = get_task(name).make_env()
        try:
            assert control_period_s(env) == pytest.approx(dt), name
        finally:
            env.close()


def test_run_ids_change_only_when_the_new_settings_leave_their_defaults():
    profile = load_profile("smoke")

    def rid(method, *overrides):
        return run_id("smoke", "maze", method, 0, resolve(profile, "maze", method, overrides))

    assert rid("cap", "run.latency_aware=false", "fm.standin_latency_s=1.0") == rid("cap")
    assert rid("cap", "run.latency_aware=true") != rid("cap")
    assert rid("cap", "fm.standin_latency_s=0.5") != rid("cap")
    assert rid("sac", "fm.standin_latency_s=0.5") == rid("sac")  # no model in its loop


def test_a_negative_standin_latency_is_refused(tmp_path):
    with pytest.raises(ConfigError, match=r"fm.standin_latency_s = -0.5 is out of range: it "
                                          r"must be >= 0 \(Seconds an offline stand-in"):
        resolve(load_profile("smoke"), "maze", "cap", ("fm.standin_latency_s=-0.5",))
    with pytest.raises(ValueError, match="standin_latency_s"):
        FMConfig(standin_latency_s=-1.0)
    out = tmp_path / "run"
    done = run_command([sys.executable, "-m", "benchmark.cli.main", "run", "--task", "maze",
                        "--method", "cap", "--profile", "smoke", "--set",
                        "fm.standin_latency_s=-1", "--out", str(out)],
                       "rsbench run refusing a negative latency")
    assert done.returncode == 2 and "fm.standin_latency_s = -1 is out of range" in done.stderr
    assert "Traceback" not in done.stderr and not out.exists()


def test_every_method_asking_a_control_role_is_evaluated_latency_aware():
    from methods import METHODS
    from methods.base import Method

    for name in METHODS.names():
        cls = METHODS.get(name)
        in_loop = bool({"policy", "planner"} & set(cls.fm_roles))
        assert cls.model_in_loop == in_loop, name
        assert (cls.hold_for_latency is not Method.hold_for_latency) == in_loop, name


def _untimed_events(run):
    """A run's events without the measured seconds of its ``timing`` events."""
    events = [json.loads(x) for x in (run / "events.jsonl").read_text().splitlines()]
    return [e if e["kind"] != "timing" else (e["step"], e["attempt"]) for e in events]
