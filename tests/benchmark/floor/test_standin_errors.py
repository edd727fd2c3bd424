"""fm.standin_error_rate: the coder stand-in writes the failure kinds the VGRS paper reports
into its programs, decided by the request key, and the repair loop meets them."""

from __future__ import annotations

import collections

import pytest

import envs  # noqa: F401  (registers the tasks with the stand-ins)
import methods  # noqa: F401  (declares the prompt stages)
from benchmark.floor.fm.config import FMConfig
from benchmark.floor.fm.gateway import FMGateway
from benchmark.floor.fm.standins import FAILURE_KINDS, compose_program, inject_failure
from benchmark.floor.reward_code import RewardCodeError, compile_reward
from benchmark.harness.results import describe_models
from envs.base import get_task

ANSWER = "Stand-in coder: x.\n\n```python\n{}```\n"


def _kind(task, text: str) -> str | None:
    """Which refusal category the sandbox gives the answer's program (None: accepted)."""
    try:
        compile_reward(text, task)
    except RewardCodeError as exc:
        return exc.category
    return None


def test_every_failure_kind_is_refused_by_the_sandbox():
    task = get_task("maze_wall")
    text = ANSWER.format(compose_program(task, ["goal_distance"], 2))
    assert _kind(task, text) is None
    seen = collections.defaultdict(set)
    for i in range(24):  # the keys' kinds cover all four
        broken = inject_failure(text, f"key{i}", 1.0)
        assert broken != text and broken == inject_failure(text, f"key{i}", 1.0)
        seen[_kind(task, broken)].add(i)
    assert None not in seen  # every injected failure is caught
    assert set(seen) == {"syntax", "forbidden", "shape", "non_finite"}, set(seen)
    assert len(FAILURE_KINDS) == 4


def test_the_rate_decides_how_many_answers_fail():
    text = ANSWER.format(compose_program(get_task("maze"), [], 1))
    assert all(inject_failure(text, f"k{i}", 0.0) == text for i in range(50))
    failed = sum(inject_failure(text, f"k{i}", 0.25) != text for i in range(800))
    assert 150 < failed < 250
    assert inject_failure("no code here", "k", 1.0) == "no code here"


def test_a_run_config_with_errors_keys_and_labels_its_answers(tmp_path):
    ctx = {"task": "maze", "stage": "initial", "version": 1}

    def ask(rate):
        gw = FMGateway(FMConfig(standin_error_rate=rate), "auto", store=tmp_path / str(rate),
                       cassettes=tmp_path / "none")
        return gw.complete("coder", [{"role": "user", "content": "write"}], context=ctx)

    clean, broken = ask(0.0), ask(1.0)
    assert clean.key != broken.key and clean.text != broken.text
    critic = {"task": "maze", "stage": "critic"}  # a diagnosis is not a program
    gw = FMGateway(FMConfig(standin_error_rate=1.0), "off")
    assert "```python" not in gw.complete("critic", [{"role": "user", "content": "x"}],
                                          context=critic).text
    label = describe_models({"coder": "surrogate/coder", "critic": "surrogate/critic"}, 0.2)
    assert "failures injected into 20% of programs" in label
    assert label.count("failures injected") == 1


def test_the_rate_is_range_checked():
    with pytest.raises(ValueError, match="standin_error_rate"):
        FMConfig(standin_error_rate=1.5)


def test_failures_go_into_the_answers_of_stages_declared_as_code(tmp_path, monkeypatch):
    """The gateway asks the stage registry whether an answer is a program, so a stage
    declared as code gets failures written in and one that is not keeps its answer."""
    from benchmark.floor.fm.stages import STAGES, PromptStage
    from benchmark.floor.fm.standins import write_first_program

    gw = FMGateway(FMConfig(standin_error_rate=1.0), "off")
    texts = {}
    for code in (True, False):
        name = f"program_{code}"
        monkeypatch.setitem(STAGES._items, name,
                            PromptStage(name, "coder", write_first_program, code=code))
        texts[code] = gw.complete("coder", [{"role": "user", "content": "write"}],
                                  context={"task": "maze", "stage": name}).text
    clean = write_first_program(get_task("maze"), {}, [])
    assert texts[False] == clean and texts[True] != clean
