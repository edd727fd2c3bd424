"""Models in the control loop (cap, direct_vlm) and the single-VLM refinement (vlm_only)."""

import json

import numpy as np
import pytest

from benchmark.floor.context import RunContext
from benchmark.floor.fm.gateway import FMResponse
from benchmark.floor.runlog import RunLog
from benchmark.harness.config import flat_config
from benchmark.harness.runner import RunSpec, execute, plan
from envs import get_task
from methods import get_method
from methods.core.model_in_loop import ModelAnswerError, parse_vector

TRIGGER = ("feedback.window=2", "feedback.level=1.0", "feedback.slope_eps=1.0",
           "run.total_steps=300", "run.eval_every=100")


pytestmark = pytest.mark.usefixtures("isolated_fm_cache")


def _events(run_dir, kind=None):
    events = [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]
    return [e for e in events if kind is None or e["kind"] == kind]


class ScriptedFM:
    """A gateway double that records each request and answers with fixed texts in turn."""

    def __init__(self, answers):
        self.answers, self.requests = list(answers), []

    def complete(self, role, messages, images=(), context=None, meta=None):
        self.requests.append({"role": role, "images": len(images), "context": context})
        text = self.answers[min(len(self.requests), len(self.answers)) - 1]
        return FMResponse(text, "scripted", {}, 0.5, False, "k")

    def load_state_dict(self, state):
        pass


def _method(name, task, tmp_path, fm, **cfg):
    log = RunLog(tmp_path)
    log.open(None)
    ctx = RunContext(0, tmp_path, log, fm_factory=lambda on_call: fm)
    cls = get_method(name)
    return cls(get_task(task), flat_config(cls.Config, hidden=16, layers=1, batch_size=16, **cfg)
               if name == "direct_vlm" else flat_config(cls.Config, **cfg), ctx), ctx


def test_vectors_are_read_from_the_last_fenced_block_and_refused_clearly():
    assert parse_vector("Move right.\n```json\n[0.5, -1]\n```\n", (2,)).tolist() == [0.5, -1.0]
    assert parse_vector("[1, 2, 3]", (2, 3)).tolist() == [1.0, 2.0, 3.0]
    for text, words in [("```json\n[1, 2, 3]\n```", "expected 2 numbers, got 3"),
                        ("I would move left.", "not JSON"),
                        ('```json\n{"dx": 1}\n```', "JSON list of numbers"),
                        ("```json\n[NaN, 1]\n```", "non-finite"),
                        ("```json\n[true, 1]\n```", "JSON list of numbers")]:
        with pytest.raises(ModelAnswerError, match=words):
            parse_vector(text, (2,))


def test_cap_asks_the_policy_model_at_every_step_and_replays_identically(tmp_path):
    spec = RunSpec("smoke", "maze", "cap", 0, ("run.eval_episodes=1",))
    first = plan(spec, tmp_path / "a")
    assert execute(first)["status"] == "finished"
    calls = _events(first.run_dir, "fm_call")
    steps = get_task("maze").episode_steps
    assert {c["role"] for c in calls} == {"policy"} and len(calls) == 3 * steps  # 3 evals
    assert not _events(first.run_dir, "bad_answer")
    # Evaluation is deterministic, so the later evaluations replay the first one's calls.
    assert all(c["cached"] for c in calls[steps:]) and not calls[0]["cached"]
    replay = plan(spec, tmp_path / "b")
    execute(replay, fm_mode="replay")
    assert (replay.run_dir / "evals.csv").read_bytes() == (first.run_dir / "evals.csv").read_bytes()


def test_cap_holds_still_on_an_unreadable_answer_and_counts_it(tmp_path):
    fm = ScriptedFM(["I cannot see the maze.", "```json\n[0.25, 2.0]\n```"])
    cap, ctx = _method("cap", "maze", tmp_path, fm, max_logged_errors=1)
    obs, _ = get_task("maze").make_env().reset(seed=0)
    assert cap.act(obs).tolist() == [0.0, 0.0]
    assert cap.act(obs).tolist() == [0.25, 1.0]  # clipped to the action box
    assert cap.bad_answers == 1 and fm.requests[0]["role"] == "policy"
    state = fm.requests[0]["context"]["state"]
    assert state["observation"][0] == round(float(obs["observation"][0]), 4)


def test_direct_vlm_asks_the_planner_every_k_steps_with_a_frame(tmp_path):
    task = get_task("maze")
    fm = ScriptedFM(["```json\n[1.2, 0.7]\n```", "no idea", "```json\n[9.0, 0.6]\n```"])
    method, ctx = _method("direct_vlm", "maze", tmp_path, fm, k=25, frame_size=32,
                          warmup_episodes=1)
    method.learn(10)  # one whole episode
    assert ctx.env_steps == task.episode_steps
    assert len(fm.requests) == task.episode_steps // 25
    assert all(r["role"] == "planner" and r["images"] == 1 for r in fm.requests)
    subgoals = method.learner.low_buffer.goal[0, : task.episode_steps]
    # First waypoint; the unreadable answer keeps it; the far one is clipped to the bounds.
    assert np.allclose(subgoals[0], [1.2, 0.7]) and np.allclose(subgoals[25], [1.2, 0.7])
    assert np.allclose(subgoals[50], [task.subgoal_space.high[0], 0.6])
    assert method.bad_answers == 1 and method.learner.high_buffer.size == 1


def test_direct_vlm_takes_the_subgoal_entries_of_a_full_state_waypoint(tmp_path):
    fm = ScriptedFM(["```json\n[-0.7, -0.1, 0.1, 0.2, 0.3]\n```"])
    method, _ = _method("direct_vlm", "kitchen", tmp_path, fm, frame_size=0)
    obs, _ = get_task("kitchen").make_env().reset(seed=0)
    method.act(obs)
    # The hand entries too (the reachable space), clipped to its bounds (z >= 1.2 m).
    assert method.learner._deploy[1].tolist() == [-0.7, -0.1, 0.1, 0.2, 1.2]
    assert fm.requests[0]["images"] == 0


def test_vlm_only_refines_with_one_vlm_that_sees_the_frames(tmp_path):
    # maze_wall: a task whose frames the critic stand-in can read (reach has no palette).
    planned = plan(RunSpec("smoke", "maze_wall", "vlm_only", 0,
                           TRIGGER + ("run.total_steps=480", "run.eval_every=240")), tmp_path)
    assert execute(planned)["fm_models"] == {"critic": "surrogate/critic"}
    assert {e["role"] for e in _events(planned.run_dir, "fm_call")} == {"critic"}
    versions = _events(planned.run_dir, "reward_version")
    assert versions[0]["reason"] == "initial" and len(versions) >= 2
    assert {v["reason"] for v in versions[1:]} == {"vlm_only"}
    newest = sorted((planned.run_dir / "reward_versions").glob("v*.py"))[-1].read_text()
    assert "# term:" in newest  # the refinement added a dense term
