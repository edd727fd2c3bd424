"""FM calls inside runs: manifests name the models, replay reproduces, budgets stop runs."""

import json

import pytest

from benchmark.floor.errors import RunError
from benchmark.harness.runner import RunSpec, execute, plan

pytestmark = pytest.mark.usefixtures("isolated_fm_cache")


def _events(run_dir, kind):
    lines = (run_dir / "events.jsonl").read_text().splitlines()
    return [e for e in map(json.loads, lines) if e["kind"] == kind]


def test_replay_after_a_first_run_is_identical_with_all_hits(tmp_path, asker_method):
    spec = RunSpec("smoke", "reach", asker_method, 0)
    first = plan(spec, tmp_path / "a")
    manifest = execute(first)
    assert manifest["fm_models"] == {"coder": "surrogate/coder"}
    calls = _events(first.run_dir, "fm_call")
    assert len(calls) == 2 and not any(c["cached"] for c in calls)

    second = plan(spec, tmp_path / "b")
    assert execute(second, fm_mode="replay")["fm_mode"] == "replay"
    replayed = _events(second.run_dir, "fm_call")
    assert [c["key"] for c in replayed] == [c["key"] for c in calls]
    assert all(c["cached"] for c in replayed)
    for name in ("evals.csv", "train.csv"):
        assert (first.run_dir / name).read_bytes() == (second.run_dir / name).read_bytes()


def test_models_of_used_roles_are_part_of_the_run_id(asker_method):
    base = plan(RunSpec("smoke", "reach", asker_method, 0))
    other = plan(RunSpec("smoke", "reach", asker_method, 0, (), (("coder", "openai/x"),)))
    critic = plan(RunSpec("smoke", "reach", asker_method, 0, (), (("critic", "openai/x"),)))
    assert base.run_id != other.run_id
    assert base.run_id == critic.run_id  # asker never calls the critic
    assert plan(RunSpec("smoke", "reach", "random", 0)).run_id == plan(
        RunSpec("smoke", "reach", "random", 0, (), (("coder", "openai/x"),))).run_id


def test_environment_variable_chooses_a_model(monkeypatch, asker_method):
    monkeypatch.setenv("RSBENCH_CODER_MODEL", "openai/from-env")
    assert plan(RunSpec("smoke", "reach", asker_method, 0)).config.fm.coder_model == \
        "openai/from-env"
    cli = plan(RunSpec("smoke", "reach", asker_method, 0, (), (("coder", "openai/cli"),)))
    assert cli.config.fm.coder_model == "openai/cli"


def test_budget_overrun_stops_the_run_with_a_clear_message(tmp_path, monkeypatch,
                                                          asker_method):
    from fm_server import FakeOpenAI

    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    server = FakeOpenAI().start()
    try:
        spec = RunSpec("smoke", "reach", asker_method, 0,
                       ("fm.max_calls=1", f'fm.api_base="{server.base_url}"'),
                       (("coder", "openai/tiny"),))
        planned = plan(spec, tmp_path)
        with pytest.raises(RunError, match="FM budget spent: 1 live calls"):
            execute(planned)
    finally:
        server.stop()
    manifest = json.loads((planned.run_dir / "manifest.json").read_text())
    assert manifest["status"] == "failed" and "max_calls=1" in manifest["error"]
    assert len(server.requests) == 1


def test_tables_name_standins_as_such(tmp_path, asker_method):
    from benchmark.harness.results import (
        final_success,
        load_manifests,
        load_results,
        markdown_table,
    )

    execute(plan(RunSpec("smoke", "reach", asker_method, 0), tmp_path))
    table = markdown_table(final_success(load_results(tmp_path), load_manifests(tmp_path)))
    assert "coder=surrogate/coder (offline stand-in)" in table
