"""``rsbench reproduce``: stored runs re-run from cassettes alone, compared byte for byte."""

import pytest

from benchmark.cli.main import main
from benchmark.harness.runner import RunSpec, execute, plan


@pytest.fixture
def stored(tmp_path, monkeypatch):
    """A finished smoke run of llm_static (one coder call) and a cassette of its calls."""
    monkeypatch.setattr("benchmark.floor.fm.store.DEFAULT_CACHE", tmp_path / "fm-cache")
    monkeypatch.setattr("benchmark.floor.fm.store.DEFAULT_CASSETTES", tmp_path / "no-cassettes")
    # The command points its children at its own cache; restore the variables afterwards.
    monkeypatch.setenv("RSBENCH_FM_CACHE", str(tmp_path / "unused"))
    monkeypatch.setenv("RSBENCH_CASSETTES", str(tmp_path / "unused"))
    planned = plan(RunSpec("smoke", "reach", "llm_static", 0), tmp_path / "results")
    execute(planned)
    cassettes = tmp_path / "cassettes"
    assert main(["cache", "export", str(cassettes / "reach.jsonl"), "--cache",
                 str(tmp_path / "fm-cache"), "--run", str(planned.run_dir)]) == 0
    return tmp_path, planned.run_dir, cassettes


def _reproduce(root, cassettes, work):
    return main(["reproduce", "--task", "reach", "--results", str(root / "results"),
                 "--cassettes", str(cassettes), "--workers", "1", "--work", str(work)])


@pytest.mark.slow
def test_a_stored_run_reproduces_from_its_cassette(stored, capsys):
    root, run_dir, cassettes = stored
    assert _reproduce(root, cassettes, root / "work") == 0
    out = capsys.readouterr().out
    assert f"same     {run_dir}" in out and "1 of 1 runs reproduced" in out


@pytest.mark.slow
def test_a_profile_picks_the_runs_and_a_gzip_cassette_answers_the_replay(stored, capsys):
    root, run_dir, _ = stored
    packed = root / "packed"
    assert main(["cache", "export", str(packed / "reach.jsonl.gz"), "--cache",
                 str(root / "fm-cache"), "--run", str(run_dir)]) == 0
    args = ["reproduce", "--task", "reach", "--results", str(root / "results"),
            "--cassettes", str(packed), "--workers", "1"]
    assert main([*args, "--profile", "smoke", "--work", str(root / "w")]) == 0
    assert "1 of 1 runs reproduced" in capsys.readouterr().out
    assert main([*args, "--profile", "quick", "--work", str(root / "w2")]) == 2
    assert "no finished runs of task 'reach' at profile 'quick'" in capsys.readouterr().err


@pytest.mark.slow
def test_a_changed_result_or_a_missing_answer_is_reported(stored, capsys):
    root, run_dir, cassettes = stored
    evals = run_dir / "evals.csv"
    evals.write_text(evals.read_text().replace(",2,", ",3,", 1))
    assert _reproduce(root, cassettes, root / "work1") == 1
    assert "DIFFERS" in capsys.readouterr().out
    # Without the cassette the replay cannot answer the coder: a failure, not a silent pass.
    assert _reproduce(root, root / "empty", root / "work2") == 1
    assert "the replay failed" in capsys.readouterr().out


@pytest.mark.slow
def test_each_replay_prints_its_verdict_and_the_scratch_folder_goes(stored, capsys,
                                                                     monkeypatch):
    root, run_dir, cassettes = stored
    scratch_parent = root / "tmp"
    scratch_parent.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(scratch_parent))
    assert main(["reproduce", "--task", "reach", "--results", str(root / "results"),
                 "--cassettes", str(cassettes), "--workers", "1"]) == 0
    out = capsys.readouterr().out
    assert "reach/llm_static/seed0: finished (200/200 steps) eta" in out
    assert f": same as {run_dir}\n" in out
    assert "removed the scratch folder" in out
    assert list(scratch_parent.iterdir()) == []


def test_a_differing_replay_keeps_and_names_its_scratch_folder(stored, capsys, monkeypatch):
    root, run_dir, cassettes = stored
    scratch_parent = root / "tmp"
    scratch_parent.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(scratch_parent))
    evals = run_dir / "evals.csv"
    evals.write_text(evals.read_text().replace(",2,", ",3,", 1))
    assert main(["reproduce", "--task", "reach", "--results", str(root / "results"),
                 "--cassettes", str(cassettes), "--workers", "1"]) == 1
    out = capsys.readouterr().out
    (scratch,) = scratch_parent.iterdir()
    assert ": DIFFERS: evals.csv line" in out
    assert f"the replays are kept in {scratch} (to compare; " in out


def test_a_run_of_the_older_learner_is_named_as_such(stored, capsys):
    # A run that a previous learner version made: its manifest says so, its id hashed it.
    import json

    from benchmark.harness.runner import run_id
    from methods.core.sac import LEARNER_VERSION

    root, run_dir, cassettes = stored
    manifest = json.loads((run_dir / "manifest.json").read_text())
    planned = plan(RunSpec("smoke", "reach", "llm_static", 0), root / "results")
    identity = {**planned.config.identity(), "learner": LEARNER_VERSION - 1}
    manifest["run_id"] = run_id("smoke", "reach", "llm_static", 0, planned.config, identity)
    manifest["learner_version"] = LEARNER_VERSION - 1
    manifest["git"] = {"commit": "c38d6f2aaaa", "dirty": False}
    (run_dir / "manifest.json").write_text(json.dumps(manifest))
    assert _reproduce(root, cassettes, root / "work") == 1
    out = capsys.readouterr().out
    assert (f"trained by learner version {LEARNER_VERSION - 1}, and this tree's is "
            f"{LEARNER_VERSION}") in out
    assert "git worktree add ../rsbench-c38d6f2 c38d6f2aaaa" in out
