import json

import pytest

from benchmark.floor.errors import FolderError, RunError
from benchmark.harness.run_folder import CHECKPOINT
from benchmark.harness.runner import RunSpec, execute, plan


def _files(run_dir):
    return {n: (run_dir / n).read_bytes() for n in ("evals.csv", "train.csv")}


def test_same_config_twice_gives_identical_evals(tmp_path):
    spec = RunSpec("smoke", "reach", "random", 3)
    a = plan(spec, tmp_path / "a")
    b = plan(spec, tmp_path / "b")
    assert a.run_id == b.run_id
    execute(a)
    execute(b)
    assert _files(a.run_dir) == _files(b.run_dir)
    rows = (a.run_dir / "evals.csv").read_text().splitlines()
    assert rows[0] == "step,episodes,success_rate,return"
    assert [r.split(",")[0] for r in rows[1:]] == ["0", "100", "200"]


def test_the_final_evaluation_plays_final_eval_episodes_and_is_another_run(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "random", 3, ("run.final_eval_episodes=5",)),
                   tmp_path)
    execute(planned)
    rows = [r.split(",") for r in (planned.run_dir / "evals.csv").read_text().splitlines()[1:]]
    assert [(r[0], r[1]) for r in rows] == [("0", "2"), ("100", "2"), ("200", "5")]
    # another number of final episodes is another run
    assert plan(RunSpec("smoke", "reach", "random", 3), tmp_path / "b").run_id != \
        planned.run_id


def test_a_final_evaluation_never_plays_fewer_episodes_than_the_periodic_ones():
    from benchmark.harness.config import RunConfig
    from benchmark.harness.runner import eval_episodes

    schedule = RunConfig(total_steps=1000, eval_every=500, eval_episodes=20,
                         final_eval_episodes=50)
    assert [eval_episodes(schedule, t) for t in (0, 500, 1000)] == [20, 20, 50]
    fewer = RunConfig(total_steps=1000, eval_episodes=20, final_eval_episodes=5)
    assert eval_episodes(fewer, 1000) == 20
    assert eval_episodes(RunConfig(total_steps=0, eval_episodes=10), 0) == 50


def test_manifest_records_config_versions_and_machine(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "random", 0), tmp_path)
    manifest = execute(planned)
    on_disk = json.loads((planned.run_dir / "manifest.json").read_text())
    assert on_disk == json.loads(json.dumps(manifest, default=str))
    assert on_disk["status"] == "finished"
    assert on_disk["config"]["run"]["total_steps"] == 200
    assert on_disk["config"]["method"] == {"action_scale": 1.0}
    assert on_disk["versions"]["torch"].startswith("2.")
    assert on_disk["machine"]["cores"] >= 1
    assert "commit" in on_disk["git"]
    # Every atomic write (manifest, checkpoint) renamed its temporary file into place.
    assert not [p.name for p in planned.run_dir.iterdir() if ".tmp" in p.name]


def test_each_evaluation_records_what_training_and_evaluating_cost(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "sac", 0), tmp_path)
    manifest = execute(planned)
    events = [json.loads(e) for e in (planned.run_dir / "events.jsonl").read_text().splitlines()]
    timing = [e for e in events if e["kind"] == "timing"]
    assert [e["step"] for e in timing] == [0, 100, 200]
    assert {e["attempt"] for e in timing} == {manifest["attempts"]}
    first, *rest = timing
    # Nothing to learn before the first evaluation. CPU seconds, not wall: waiting for a core
    # on a loaded machine adds to the wall figure alone.
    assert first["train_cpu_s"] < min(e["train_cpu_s"] for e in rest)
    for e in rest:
        assert min(e["train_cpu_s"], e["train_wall_s"], e["eval_cpu_s"], e["eval_wall_s"]) > 0


class _Interrupt(Exception):
    pass


def test_resume_after_interruption_is_exact(tmp_path, tiny_method):
    spec = RunSpec("smoke", "reach", tiny_method, 0,
                   ("run.total_steps=600", "run.eval_every=150"))
    whole = plan(spec, tmp_path / "whole")
    execute(whole)

    cut = plan(spec, tmp_path / "cut")
    calls = []

    def stop_after_two_checkpoints(state, step, total):
        calls.append(step)
        if len(calls) == 2:
            raise _Interrupt

    with pytest.raises(RunError):
        execute(cut, stop_after_two_checkpoints)
    manifest = json.loads((cut.run_dir / "manifest.json").read_text())
    assert manifest["status"] == "failed"
    assert (cut.run_dir / CHECKPOINT).exists()
    # Leftovers after the checkpoint, like a half-written row from a SIGKILL, are rolled back.
    with open(cut.run_dir / "evals.csv", "a") as f:
        f.write("999,2,0.")
    execute(cut)
    assert _files(cut.run_dir) == _files(whole.run_dir)
    kinds = [json.loads(e)["kind"] for e in (cut.run_dir / "events.jsonl").read_text().splitlines()]
    assert kinds.count("resumed") == 1
    # One first-episode path per evaluation (0, 150, ..., 600), none doubled by the resume.
    assert kinds.count("eval_path") == 5


def test_finished_run_is_skipped(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "random", 0), tmp_path)
    execute(planned)
    before = _files(planned.run_dir)
    seen = []
    execute(planned, lambda state, step, total: seen.append(state))
    assert seen == ["skipped"]
    assert _files(planned.run_dir) == before


def test_folder_of_another_configuration_is_refused_and_kept(tmp_path):
    execute(plan(RunSpec("smoke", "reach", "random", 0), tmp_path))
    other = plan(RunSpec("smoke", "reach", "random", 0, ("run.total_steps=100",)), tmp_path)
    before = _files(other.run_dir)
    with pytest.raises(FolderError, match="belongs to another configuration"):
        execute(other)
    assert _files(other.run_dir) == before


def test_failing_run_is_marked_failed_with_its_reason(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "random", 0, ("run.device=nosuchdevice",)), tmp_path)
    with pytest.raises(RunError, match="failed"):
        execute(planned)
    manifest = json.loads((planned.run_dir / "manifest.json").read_text())
    assert manifest["status"] == "failed" and "nosuchdevice" in manifest["error"]
    # The corrected command is told that the folder holds nothing trained, and how to clear it.
    corrected = plan(RunSpec("smoke", "reach", "random", 0), tmp_path)
    with pytest.raises(FolderError, match="failed before its first checkpoint .*nosuchdevice.*"
                                          "remove it: rm -r"):
        execute(corrected)


def test_ctrl_c_marks_the_run_interrupted_and_it_resumes(tmp_path):
    spec = RunSpec("smoke", "reach", "random", 0)
    whole = plan(spec, tmp_path / "whole")
    execute(whole)
    cut = plan(spec, tmp_path / "cut")

    def ctrl_c_after_the_first_evaluation(state, step, total):
        if step > 0:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        execute(cut, ctrl_c_after_the_first_evaluation)
    manifest = json.loads((cut.run_dir / "manifest.json").read_text())
    assert manifest["status"] == "interrupted" and manifest["error"] == "KeyboardInterrupt"
    execute(cut)
    assert _files(cut.run_dir) == _files(whole.run_dir)
