"""A model answer cut off at the length limit is never used as if complete (issue 15, item 1).

The live cases go through the real loopback server (tests/fm_server.py) and litellm, so the
finish reason travels the way a provider's does.
"""

import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from fm_server import FakeOpenAI

from benchmark.floor.context import RunContext
from benchmark.floor.errors import RunError
from benchmark.floor.fm import FMConfig, FMGateway
from benchmark.floor.fm.gateway import FMResponse
from benchmark.floor.fm.prompts import ask_stage
from benchmark.floor.reward_code import RewardCodeError, compile_reward
from benchmark.floor.runlog import RunLog
from benchmark.harness.config import flat_config
from benchmark.harness.runner import RunSpec, execute, plan
from envs import get_task
from methods import get_method
from methods.core.reward_repair import gateway_repairer, synthesize
from methods.core.reward_synthesis import INITIAL

RSBENCH = [sys.executable, "-m", "benchmark.cli.main"]
TASK = get_task("reach")
GOOD = (Path(__file__).resolve().parents[1] / "reward_corpus" /
        "good_batched_distance.py").read_text()
GOOD_ANSWER = f"Here it is:\n```python\n{GOOD}```\n"
# The probe: cut mid-expression (`return -d * 10.0 + 5.0 * (d < 0.05)`), yet it parses.
CUT = ("Here is the reward.\n```python\nimport numpy as np\n\n"
       "def compute_reward(achieved, subgoal, goal, api):\n"
       "    d = api.goal_distance(api.gripper_position(achieved), goal)\n    return -d * 1")
TRIGGER = ("feedback.window=2", "feedback.level=1.0", "feedback.slope_eps=1.0",
           "run.total_steps=300", "run.eval_every=100", "run.eval_episodes=1")


def _response(text, finish_reason="stop"):
    return FMResponse(text, "m", {}, 0.0, False, "k", None, finish_reason)


def _events(run_dir, kind):
    events = [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]
    return [e for e in events if e["kind"] == kind]


class ScriptedServer(FakeOpenAI):
    """The loopback server answering ``(text, finish_reason)`` pairs in turn; the last repeats."""

    def __init__(self, answers):
        super().__init__()
        self.answers = list(answers)

    def completion(self, body):
        out = super().completion(body)
        text, finish = self.answers[min(len(self.requests), len(self.answers)) - 1]
        out["choices"][0]["message"]["content"] = text
        out["choices"][0]["finish_reason"] = finish
        return out


@pytest.fixture
def server(monkeypatch):
    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    servers = []

    def start(answers):
        servers.append(ScriptedServer(answers).start())
        return servers[-1]

    yield start
    for s in servers:
        s.stop()


def _live(server, role):
    """Overrides and models of a run whose ``role`` is answered by the loopback server."""
    return (f'fm.api_base="{server.base_url}"',), ((role, "openai/m"),)


# ---------------------------------------------------------------- the repair loop


def test_a_cut_off_answer_is_refused_and_its_repair_accepted(tmp_path):
    asked = []

    def ask_repair(code: str, error: RewardCodeError) -> FMResponse:
        asked.append((code, error.category, error.message))
        return _response(GOOD_ANSWER)

    result = synthesize(_response(CUT, "length"), TASK, ask_repair, save_dir=tmp_path,
                        max_tokens=64)
    assert result.accepted and [a.accepted for a in result.attempts] == [False, True]
    assert result.attempts[0].category == "cut_off"
    assert "return -d * 1" not in result.program.source
    ((code, category, message),) = asked
    assert category == "cut_off" and "return -d * 1" in code
    assert "cut off at the length limit (fm.max_tokens=64)" in message
    assert "answer again, shorter" in message
    saved = (tmp_path / "v1_attempt0.py").read_text()
    assert "refused [cut_off]" in saved and "return -d * 1" in saved
    records = [json.loads(x) for x in (tmp_path / "attempts.jsonl").read_text().splitlines()]
    assert [r["category"] for r in records] == ["cut_off", None]


def test_the_same_answer_finished_normally_is_compiled():
    # The cut answer parses and passes the sandbox: only the finish reason refuses it.
    result = synthesize(_response(CUT), TASK, lambda code, error: pytest.fail("no repair"))
    assert result.accepted and "return -d * 1" in result.program.source


def test_every_answer_cut_off_keeps_the_previous_program(tmp_path):
    previous = compile_reward(GOOD, TASK)
    result = synthesize(_response(CUT, "length"), TASK,
                        lambda code, error: _response("I would reward the robot for", "length"),
                        previous=previous, version=2, save_dir=tmp_path)
    assert result.program is previous and result.all_cut_off
    assert [a.category for a in result.attempts] == ["cut_off"] * 3
    assert "# I would reward" in (tmp_path / "v2_attempt1.py").read_text()  # no code in it


def test_a_cut_off_answer_repaired_through_the_gateway_replays_identically(tmp_path, server):
    live = server([(CUT, "length"), (GOOD_ANSWER, "stop")])
    cfg = FMConfig(coder_model="openai/m", api_base=live.base_url, max_tokens=64)
    keys = []

    def run(mode):
        fm = FMGateway(cfg, mode, store=tmp_path / "cache", cassettes=tmp_path / "none",
                       on_call=keys.append)
        first = ask_stage(fm, INITIAL, TASK, context={"version": 1})
        return synthesize(first, TASK, gateway_repairer(fm, TASK, 1), max_tokens=64)

    recorded = run("auto")
    assert [a.category for a in recorded.attempts] == ["cut_off", None]
    assert keys[0]["cut_off"] and "cut_off" not in keys[1]
    repair = live.requests[1]["messages"][-1]["content"]
    assert "(cut_off): your answer was cut off at the length limit (fm.max_tokens=64)" in repair
    replayed = run("replay")
    assert len(live.requests) == 2  # the replay asked the server nothing
    assert [k["key"] for k in keys[2:]] == [k["key"] for k in keys[:2]]
    same = lambda a: (a.text, a.code, a.category, a.accepted)  # noqa: E731 (not timings)
    assert [same(a) for a in replayed.attempts] == [same(a) for a in recorded.attempts]


# ---------------------------------------------------------------- runs


def test_a_run_whose_every_answer_is_cut_off_fails_and_says_so(tmp_path, server):
    live = server([(CUT, "length")])
    env = {**os.environ, "RSBENCH_FM_CACHE": str(tmp_path / "cache"),
           "RSBENCH_CASSETTES": str(tmp_path / "cassettes"), "OPENAI_API_KEY": "test-key"}
    out = subprocess.run(
        [*RSBENCH, "run", "--task", "reach", "--method", "llm_static", "--profile", "smoke",
         "--coder-model", "openai/m", "--set", f'fm.api_base="{live.base_url}"',
         "--set", "run.total_steps=20", "--results", str(tmp_path / "runs"),
         "--progress", "none"], capture_output=True, text=True, env=env, timeout=300)
    assert out.returncode == 1, out.stderr
    assert ("every one of the 3 answers was cut off at the length limit (fm.max_tokens=1024); "
            "raise it with --set fm.max_tokens=2048") in out.stderr
    assert "Traceback" not in out.stderr
    # The cut answer went back through the repair prompt (the second repair repeats the
    # first one's request, so the cache may answer it).
    assert len(live.requests) >= 2
    assert "(cut_off): your answer was cut off" in live.requests[1]["messages"][-1]["content"]
    (run_dir,) = (tmp_path / "runs").glob("smoke/reach/llm_static/seed*")
    assert not _events(run_dir, "reward_version")  # nothing cut was accepted as v1
    attempts = [json.loads(x) for x in
                (run_dir / "reward_versions" / "attempts.jsonl").read_text().splitlines()]
    assert [(a["category"], a["accepted"]) for a in attempts] == [("cut_off", False)] * 3
    assert json.loads((run_dir / "manifest.json").read_text())["status"] == "failed"


@pytest.mark.usefixtures("isolated_fm_cache")
def test_a_cut_off_critic_diagnosis_asks_for_no_refinement(tmp_path, server):
    live = server([("The gripper stopped short of the goal because", "length")])
    overrides, models = _live(live, "critic")
    planned = plan(RunSpec("smoke", "reach", "vgrs", 0, TRIGGER + overrides, models), tmp_path)
    assert execute(planned)["status"] == "finished"
    stagnations = _events(planned.run_dir, "stagnation")
    assert stagnations and len(live.requests) == len(stagnations)
    for event in stagnations:
        assert event["diagnosis"] is None and not event["accepted"]
        assert "critic's answer was cut off at the length limit" in event["skipped"]
    assert [v["reason"] for v in _events(planned.run_dir, "reward_version")] == ["initial"]
    coder = [c for c in _events(planned.run_dir, "fm_call") if c["role"] == "coder"]
    assert len(coder) == 1  # version 1 only: the coder was never asked to refine


@pytest.mark.usefixtures("isolated_fm_cache")
def test_a_refinement_whose_answers_are_all_cut_off_keeps_the_previous_version(tmp_path,
                                                                              server):
    live = server([(GOOD_ANSWER, "stop"), (CUT, "length")])  # vlm_only's one VLM writes v1
    overrides, models = _live(live, "critic")
    planned = plan(RunSpec("smoke", "reach", "vlm_only", 0, TRIGGER + overrides, models),
                   tmp_path)
    assert execute(planned)["status"] == "finished"
    assert [v["version"] for v in _events(planned.run_dir, "reward_version")] == [1]
    kept = _events(planned.run_dir, "reward_kept")
    assert kept and all(k["version"] == 1 for k in kept)
    assert "every one of the 3 answers was cut off" in kept[0]["reason"]
    refused = [a for a in _events(planned.run_dir, "reward_attempt") if a["version"] == 2]
    assert [a["category"] for a in refused[:3]] == ["cut_off"] * 3


MOTION = ("Move to the goal (term: goal_distance).", "stop")
PARAMS = '```json\n{"weights": {"goal_distance": 1.0}, "success_distance": 0.05}\n```'


@pytest.mark.usefixtures("isolated_fm_cache")
def test_l2r_sends_cut_off_parameters_back_to_the_coder(tmp_path, server):
    live = server([MOTION, (PARAMS, "length"), (PARAMS, "stop")])
    overrides, models = _live(live, "coder")
    planned = plan(RunSpec("smoke", "reach", "l2r", 0, overrides, models), tmp_path)
    assert execute(planned)["status"] == "finished"
    (refused,) = _events(planned.run_dir, "l2r_params_refused")
    assert "cut off at the length limit (fm.max_tokens=1024)" in refused["message"]
    assert "These parameters were refused: your answer was cut off" in \
        live.requests[2]["messages"][-1]["content"]
    assert _events(planned.run_dir, "l2r_params")[0]["weights"] == {"goal_distance": 1.0}


@pytest.mark.usefixtures("isolated_fm_cache")
def test_l2r_fails_when_every_parameter_answer_is_cut_off(tmp_path, server):
    live = server([MOTION, (PARAMS, "length")])
    overrides, models = _live(live, "coder")
    planned = plan(RunSpec("smoke", "reach", "l2r", 0, overrides, models), tmp_path)
    with pytest.raises(RunError, match=r"no usable reward parameters: every one of the 3 "
                                       r"answers was cut off .*--set fm.max_tokens=2048"):
        execute(planned)


@pytest.mark.usefixtures("isolated_fm_cache")
def test_l2r_fails_on_a_cut_off_motion_description(tmp_path, server):
    live = server([("1. Move the gripper towards", "length")])
    overrides, models = _live(live, "coder")
    planned = plan(RunSpec("smoke", "reach", "l2r", 0, overrides, models), tmp_path)
    with pytest.raises(RunError, match=r"no motion description: the answer was cut off at "
                                       r"the length limit \(fm.max_tokens=1024\)"):
        execute(planned)
    assert len(live.requests) == 1


# ---------------------------------------------------------------- models in the control loop


def _method(name, task, tmp_path, live, role, **cfg):
    fm_cfg = FMConfig(**{f"{role}_model": "openai/m"}, api_base=live.base_url, max_tokens=32)
    log = RunLog(tmp_path)
    log.open(None)
    ctx = RunContext(0, tmp_path, log, fm_factory=lambda on_call: FMGateway(
        fm_cfg, "auto", store=tmp_path / "cache", cassettes=tmp_path / "none", on_call=on_call))
    cls = get_method(name)
    return cls(get_task(task), flat_config(cls.Config, **cfg), ctx), log


def test_cap_holds_still_on_a_cut_off_action(tmp_path, server):
    # The list reads as complete, but the model said it was cut: it may have lost entries.
    live = server([("```json\n[0.25, 0.5]\n```", "length")])
    cap, log = _method("cap", "maze", tmp_path, live, "policy")
    obs, _ = get_task("maze").make_env().reset(seed=0)
    assert cap.act(obs).tolist() == [0.0, 0.0] and cap.bad_answers == 1
    log.close()
    (bad,) = _events(tmp_path, "bad_answer")
    assert "cut off at the length limit (fm.max_tokens=32)" in bad["error"]


def test_direct_vlm_keeps_its_waypoint_on_a_cut_off_plan(tmp_path, server):
    live = server([("```json\n[1.2, 0.7]\n```", "length")])
    method, _ = _method("direct_vlm", "maze", tmp_path, live, "planner", hidden=16, layers=1,
                        batch_size=16, frame_size=0)
    obs, _ = get_task("maze").make_env().reset(seed=0)
    waypoint = method._waypoint(obs)
    assert np.allclose(waypoint, method.sub.project(obs["achieved_goal"]))
    assert method.bad_answers == 1 and len(live.requests) == 1
