"""The offline stand-ins see what the models they replace see (DESIGN.md, "Offline stand-ins").

The critic stand-in's answer is a function of the frames and the prompt alone; the coder
stand-in writes version 1 from the instruction and refines from what a diagnosis says.
"""

from __future__ import annotations

import numpy as np
import pytest

import envs  # noqa: F401  (registers the tasks with the stand-ins)
import methods  # noqa: F401  (declares the prompt stages)
from benchmark.floor.fm.config import FMConfig
from benchmark.floor.fm.gateway import FMGateway
from benchmark.floor.fm.prompts import render
from benchmark.floor.fm.request import to_png
from benchmark.floor.fm.standins import TERM_MARK, called_for, compose_program, initial_terms
from envs.base import get_task, record_episode

# Its module-scoped fixtures are built once: under --dist loadgroup the module runs in one worker.
pytestmark = pytest.mark.xdist_group("standins")


@pytest.fixture(scope="module")
def maze_wall():
    return get_task("maze_wall")


@pytest.fixture(scope="module")
def failures(maze_wall):
    """Frames of two different failed maze_wall episodes: random actions, and a gripper that
    never moves."""
    still = np.zeros(2, dtype=np.float32)
    random = record_episode(maze_wall, None, maze_wall.eval_seeds(1)[0], n_frames=4)
    idle = record_episode(maze_wall, lambda obs: still, maze_wall.eval_seeds(1)[0], n_frames=4)
    assert not random.success and not idle.success
    return [to_png(f) for f in random.frames], [to_png(f) for f in idle.frames]


def _critic(gateway, task, frames, context):
    messages = render(task, "critic", n_frames=len(frames))
    return gateway.complete("critic", messages, frames, context={"task": task.name,
                                                                 "stage": "critic", **context})


def test_the_critic_answers_from_the_frames_alone(tmp_path, maze_wall, failures):
    """Same frames with two different privileged summaries: the same diagnosis (the keys
    differ, so both are real stand-in calls); two different failures: different ones."""
    gateway = FMGateway(FMConfig(), "auto", store=tmp_path / "c", cassettes=tmp_path / "none")
    random, idle = failures
    one = _critic(gateway, maze_wall, random, {"summary": {"end_cell": [0, 4]}})
    two = _critic(gateway, maze_wall, random, {"summary": {"end_cell": [9, 9],
                                                           "success": True}})
    assert one.key != two.key and not one.cached and not two.cached
    assert one.text == two.text
    other = _critic(gateway, maze_wall, idle, {})
    assert other.text != one.text
    assert "barely moved" in other.text and "barely moved" not in one.text
    assert "stayed above the horizontal wall" in one.text


def test_the_critic_says_so_when_it_knows_no_colours(tmp_path):
    task = get_task("reach")  # no palette was measured for reach's camera
    gateway = FMGateway(FMConfig(), "off", store=tmp_path / "c", cassettes=tmp_path / "none")
    frame = np.zeros((32, 32, 3), dtype=np.uint8)
    answer = _critic(gateway, task, [to_png(frame)], {})
    assert "nothing in the frames could be recognised" in answer.text.lower()


def test_the_critic_prompt_states_the_scene_colours(maze_wall):
    text = render(maze_wall, "critic", n_frames=4)[-1]["content"]
    assert "the goal marker is a bright green disc" in text


@pytest.mark.parametrize("name, expected", [
    ("maze", {"goal_distance"}), ("maze_wall", {"goal_distance"}),
    ("pick_place", {"gripper_to_block", "block_height"}), ("bin", {"gripper_to_block",
                                                                  "block_to_bin"}),
    ("kitchen", {"door_progress", "knob_progress"}), ("reach", {"goal_distance"}),
    ("mw/pick-place-v3", {"goal_distance"})])
def test_version_one_has_the_terms_the_instruction_asks_for(name, expected):
    assert set(initial_terms(get_task(name))) == expected


def test_a_refinement_adds_what_the_diagnosis_calls_for_in_no_fixed_order(maze_wall):
    wall = ("The gripper ended above and left of the goal marker (far from it, 53% of the frame "
            "away). The gripper stayed above the horizontal wall.")
    assert called_for(maze_wall, wall, ["goal_distance"]) == ["door_route"]
    # Only the last term of the knowledge is called for: no curriculum puts it last.
    idle = "The gripper barely moved. The gripper ended on the goal marker (at it, 2% away)."
    assert called_for(maze_wall, idle, []) == ["subgoal_distance"]
    assert called_for(maze_wall, "Nothing in the frames could be recognised.", []) == []


def test_a_diagnosis_that_calls_for_nothing_new_leaves_the_program_unchanged(tmp_path,
                                                                             maze_wall):
    gateway = FMGateway(FMConfig(), "off", store=tmp_path / "c", cassettes=tmp_path / "none")
    program = compose_program(maze_wall, ["goal_distance"], 1)
    for diagnosis, changed in (("The gripper ended right of the goal marker (near it, 9% of "
                                "the frame away).", False),
                               ("The gripper stayed above the horizontal wall.", True)):
        messages = render(maze_wall, "refine", program=program, version=1, next_version=2,
                          diagnosis=diagnosis)
        answer = gateway.complete("coder", messages, context={
            "task": maze_wall.name, "stage": "refine", "version": 2, "program": program,
            "diagnosis": diagnosis})
        code = answer.text.split("```python\n", 1)[1].split("```", 1)[0]
        assert (code.strip() != program.strip()) is changed
        assert TERM_MARK.findall(code) == (["goal_distance", "door_route"] if changed
                                           else ["goal_distance"])


def test_the_stand_in_coder_reads_only_what_its_prompt_states(maze_wall):
    """The refine context's values (the program, the diagnosis) are in the prompt's text."""
    program = compose_program(maze_wall, ["goal_distance"], 1)
    diagnosis = "The gripper stayed above the horizontal wall."
    text = render(maze_wall, "refine", program=program.strip(), version=1, next_version=2,
                  diagnosis=diagnosis)[-1]["content"]
    assert program.strip() in text and diagnosis in text


def test_an_answer_that_repeats_the_program_makes_no_new_version(tmp_path, maze_wall):
    """The method side of "the program does not change": no version 2, no file for it, and a
    reward_kept event that says why."""
    import json

    from benchmark.floor.context import RunContext
    from benchmark.floor.runlog import RunLog
    from methods.core.reward_synthesis import RewardSynthesizer

    log = RunLog(tmp_path)
    log.open(None)
    ctx = RunContext(0, tmp_path, log, fm_factory=lambda on_call: FMGateway(
        FMConfig(), "auto", store=tmp_path / "c", cassettes=tmp_path / "none",
        on_call=on_call))
    reward = RewardSynthesizer(maze_wall, ctx, max_repairs=2)
    reward.initial()
    assert not reward.refine("The gripper ended right of the goal marker (near it, 9% of the "
                             "frame away).")
    assert reward.refine("The gripper stayed above the horizontal wall.")
    log.close()
    assert reward.version == 2 and "door_route" in reward.sources[-1]
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    kept = [e for e in events if e["kind"] == "reward_kept"]
    assert [e["reason"] for e in kept] == ["the answer repeats version 1"]
    assert sorted(p.name for p in (tmp_path / "reward_versions").glob("v*.py")) == [
        "v1_attempt0.py", "v2_attempt0.py"]


def test_a_program_that_differs_only_in_docstring_and_comments_is_a_repeat(maze_wall):
    from methods.core.reward_synthesis import _repeats

    current = compose_program(maze_wall, ["goal_distance"], 1)
    renamed = compose_program(maze_wall, ["goal_distance"], 2, notes="a new comment")
    assert renamed != current
    answer = lambda code: f"Here it is.\n\n```python\n{code}```\n"  # noqa: E731
    assert _repeats(answer(renamed), current, maze_wall)
    changed = compose_program(maze_wall, ["goal_distance", "door_route"], 2)
    assert not _repeats(answer(changed), current, maze_wall)
    assert not _repeats("no code at all", current, maze_wall)


def test_a_repair_that_writes_the_current_program_again_makes_no_new_version(tmp_path,
                                                                            maze_wall):
    """A refinement whose answer fails the sandbox and whose repair is the current program
    again (a new docstring only) keeps version 1: no phantom version."""
    import json

    from benchmark.floor.context import RunContext
    from benchmark.floor.fm.gateway import FMResponse
    from benchmark.floor.runlog import RunLog
    from methods.core.reward_synthesis import RewardSynthesizer

    v1 = compose_program(maze_wall, ["goal_distance"], 1)
    answers = [v1, v1.replace("return term_success", "return (term_success"),
               compose_program(maze_wall, ["goal_distance"], 2, notes="repaired")]

    class Scripted:
        cfg = FMConfig()

        def complete(self, role, messages, images=(), context=None, meta=None, sample=0):
            return FMResponse(f"```python\n{answers.pop(0)}```\n", "scripted", {}, 0.0, False,
                              "k")

        def load_state_dict(self, state):
            pass

    log = RunLog(tmp_path)
    log.open(None)
    reward = RewardSynthesizer(maze_wall, RunContext(0, tmp_path, log,
                                                     fm_factory=lambda on_call: Scripted()), 2)
    reward.initial()
    assert not reward.refine("The gripper stayed above the horizontal wall.")
    log.close()
    assert reward.version == 1 and not answers
    events = [json.loads(line) for line in (tmp_path / "events.jsonl").read_text().splitlines()]
    assert [e["reason"] for e in events if e["kind"] == "reward_kept"] == [
        "the repaired answer repeats version 1"]


# ----- the stages describe themselves -----------------------------------------------------

def _placeholders(path) -> set[str]:
    import re

    return set(re.findall(r"\$(\w+)", path.read_text(encoding="utf-8")))


def test_every_stage_declares_what_its_template_needs():
    """A stage's needs (frames, program, state, other values) are the placeholders of its
    template in every task's prompt folder, beyond the ones every template may use."""
    from benchmark.floor.fm.prompts import PROMPT_DIR, base_vars
    from benchmark.floor.fm.stages import PROGRAM_VALUES, STAGES

    base = set(base_vars(get_task("maze")))
    folders = [d for d in sorted(PROMPT_DIR.iterdir()) if d.is_dir() and (d / "critic.md")
               .is_file()]
    assert len(folders) >= 7
    for name in STAGES:
        stage = STAGES.get(name)
        for folder in folders:
            used = _placeholders(folder / f"{name}.md") - base
            where = f"{folder.name}/{name}.md"
            assert ("n_frames" in used) == stage.frames, where
            assert bool(used & {"program", "code"}) == stage.program, where
            assert ("state" in used) == stage.state, where
            rest = used - set(PROGRAM_VALUES) - {"n_frames", "state"}
            assert rest == set(stage.values), where


def test_every_stage_has_a_standin_and_one_writes_version_one():
    from benchmark.floor.fm.stages import STAGES, version_one_stage

    assert len(STAGES) >= 10
    assert all(STAGES.get(name).standin is not None for name in STAGES)
    first = version_one_stage()
    assert first.code and not (first.program or first.frames or first.state or first.values)


def test_the_standins_answer_what_the_stage_declares_and_refuse_an_undeclared_one(
        monkeypatch):
    """Which stand-in answers is the stage's declaration, not the role that asks."""
    from benchmark.floor.fm.errors import FMError
    from benchmark.floor.fm.stages import STAGES, PromptStage
    from benchmark.floor.fm.standins import answer

    monkeypatch.setitem(STAGES._items, "echo_stage",
                        PromptStage("echo_stage", "critic", lambda task, ctx, msgs: task.name))
    context = {"task": "reach", "stage": "echo_stage"}
    assert answer("surrogate/coder", "coder", [], context) == "reach"
    with pytest.raises(FMError, match="knows no prompt stage 'no_such_stage'"):
        answer("surrogate/coder", "coder", [], {**context, "stage": "no_such_stage"})
    monkeypatch.setitem(STAGES._items, "live_only", PromptStage("live_only", "coder"))
    with pytest.raises(FMError, match="'live_only' declares no offline stand-in"):
        answer("surrogate/coder", "coder", [], {**context, "stage": "live_only"})


def test_no_stage_name_is_written_outside_the_file_that_declares_it():
    """One fact, one place (STYLE.md rule 12): code names a stage through its declaration.
    Names that are also a role's or a method's are left out: the word is theirs too."""
    import re
    from pathlib import Path

    from benchmark.floor.fm.request import ROLES
    from benchmark.floor.fm.stages import STAGES
    from methods import METHODS

    root = Path(__file__).resolve().parents[3]
    files = [p for d in ("benchmark", "methods") for p in sorted((root / d).rglob("*.py"))]
    texts = {p: p.read_text(encoding="utf-8") for p in files}
    names = [n for n in STAGES if n not in ROLES and n not in METHODS]
    assert names
    for name in names:
        declaring = [p for p, t in texts.items() if f'declare_stage("{name}"' in t]
        assert len(declaring) == 1, name
        quoted = re.compile(rf"""["']{re.escape(name)}["']""")
        elsewhere = [str(p.relative_to(root)) for p, t in texts.items()
                     if p not in declaring and quoted.search(t)]
        assert not elsewhere, f"stage '{name}' is named in {elsewhere}"
