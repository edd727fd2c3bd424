"""L2R: reward parameters asked for once, the parameter parser, the composed program, replay."""

import dataclasses
import json

import numpy as np
import pytest

from benchmark.floor.errors import RunError
from benchmark.floor.fm.prompts import STAGES
from benchmark.harness.runner import RunSpec, execute, plan
from envs import TASKS, get_task
from methods import l2r
from methods.l2r import ParamsError, RewardParams, compose_reward, parse_params

pytestmark = pytest.mark.usefixtures("isolated_fm_cache")


def _events(run_dir, kind=None):
    events = [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]
    return [e for e in events if kind is None or e["kind"] == kind]


def _answer(weights, distance=0.05):
    body = json.dumps({"weights": weights, "success_distance": distance})
    return f"Parameters:\n```json\n{body}\n```"


def test_the_parameters_are_asked_for_once_before_training(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "l2r", 0), tmp_path)
    assert execute(planned)["status"] == "finished"
    calls = _events(planned.run_dir, "fm_call")
    assert [c["role"] for c in calls] == ["coder", "coder"]
    assert len(_events(planned.run_dir, "l2r_motion")) == 1
    (params,) = _events(planned.run_dir, "l2r_params")
    assert params["weights"] == {"goal_distance": 1.0, "height_error": 0.5}
    assert params["success_distance"] == 0.05 and params["target_applied"]
    attempts = _events(planned.run_dir, "reward_attempt")
    assert [a["accepted"] for a in attempts] == [True]
    assert [v["version"] for v in _events(planned.run_dir, "reward_version")] == [1]
    # Everything about the reward happened before the first environment step, though
    # ``learn`` was called twice (200 steps, an evaluation every 100).
    reward_kinds = ("fm_call", "l2r_motion", "l2r_params", "reward_attempt", "reward_version")
    assert {e["step"] for e in _events(planned.run_dir) if e["kind"] in reward_kinds} == {0}
    assert [p.name for p in (planned.run_dir / "reward_versions").glob("*.py")] == [
        "v1_attempt0.py"]
    train = (planned.run_dir / "train.csv").read_text()
    assert "train/reward_mean" in train and "train/success_rate" in train


@pytest.mark.parametrize("answer,message", [
    (_answer({"goal_distance": 1.0, "nope": 1.0}), r"unknown term names \['nope'\]; known terms"),
    (_answer({"goal_distance": 7.0}), r"weight of 'goal_distance' = 7 is outside \[0, 5\]"),
    (_answer({"goal_distance": -0.5}), r"weight of 'goal_distance' = -0.5 is outside"),
    (_answer({"goal_distance": "high"}), r"weight of 'goal_distance' must be a finite number"),
    (_answer({}, 0.5), r"success_distance = 0.5 is outside \[0.025, 0.1\]"),
    ('```json\n{"weights": {"goal_distance": 1.0,}, "success_distance": 0.05}\n```',
     "the JSON does not parse"),
    ('```json\n{"weights": {}, "success_distance": NaN}\n```', "NaN is not a number"),
    ('```json\n{"weights": {}}\n```', r"missing: \['success_distance'\]"),
    ('```json\n{"weights": [], "success_distance": 0.05}\n```', '"weights" must be an object'),
    ("I would weight the distance term highly.", "no JSON object in the answer"),
])
def test_the_parser_refuses_unusable_answers_with_clear_messages(answer, message):
    with pytest.raises(ParamsError, match=message):
        parse_params(answer, get_task("reach"))


def test_the_parser_lists_every_problem_and_leaves_out_unweighted_terms():
    task = get_task("reach")
    with pytest.raises(ParamsError, match=r"unknown term names \['x'\].*weight of 'height_error'"):
        parse_params(_answer({"x": 1, "height_error": 9}), task)
    params = parse_params(_answer({"height_error": 0.5, "goal_distance": 0}, 0.08), task)
    assert params == RewardParams({"height_error": 0.5}, 0.08)


def test_the_composed_program_gives_the_expected_rewards():
    from benchmark.floor.reward_code import compile_reward

    task = get_task("reach")
    goal = np.array([[1.3, 0.7, 0.5]] * 3)
    achieved = goal + np.array([[0.0, 0.0, 0.0], [0.07, 0.0, 0.0], [0.0, 0.0, 0.3]])
    sparse = compile_reward(compose_reward(task, RewardParams({}, 0.05)), task)
    assert sparse(achieved, goal, goal).tolist() == [0.0, -1.0, -1.0]
    wider = compile_reward(compose_reward(task, RewardParams({}, 0.1)), task)
    assert wider(achieved, goal, goal).tolist() == [0.0, 0.0, -1.0]
    dense = compile_reward(compose_reward(
        task, RewardParams({"goal_distance": 2.0, "height_error": 0.5}, 0.05)), task)
    assert np.allclose(dense(achieved, goal, goal), [0.0, -1.0 - 0.14, -1.0 - 0.6 - 0.15])


def _standin_answers_params(monkeypatch, answer) -> None:
    """Makes the offline stand-in answer L2R's parameter stage with ``answer``."""
    patched = dataclasses.replace(l2r.PARAMS, standin=answer)
    monkeypatch.setitem(STAGES._items, "l2r_params", patched)


def test_a_refused_answer_goes_back_to_the_coder_with_its_reason(tmp_path, monkeypatch):
    valid = l2r.standin_params
    _standin_answers_params(monkeypatch, lambda task, context, messages: (
        _answer({"reach_it": 1.0}) if context["attempt"] == 0 else valid(task, context,
                                                                          messages)))
    planned = plan(RunSpec("smoke", "reach", "l2r", 0), tmp_path)
    execute(planned)
    (refused,) = _events(planned.run_dir, "l2r_params_refused")
    assert "unknown term names ['reach_it']" in refused["message"]
    assert len(_events(planned.run_dir, "fm_call")) == 3
    assert _events(planned.run_dir, "l2r_params")[0]["weights"] == {"goal_distance": 1.0,
                                                                    "height_error": 0.5}


def test_a_coder_that_never_answers_usable_parameters_stops_the_run(tmp_path, monkeypatch):
    _standin_answers_params(monkeypatch, lambda task, context, messages: "no idea")
    planned = plan(RunSpec("smoke", "reach", "l2r", 0), tmp_path)
    with pytest.raises(RunError, match="no usable reward parameters after 2 repairs"):
        execute(planned)
    assert len(_events(planned.run_dir, "l2r_params_refused")) == 3


def test_the_standins_weight_only_the_terms_the_description_names():
    from benchmark.floor.fm.standins import answer

    maze = get_task("maze")
    motion = answer("surrogate/coder", "coder", [], {"task": "maze", "stage": "l2r_motion"})
    assert "door_route" in motion and "subgoal_distance" not in motion
    params = answer("surrogate/coder", "coder", [], {
        "task": "maze", "stage": "l2r_params", "description": "Follow the door_route."})
    parsed = parse_params(params, maze)
    assert parsed == RewardParams({"door_route": 0.1}, maze.success_threshold)


@pytest.mark.parametrize("name", sorted(TASKS.names()))
def test_both_stages_render_for_every_task(name):
    from methods.l2r import motion_prompt, params_prompt

    task = get_task(name)
    user = motion_prompt(task)[-1]["content"]
    assert task.instruction in user and task.standin.dense_terms[0].why in user
    user = params_prompt(task, "MOTION-TEXT")[-1]["content"]
    assert "MOTION-TEXT" in user and "success_distance" in user and "$" not in user


def test_a_replay_of_a_run_gives_identical_results(tmp_path):
    spec = RunSpec("smoke", "reach", "l2r", 0)
    first = plan(spec, tmp_path / "a")
    execute(first)
    second = plan(spec, tmp_path / "b")
    assert execute(second, fm_mode="replay")["fm_mode"] == "replay"
    replayed = _events(second.run_dir, "fm_call")
    assert len(replayed) == 2 and all(c["cached"] for c in replayed)
    assert [c["key"] for c in replayed] == [c["key"] for c in _events(first.run_dir, "fm_call")]
    for name in ("evals.csv", "train.csv"):
        assert (first.run_dir / name).read_bytes() == (second.run_dir / name).read_bytes()
    program = "reward_versions/v1_attempt0.py"  # its header's timing depends on the load
    assert (first.run_dir / program).read_bytes() == (second.run_dir / program).read_bytes()


def test_a_resumed_run_keeps_its_reward_and_asks_nothing_again(tmp_path):
    spec = RunSpec("smoke", "reach", "l2r", 1)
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
    execute(cut)  # the program is recompiled from the checkpoint, not asked for again
    assert len(_events(cut.run_dir, "fm_call")) == 2
    for name in ("evals.csv", "train.csv"):
        assert (whole.run_dir / name).read_bytes() == (cut.run_dir / name).read_bytes()
