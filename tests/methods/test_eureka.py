"""eureka: reward reflection from training statistics (methods/eureka/)."""

import json

import numpy as np
import pytest

from benchmark.floor.context import RunContext
from benchmark.floor.fm.config import FMConfig
from benchmark.floor.fm.gateway import FMResponse
from benchmark.floor.fm.prompts import render
from benchmark.floor.fm.standins import STANDIN_TASKS, answer, compose_program
from benchmark.floor.reward_code import RewardCodeError, compile_reward
from benchmark.floor.runlog import RunLog
from benchmark.harness.config import flat_config, load_profile, resolve
from benchmark.harness.runner import RunSpec, execute, plan
from envs import get_task
from methods import get_method
from methods.eureka import standin_reflection
from methods.eureka.reward_stats import (
    Reflection,
    TermStats,
    compile_terms,
    parse_table,
    recent_inputs,
    render_table,
    term_names,
    term_statistics,
)

# The trigger fires after every second episode (eta_w is always under level 1.0).
TRIGGER = ("feedback.window=2", "feedback.level=1.0", "feedback.slope_eps=1.0")

pytestmark = pytest.mark.usefixtures("isolated_fm_cache")


def _events(run_dir, kind):
    events = [json.loads(x) for x in (run_dir / "events.jsonl").read_text().splitlines()]
    return [e for e in events if e["kind"] == kind]


def _inputs(task, n=64, seed=0):
    states = task.sample_reward_inputs(n, np.random.default_rng(seed))
    return tuple(states[a] for a in task.reward_signature.array_args)


class RecordingStandIn:
    """A gateway double that answers with the offline stand-in and keeps every prompt."""

    def __init__(self):
        self.requests = []
        self.cfg = FMConfig()

    def complete(self, role, messages, images=(), context=None, meta=None):
        self.requests.append((context["stage"], messages))
        text = answer("surrogate/coder", role, messages, context)
        return FMResponse(text, "surrogate/coder", {}, 0.0, False, "k")

    def load_state_dict(self, state):
        pass


def _eureka(task, tmp_path, fm, **cfg):
    log = RunLog(tmp_path)
    log.open(None)
    ctx = RunContext(0, tmp_path, log, fm_factory=lambda on_call: fm)
    cls = get_method("eureka")
    config = flat_config(cls.Config, hidden=16, layers=1, batch_size=16, **cfg)
    return cls(get_task(task), config, ctx)


@pytest.mark.parametrize("task", ["reach", "maze", "maze_wall", "pick_place", "bin", "kitchen",
                                  "mw/reach-v3"])
def test_eureka_reflects_on_every_task(task, tmp_path):
    steps = 2 * get_task(task).episode_steps  # the trigger fires after the second episode
    # Few gradient steps and one evaluation episode keep the 500-step Meta-World run short.
    cheap = ("run.eval_episodes=1", "method.agent.update_ratio=0.02")
    planned = plan(RunSpec("smoke", task, "eureka", 0, (*TRIGGER, *cheap, f"run.total_steps="
                                                        f"{steps}", f"run.eval_every={steps}")),
                   tmp_path)
    assert execute(planned)["fm_models"] == {"coder": "surrogate/coder"}
    reflections = _events(planned.run_dir, "reward_reflection")
    assert reflections and reflections[0]["version"] == 1
    # The table has a row per term of version 1, then the total.
    v1 = next((planned.run_dir / "reward_versions").glob("v1_*.py")).read_text()
    rows = [row[0] for row in reflections[0]["terms"]]
    assert rows == [*term_names(v1, "compute_reward"), "total"]
    stagnations = _events(planned.run_dir, "stagnation")
    assert stagnations and all(e["diagnosis"] is None for e in stagnations)  # no critic
    versions = _events(planned.run_dir, "reward_version")
    assert {v["reason"] for v in versions} <= {"initial", "eureka"}
    assert len(versions) + len(_events(planned.run_dir, "reward_kept")) == 1 + len(stagnations)


def test_the_reflection_prompt_carries_the_statistics_table_and_no_frames(tmp_path):
    fm = RecordingStandIn()
    method = _eureka("reach", tmp_path, fm, window=2, level=1.0, slope_eps=1.0)
    method.learn(100)  # two episodes of 50 steps: one trigger
    stages = [stage for stage, _ in fm.requests]
    assert stages == ["initial", "eureka"] and method.reward.version == 2
    prompt = fm.requests[1][1][-1]["content"]
    assert isinstance(prompt, str)  # text only: no frames are attached
    assert "success rate: 0.00 over the last 2 training episodes (2 episodes trained with " \
           "version 1)" in prompt
    assert "reward components on 256 high-level windows" in prompt
    table = parse_table(prompt)
    terms = term_names(method.reward.sources[0], "compute_reward")
    assert [t.name for t in table.terms] == [*terms, "total"]
    success = table.terms[terms.index("term_success")]
    assert success.mean == -1.0 and success.std == 0.0  # nothing succeeded yet
    # The table covers the new version's episodes only.
    assert list(method.successes) == [] and method.version_episodes == 0


def test_the_statistics_are_drawn_with_the_seeded_stream(tmp_path):
    runs = []
    for name in ("a", "b"):
        method = _eureka("reach", tmp_path / name, RecordingStandIn())
        method.reward.initial()
        method.learner.learn_chunk(100, method._after_episode)
        runs.append(method.reflection())
    assert runs[0] == runs[1]
    inputs = recent_inputs(method.learner, 1, 8, np.random.default_rng(0))
    latest = method.learner.high_buffer.goal[(method.learner.high_buffer.next_slot - 1)]
    assert all(np.allclose(g, latest[0]) for g in inputs[2])  # the latest episode's goal


def test_the_terms_of_a_stand_in_program_sum_to_its_total():
    task = get_task("pick_place")
    terms = [t.name for t in STANDIN_TASKS.get("pick_place").standin.dense_terms]
    program = compile_reward(compose_program(task, terms, 2, "test"), task)
    variants = compile_terms(program.source, task)
    assert list(variants) == ["term_success", *(f"term_{t}" for t in terms)]
    inputs = _inputs(task)
    parts = [variants[name](*inputs) for name in variants]
    assert all(p.shape == (64,) for p in parts)
    assert np.allclose(np.sum(parts, axis=0), program(*inputs))
    rows = term_statistics(program, task, inputs)
    assert [r.name for r in rows] == [*variants, "total"]
    assert np.isclose(sum(r.mean for r in rows[:-1]), rows[-1].mean)


def test_a_scalar_term_is_broadcast_and_a_per_row_program_is_split_too():
    task = get_task("reach")
    code = ("import numpy as np\n\ndef compute_reward(achieved, subgoal, goal, api):\n"
            "    term_bonus = 0.5\n"
            "    term_distance = -float(np.linalg.norm(achieved - goal))\n"
            "    return term_bonus + term_distance\n")
    program = compile_reward(code, task)
    assert not program.batched
    variants = compile_terms(program.source, task, program.batched)
    inputs = _inputs(task, 8)
    assert np.array_equal(variants["term_bonus"](*inputs), np.full(8, 0.5))
    assert np.allclose(variants["term_bonus"](*inputs) + variants["term_distance"](*inputs),
                       program(*inputs))


def test_a_program_without_terms_gets_only_the_total():
    task = get_task("reach")
    code = ("import numpy as np\n\ndef compute_reward(achieved, subgoal, goal, api):\n"
            "    reward = -api.goal_distance(achieved, goal)\n    return reward\n")
    program = compile_reward(code, task)
    assert term_names(program.source, "compute_reward") == []
    assert compile_terms(program.source, task) == {}
    rows = term_statistics(program, task, _inputs(task))
    assert [r.name for r in rows] == ["total"] and rows[0].std > 0


def test_an_unsafe_program_is_refused_in_the_decomposition_path_too():
    task = get_task("reach")
    code = ("import os\nimport numpy as np\n\ndef compute_reward(achieved, subgoal, goal, api):\n"
            "    term_a = np.zeros(len(achieved))\n"
            "    term_b = float(len(os.listdir('.')))\n"
            "    return term_a + term_b\n")
    variants = compile_terms(code, task)
    assert list(variants) == ["term_a", "term_b"]
    for error in variants.values():
        assert isinstance(error, RewardCodeError) and error.category == "forbidden"
        assert "import of `os` is not allowed" in error.message


def _table(success, rows, version=2):
    terms = tuple(TermStats(n, *v) for n, v in rows.items())
    return render_table(Reflection(version, success, 20, 20, 256, terms))


def _ask(task_name, program, table, next_version=3):
    task = STANDIN_TASKS.get(task_name)
    messages = [{"role": "user", "content": f"Instruction: {task.instruction}\n\n```python\n"
                 f"{program}```\n\n{table}\n\nRead the statistics before you write version "
                 f"{next_version}:\n"}]
    return standin_reflection(task, {"task": task_name, "stage": "eureka"}, messages)


def test_the_stand_in_scales_down_a_dominant_term_and_keeps_the_scaling():
    task = STANDIN_TASKS.get("pick_place")
    program = compose_program(task, ["gripper_to_block", "block_to_goal"], 2)
    table = _table(0.0, {"term_success": (-1, 0, -1, -1),
                         "term_gripper_to_block": (-40.0, 3.0, -45, -35),
                         "term_block_to_goal": (-0.3, 0.05, -0.4, -0.2),
                         "total": (-41.3, 3.0, -46, -36)})
    text = _ask("pick_place", program, table)
    assert "term_gripper_to_block is more than 10 times every other varying component; " \
           "scaled by 0.01" in text
    assert "term_gripper_to_block = 0.01 * (1.0 * (-api.gripper_object_distance(achieved)))" \
           in text
    assert "Reward program version 3" in text
    # The next version adds a term and keeps the scaled line as it was.
    scaled = text.split("```python\n")[1].split("```")[0]
    table = _table(0.0, {"term_success": (-1, 0, -1, -1),
                         "term_gripper_to_block": (-0.4, 0.03, -0.45, -0.35),
                         "term_block_to_goal": (-0.3, 0.05, -0.4, -0.2),
                         "total": (-1.7, 0.06, -1.8, -1.6)})
    text = _ask("pick_place", scaled, table, 4)
    assert "term_gripper_to_block = 0.01 * (1.0 * (" in text and "term_block_height = " in text


def test_the_stand_in_adds_the_term_most_related_to_the_instruction():
    # pick_place: "Pick the block and raise it above the table" is closest to the lift term.
    task = STANDIN_TASKS.get("pick_place")
    table = _table(0.0, {"term_success": (-1, 0, -1, -1), "total": (-1, 0, -1, -1)}, 1)
    text = _ask("pick_place", compose_program(task, [], 1), table, 2)
    assert "term_success barely varies; added term 'block_height'" in text
    assert "# term: block_height" in text


def test_the_stand_in_keeps_a_program_the_statistics_do_not_fault():
    task = STANDIN_TASKS.get("reach")
    program = compose_program(task, ["goal_distance"], 2)
    table = _table(0.3, {"term_success": (-0.7, 0.45, -1, 0),
                         "term_goal_distance": (-0.1, 0.05, -0.2, 0),
                         "total": (-0.8, 0.5, -1.2, 0)})
    text = _ask("reach", program, table)
    assert "nothing in the statistics calls for a change; program kept" in text
    assert text.split("```python\n")[1].split("```")[0] == program


def test_the_table_reads_back_what_it_wrote():
    table = _table(0.25, {"term_success": (-0.75, 0.433, -1, 0), "total": (-0.75, 0.433, -1, 0)})
    back = parse_table(f"prose before\n{table}\n\nprose after 1 2 3 4")
    assert back.success_rate == 0.25 and back.window == 20 and back.samples == 256
    assert [(t.name, t.mean, t.std) for t in back.terms] == [
        ("term_success", -0.75, 0.433), ("total", -0.75, 0.433)]
    assert parse_table("no table here") is None


def test_the_eureka_prompt_renders_for_every_task_folder():
    for name in ["maze", "maze_wall", "pick_place", "bin", "kitchen", "reach", "mw/push-v3"]:
        text = render(get_task(name), "eureka", program="def f(): pass", version=1,
                      next_version=2, statistics="THE TABLE")[-1]["content"]
        assert "THE TABLE" in text and "def f(): pass" in text and "write version 2" in text
        assert "$" not in text  # every placeholder was filled


def test_a_checkpoint_holds_the_reflection_state_and_resumes_it(tmp_path):
    a = _eureka("reach", tmp_path / "a", RecordingStandIn())
    a.reward.initial()
    a.learner.learn_chunk(100, a._after_episode)
    state = a.state_dict()
    assert list(state) == ["learner", "rng", "reward", "stagnation", "last_failure",
                           "reflection"]
    b = _eureka("reach", tmp_path / "b", RecordingStandIn())
    b.load_state_dict(state)
    assert b.reflection() == a.reflection()  # same episodes, same stream: the same table


def test_quick_turns_high_level_goals_off():
    assert resolve(load_profile("quick"), "maze", "eureka").method.two_level.high_future_p == 0.0
