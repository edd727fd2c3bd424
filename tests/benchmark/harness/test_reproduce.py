"""``rsbench reproduce``: stored runs re-run from cassettes alone, compared byte for byte."""

import json
import shutil

import pytest

from benchmark.cli.main import main
from benchmark.harness.reproduce import (
    compare_fm_requests,
    compare_reward_programs,
    compare_run,
    compare_train,
    first_divergence,
    likely_cause,
    verdict,
)
from benchmark.harness.runner import RunSpec, execute, plan

NUMERICS = {"portable": True, "level": "x86-64-v3", "cpu_simd": "avx2", "variables": {}}
MANIFEST = {"status": "finished", "numerics": NUMERICS, "machine": {"cpu": "AMD EPYC 7B13"},
            "versions": {"torch": "2.5.1", "numpy": "2.1.3"}, "git": {"commit": "a" * 40}}
TRAIN = [(120, "train/subgoal_reached", 0.125), (240, "train/subgoal_reached", 0.25),
         (360, "train/subgoal_reached", 0.2731), (360, "train/critic_loss", 1.5),
         (480, "train/subgoal_reached", 0.31)]
CALLS = [(0, "coder", "k0", None), (120, "critic", "k1", ["f" * 64]),
         (240, "critic", "k2", ["c6c85fe9a29c" + "0" * 52, "e" * 64]),
         (480, "critic", "k3", ["d" * 64])]
PROGRAMS = {"v1_attempt0.py": "def compute_reward(): return 0\n",
            "v2_attempt0.py": "def compute_reward(): return 1\n",
            "attempts.jsonl": '{"file": "v1_attempt0.py"}\n{"file": "v2_attempt0.py"}\n'}
PROGRAM_STEPS = {"v1_attempt0.py": 0, "v2_attempt0.py": 360}


def _run(folder, train=TRAIN, calls=CALLS, programs=PROGRAMS, **manifest):
    """Writes a hand-made run folder: train.csv, evals.csv, events.jsonl, reward programs."""
    (folder / "reward_versions").mkdir(parents=True)
    rows = "".join(f"{step},{name},{value}\n" for step, name, value in train)
    (folder / "train.csv").write_text("step,name,value\n" + rows)
    (folder / "evals.csv").write_text("step,episodes,success_rate,return\n0,2,0.0,-50.0\n")
    events = [{"step": s, "kind": "fm_call", "role": role, "key": key}
              | ({"images": images} if images else {}) for s, role, key, images in calls]
    events += [{"step": PROGRAM_STEPS[name], "kind": "reward_attempt", "file": name}
               for name in programs if name in PROGRAM_STEPS]
    events.sort(key=lambda e: e["step"])
    (folder / "events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in events))
    for name, text in programs.items():
        (folder / "reward_versions" / name).write_text(text)
    (folder / "manifest.json").write_text(json.dumps({**MANIFEST, **manifest}))
    return folder


def _changed(rows, index, value):
    return [*rows[:index], (*rows[index][:2], value), *rows[index + 1:]]


def test_train_csv_names_the_step_and_scalar_where_a_replay_diverges(tmp_path):
    stored = _run(tmp_path / "stored")
    assert compare_train(stored, _run(tmp_path / "same")) is None
    found = compare_train(stored, _run(tmp_path / "other", _changed(TRAIN, 2, 0.2923)))
    assert found.text == ("train.csv diverges at step 360 (train/subgoal_reached: stored "
                          "0.2731, replayed 0.2923)")
    # Values that differ past the fourth digit are shown with as many as tell them apart.
    found = compare_train(stored, _run(tmp_path / "close", _changed(TRAIN, 2, 0.27312)))
    assert "stored 0.2731, replayed 0.27312" in found.text
    assert verdict(stored, tmp_path / "same") is None


def test_a_replay_that_ends_early_differs_unless_it_failed_and_agreed_so_far(tmp_path):
    stored = _run(tmp_path / "stored")
    short = _run(tmp_path / "short", TRAIN[:3], CALLS[:3])
    found = compare_run(stored, short)
    assert [d.kind for d in found] == ["train.csv", "FM requests"]
    assert found[0].text == ("train.csv diverges at step 360 (the replay's rows end; the "
                             "stored run goes on with train/critic_loss)")
    assert found[1].text == "FM call 4 (critic, step 480) was never asked (the replay made 3 of 4)"
    assert compare_run(stored, short, prefix=True) == []
    # A failed replay that agreed up to its end is a failure, reported with its log.
    failed = _run(tmp_path / "failed", TRAIN[:3], CALLS[:3], status="failed",
                  error="FMReplayMiss: replay miss: no recorded answer")
    assert verdict(stored, failed) == ("the replay failed: FMReplayMiss: replay miss: no "
                                       "recorded answer")
    (failed / "run.log").write_text("loading\nTraceback ...\nFMReplayMiss: replay miss\n")
    assert verdict(stored, failed) == ("the replay failed: loading | Traceback ... | "
                                       "FMReplayMiss: replay miss")


def test_a_failed_replay_that_diverged_first_is_a_divergence(tmp_path):
    stored = _run(tmp_path / "stored")
    train = _changed(TRAIN, 2, 0.2923)[:4] + [(480, "train/subgoal_reached", 0.5)]
    failed = _run(tmp_path / "failed", train, CALLS[:3], status="failed",
                  error="FMReplayMiss: replay miss: no recorded answer",
                  versions={"torch": "2.6.0", "numpy": "2.1.3"})
    assert verdict(stored, failed) == (
        "diverged at step 360 (train.csv, train/subgoal_reached: stored 0.2731, replayed "
        "0.2923); the replay then missed the cassette at step 480, a consequence of the "
        "divergence; the numerics and the CPU's vector level match, so the code or a package "
        "differs: torch 2.5.1 recorded, 2.6.0 replayed")
    # The child's exit code alone marks it failed, where its manifest could not say so.
    (failed / "manifest.json").write_text(json.dumps(MANIFEST))
    assert verdict(stored, failed, failed=True).startswith("diverged at step 360 (train.csv")
    # A difference at the very step of the failure is not called its cause.
    late = _run(tmp_path / "late", _changed(TRAIN, 4, 0.5), CALLS[:3], status="failed",
                error="FMReplayMiss: replay miss")
    assert verdict(stored, late).startswith(
        "diverged at step 480 (train.csv, train/subgoal_reached: stored 0.31, replayed 0.5); "
        "the replay then missed the cassette at step 480, at the step it diverged (see its "
        "run.log for whether it follows from it); the numerics and the CPU's vector level match")


def test_the_first_differing_reward_program_is_named(tmp_path):
    stored = _run(tmp_path / "stored")
    assert compare_reward_programs(stored, _run(tmp_path / "same")) is None
    edited = {**PROGRAMS, "v2_attempt0.py": "def compute_reward(): return 2\n"}
    found = compare_reward_programs(stored, _run(tmp_path / "edited", programs=edited))
    assert found.text == "reward_versions/v2_attempt0.py (step 360) differs" and found.step == 360
    index = {**PROGRAMS, "attempts.jsonl": PROGRAMS["attempts.jsonl"].replace(
        '"v2_attempt0.py"}', '"v2_attempt0.py", "x": 1}')}
    found = compare_reward_programs(stored, _run(tmp_path / "index", programs=index))
    assert found.text == ("reward_versions/attempts.jsonl differs at line 2 "
                          "(v2_attempt0.py, step 360)")
    fewer = {k: v for k, v in PROGRAMS.items() if k != "v2_attempt0.py"}
    assert compare_reward_programs(stored, _run(tmp_path / "fewer", programs=fewer)).text == (
        "reward_versions/v2_attempt0.py (step 360) is missing from the replay")
    more = {**PROGRAMS, "v3_attempt0.py": "x = 1\n"}
    assert compare_reward_programs(stored, _run(tmp_path / "more", programs=more)).text == (
        "reward_versions/v3_attempt0.py was written by the replay alone")
    # A failed replay may stop before a program: no difference, but an extra one still is.
    first = {"v1_attempt0.py": PROGRAMS["v1_attempt0.py"],
             "attempts.jsonl": PROGRAMS["attempts.jsonl"].splitlines(keepends=True)[0]}
    assert compare_reward_programs(stored, _run(tmp_path / "first", programs=first),
                                   prefix=True) is None
    assert compare_reward_programs(stored, tmp_path / "first").text == (
        "reward_versions/attempts.jsonl differs at line 2 (v2_attempt0.py, step 360)")
    assert compare_reward_programs(stored, tmp_path / "more", prefix=True) is not None


def test_differing_fm_keys_name_the_call_and_its_first_differing_frame(tmp_path):
    stored = _run(tmp_path / "stored")
    assert compare_fm_requests(stored, _run(tmp_path / "same")) is None
    frames = ["f7a4e83ff949" + "1" * 52, "e" * 64]
    calls = [*CALLS[:2], (240, "critic", "k2-other", frames), CALLS[3]]
    found = compare_fm_requests(stored, _run(tmp_path / "frames", calls=calls))
    assert found.text == ("FM call 3 (critic, step 240) asks another request: its frame 1 "
                          "differs (recorded c6c85fe9a29c, asked f7a4e83ff949)")
    assert found.step == 240
    calls = [CALLS[0], (120, "critic", "k1-other", None), *CALLS[2:]]
    found = compare_fm_requests(stored, _run(tmp_path / "keys", calls=calls))
    assert found.text == ("FM call 2 (critic, step 120) asks another request: recorded key k1, "
                          "asked k1-other")


def test_the_earliest_difference_leads_and_the_others_follow(tmp_path):
    stored = _run(tmp_path / "stored")
    calls = [*CALLS[:2], (240, "critic", "k2-other", None), CALLS[3]]
    replay = _run(tmp_path / "replay", _changed(TRAIN, 2, 0.2923), calls)
    found = compare_run(stored, replay)
    assert first_divergence(found).kind == "FM requests"
    assert first_divergence(found[:1]).kind == "train.csv"
    assert first_divergence([]) is None
    assert verdict(stored, replay).startswith(
        "FM call 3 (critic, step 240) asks another request: recorded key k2, asked k2-other; "
        "also train.csv diverges at step 360 (train/subgoal_reached: ")


def test_the_likely_cause_names_a_cpu_whose_kernels_were_not_pinned(tmp_path):
    native = {**NUMERICS, "portable": False, "level": "native", "cpu_simd": "avx512"}
    stored = {**MANIFEST, "numerics": native, "machine": {"cpu": "AMD EPYC 9654"}}
    here = {**MANIFEST, "numerics": {**native, "cpu_simd": "avx2"},
            "machine": {"cpu": "Intel(R) Xeon(R) Processor"}}
    assert likely_cause(stored, here) == (
        "likely cause: recorded on AVX512 (AMD EPYC 9654) with portable numerics off; this "
        "machine is AVX2 (Intel(R) Xeon(R) Processor)")
    older = {k: v for k, v in stored.items() if k != "numerics"}
    assert likely_cause(older, here).startswith(
        "likely cause: it was recorded before runs recorded their numerics (on AMD EPYC 9654")
    assert likely_cause(stored, None) is None
    # The same numerics: the packages and the commit are named instead.
    moved = {**MANIFEST, "git": {"commit": "b" * 40, "dirty": True}}
    assert likely_cause(MANIFEST, moved) == (
        "the numerics and the CPU's vector level match, so the code or a package differs: "
        "git commit aaaaaaaaaaaa recorded, bbbbbbbbbbbb replayed; the replay's tree had "
        "uncommitted changes")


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


def _as_study_run(run_dir, root, profile="learning"):
    """A copy of a stored run filed under a study profile (as a study's runs are stored)."""
    study = root / "results" / profile / run_dir.relative_to(root / "results" / "smoke")
    shutil.copytree(run_dir, study)
    manifest = json.loads((study / "manifest.json").read_text())
    (study / "manifest.json").write_text(json.dumps({**manifest, "profile": profile}))
    return study


@pytest.mark.slow
def test_a_stored_run_reproduces_from_its_cassette(stored, capsys):
    root, run_dir, cassettes = stored
    study = _as_study_run(run_dir, root)  # left out: no --profile names its study
    assert _reproduce(root, cassettes, root / "work") == 0
    out = capsys.readouterr().out
    assert f"same     {run_dir}" in out and str(study) not in out
    assert "leaving out 1 run(s) of the study profiles (budget, learning)" in out
    assert ("1 of 1 runs reproduced exactly (train.csv, evals.csv, reward programs, FM "
            "requests)") in out


def test_a_task_with_only_study_runs_asks_for_the_profile(stored, capsys):
    root, run_dir, cassettes = stored
    _as_study_run(run_dir, root)
    shutil.rmtree(run_dir)
    assert _reproduce(root, cassettes, root / "work") == 2
    err = capsys.readouterr().err
    assert "no finished runs of task 'reach' under" in err
    assert "but 1 of the study profiles (budget, learning): --profile names one" in err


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
    original = evals.read_text()
    evals.write_text(original.replace(",2,", ",3,", 1))
    assert _reproduce(root, cassettes, root / "work1") == 1
    out = capsys.readouterr().out
    assert f"DIFFERS  {run_dir}: evals.csv line 2: stored '0,3," in out
    assert "0 of 1 runs reproduced exactly" in out
    # Without the cassette the replay cannot answer the coder: a failure, not a silent pass.
    evals.write_text(original)
    assert _reproduce(root, root / "empty", root / "work2") == 1
    assert ": the replay failed: " in capsys.readouterr().out


@pytest.mark.slow
def test_a_changed_training_row_is_named_with_its_step(stored, capsys):
    # The evaluations stay the same (0% success), so only train.csv can tell.
    root, run_dir, cassettes = stored
    train = run_dir / "train.csv"
    *rows, (step, name, value) = [line.split(",") for line in train.read_text().splitlines()]
    changed = [*rows, [step, name, repr(float(value) + 1)]]
    train.write_text("".join(",".join(row) + "\n" for row in changed))
    assert _reproduce(root, cassettes, root / "work") == 1
    out = capsys.readouterr().out
    assert f"DIFFERS  {run_dir}: train.csv diverges at step {step} ({name}: stored " in out
    assert "the numerics and the CPU's vector level match, so the code or a package" in out
    assert "0 of 1 runs reproduced exactly" in out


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
    # Not replayed is not a difference: the line and the count say which it is.
    assert f"NOT REPLAYED  {run_dir}: it was trained by learner version" in out
    assert "DIFFERS" not in out
    assert "0 of 1 runs reproduced exactly" in out and "1 not replayed in this tree" in out
