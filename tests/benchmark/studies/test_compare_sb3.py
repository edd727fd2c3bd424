"""``benchmark.studies.compare_sb3``: learning curves of both learners, relaunch, summary,
verdict, and the figure drawn from the stored files."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

from benchmark.studies import compare_learners, compare_sb3
from benchmark.studies.compare_sb3 import failing_steps, main, run_path, step_stats

REPO = Path(__file__).resolve().parents[3]
TINY = ["--tasks", "FetchReach-v4", "--steps", "300", "--eval-every", "100", "--episodes", "2"]


@pytest.fixture
def small_networks(monkeypatch):
    """Both learners with 16-unit networks and batches of 32: seconds, not minutes."""
    monkeypatch.setitem(compare_learners.SHARED, "hidden", 16)
    monkeypatch.setitem(compare_learners.SHARED, "batch", 32)


def _fake_run(out: Path, learner: str, seed: int, successes: list[float]) -> None:
    """Stores a finished run of FetchPush-v4 with the given success at steps 0, 100, ..."""
    path = run_path(out, "FetchPush-v4", learner, seed)
    path.parent.mkdir(parents=True, exist_ok=True)
    evals = [{"step": 100 * i, "success": s, "cpu_s": 60.0 * (i + 1)}
             for i, s in enumerate(successes)]
    path.write_text(json.dumps({
        "config": {"task": "FetchPush-v4", "learner": learner, "seed": seed,
                   "shared": compare_learners.SHARED, "episodes": 50, "eval_every": 100,
                   "steps": 100 * (len(successes) - 1)},
        "finished": True, "evaluations": evals, "throughput": {"steps_per_s": 20.0}}))


def test_a_tiny_suite_run_stores_its_curve_and_a_relaunch_skips_it(
        tmp_path, small_networks, capsys):
    args = [*TINY, "--learners", "suite", "--seeds", "0", "--out", str(tmp_path)]
    assert main(args) == 0
    path = run_path(tmp_path, "FetchReach-v4", "suite", 0)
    doc = json.loads(path.read_text())
    assert doc["finished"] is True
    evals = doc["evaluations"]
    assert [e["step"] for e in evals] == [0, 100, 200, 300]  # 50-step episodes end there
    assert all(0.0 <= e["success"] <= 1.0 for e in evals)
    cpu = [e["cpu_s"] for e in evals]
    assert cpu == sorted(cpu) and cpu[0] > 0
    assert evals[0]["train_cpu_s"] == 0.0 < evals[-1]["train_cpu_s"] <= cpu[-1]
    cfg = doc["config"]
    assert cfg["shared"]["hidden"] == 16 and cfg["agent"]["hidden"] == 16
    assert (cfg["steps"], cfg["eval_every"], cfg["episodes"], cfg["seed"]) == (300, 100, 2, 0)
    assert {"torch", "gymnasium-robotics", "stable-baselines3"} <= set(cfg["versions"])
    assert cfg["machine"]["cpu"] and "processor" in cfg["machine"]
    rate = doc["throughput"]
    assert rate["steps"] == 300
    assert rate["steps_per_s"] == pytest.approx(300 / rate["train_wall_s"])
    assert not list(tmp_path.rglob("*.tmp*"))  # written through a temporary file
    before = path.read_bytes()
    capsys.readouterr()
    assert main(args) == 0
    assert "finished already" in capsys.readouterr().out
    assert path.read_bytes() == before
    assert main(["--summary", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "## FetchReach-v4" in printed and "| 300 | " in printed
    assert "No verdict: no runs of sb3 yet." in printed


def _trained_twice(learner: str, resume: bool, folder: Path) -> dict:
    """Trains ``learner`` 200 steps on FetchPush in chunks of 100 and 50: in one process, or
    saved after the first chunk and restored into a new learner for the rest. Returns the
    policy's weights and the step count. (FetchPush: its resets draw the block's place as well
    as the goal, so a restore that missed the simulator's state would show.)"""
    from dataclasses import replace

    from benchmark.harness.evaluation import evaluate
    from benchmark.harness.runner import seed_everything

    task = compare_learners.fetch_task("FetchPush-v4")
    agent = replace(compare_learners.shared_agent(task, 200), lr=1e-2)
    build = compare_learners.BUILDERS[learner]
    seed_everything(0, 1, "cpu")
    run = build(task, agent, 0)
    run.learn(100)
    evaluate(task, run.act, 1)
    if resume:
        run.save(folder)
        run.close()
        seed_everything(0, 1, "cpu")  # what a new process starts from
        run = build(task, agent, 0)
        run.restore(folder)
    run.learn(50)
    run.learn(50)
    if learner == "sb3":
        nets = {"policy": run.model.policy}
    else:
        agent = run.method.learner.agent
        nets = {"actor": agent.actor, "critic": agent.critic}
    weights = {f"{k}.{n}": w.clone() for k, net in nets.items()
               for n, w in net.state_dict().items()}
    steps = run.steps
    run.close()
    return {"weights": weights, "steps": steps}


@pytest.mark.parametrize("learner", ["suite", "sb3"])
def test_a_restored_learner_trains_as_the_uninterrupted_one(tmp_path, small_networks, learner):
    if learner == "sb3":
        pytest.importorskip("stable_baselines3")
    one = _trained_twice(learner, False, tmp_path)
    resumed = _trained_twice(learner, True, tmp_path)
    assert one["steps"] == resumed["steps"] == 200
    for name, weights in one["weights"].items():
        assert weights.equal(resumed["weights"][name]), name


def test_a_killed_run_resumes_from_its_last_checkpoint(tmp_path, small_networks, capsys,
                                                       monkeypatch):
    args = [*TINY, "--learners", "suite", "--seeds", "0", "--out", str(tmp_path)]
    assert main(args) == 0
    whole = json.loads(run_path(tmp_path, "FetchReach-v4", "suite", 0).read_text())
    assert not compare_sb3.checkpoints_path(tmp_path, "FetchReach-v4", "suite", 0).exists()
    # The same run, killed after its evaluation at step 200 was written to the file and
    # before its checkpoint was saved.
    out = tmp_path / "killed"
    real = compare_sb3.save_checkpoint

    def die_before_saving(run, checkpoints, step):
        if step == 200:
            raise KeyboardInterrupt
        real(run, checkpoints, step)

    monkeypatch.setattr(compare_sb3, "save_checkpoint", die_before_saving)
    with pytest.raises(KeyboardInterrupt):
        main([*args[:-1], str(out)])
    monkeypatch.setattr(compare_sb3, "save_checkpoint", real)
    path = run_path(out, "FetchReach-v4", "suite", 0)
    stopped = json.loads(path.read_text())
    assert not stopped["finished"] and [e["step"] for e in stopped["evaluations"]] == [0, 100,
                                                                                        200]
    assert compare_sb3.saved_steps(
        compare_sb3.checkpoints_path(out, "FetchReach-v4", "suite", 0)) == [100]
    # The run goes on from the last step the file and a checkpoint both hold (100), so the
    # stretch to 200 is trained again, exactly as before.
    capsys.readouterr()
    assert main([*args[:-1], str(out)]) == 0
    assert "resuming from its checkpoint at step 100" in capsys.readouterr().out
    doc = json.loads(path.read_text())
    assert doc["finished"] and doc["resumed_at"] == [100]
    assert ([(e["step"], e["success"]) for e in doc["evaluations"]]
            == [(e["step"], e["success"]) for e in whole["evaluations"]])
    cpu = [e["cpu_s"] for e in doc["evaluations"]]
    assert cpu == sorted(cpu)  # the CPU count goes on from the stored one
    assert not compare_sb3.checkpoints_path(out, "FetchReach-v4", "suite", 0).exists()


def test_an_unfinished_run_is_run_again(tmp_path, small_networks, capsys):
    path = run_path(tmp_path, "FetchReach-v4", "suite", 1)
    path.parent.mkdir(parents=True)
    path.write_text(json.dumps({"config": {}, "finished": False, "evaluations": []}))
    args = ["--tasks", "FetchReach-v4", "--steps", "50", "--eval-every", "50", "--episodes",
            "1", "--learners", "suite", "--seeds", "1", "--out", str(tmp_path)]
    assert main(args) == 0
    assert "running it again from the start" in capsys.readouterr().out
    doc = json.loads(path.read_text())
    assert doc["finished"] and [e["step"] for e in doc["evaluations"]] == [0, 50]


def test_sb3_learning_in_chunks_between_evaluations_equals_one_learn_call(small_networks):
    pytest.importorskip("stable_baselines3")
    from dataclasses import replace

    from benchmark.harness.evaluation import evaluate
    from benchmark.harness.runner import seed_everything

    task = compare_learners.fetch_task("FetchReach-v4")
    # lr 1e-2: weights that move far enough in 100 updates for a difference to show.
    agent = replace(compare_learners.shared_agent(task, 200), lr=1e-2)
    learners = []
    # Chunks end at the warm-up's end (100) and between two updating episodes (150).
    for chunks in ([200], [100, 50, 50]):
        seed_everything(0, 1, "cpu")
        learner = compare_learners.SB3Learner(task, agent, 0)
        for chunk in chunks:
            learner.learn(chunk)
            evaluate(task, learner.act, 1)
        learners.append(learner)
        learner.close()
    one, chunked = (learner.model.policy.state_dict() for learner in learners)
    # Two random-action warm-up episodes (learning_starts 100), then one update per step.
    assert learners[1].steps == 200 and learners[1].model._n_updates == 100
    for name, weights in one.items():
        assert weights.equal(chunked[name]), name
    seed_everything(0, 1, "cpu")
    start = compare_learners.SB3Learner(task, agent, 0).model.policy.state_dict()
    assert any(not w.equal(start[n]) for n, w in one.items())  # training moved them


def test_a_tiny_sb3_run_stores_its_curve(tmp_path, small_networks):
    pytest.importorskip("stable_baselines3")
    assert main([*TINY, "--learners", "sb3", "--out", str(tmp_path)]) == 0
    doc = json.loads(run_path(tmp_path, "FetchReach-v4", "sb3", 0).read_text())
    assert doc["finished"] and [e["step"] for e in doc["evaluations"]] == [0, 100, 200, 300]
    assert doc["throughput"]["steps_per_s"] > 0


def test_the_verdict_allows_seed_noise_and_names_the_steps_behind_it(tmp_path, capsys):
    for seed, (ours, theirs) in enumerate([([0, .5, 1], [0, .9, .5]), ([0, .5, 1], [0, .7, .5])]):
        _fake_run(tmp_path, "suite", seed, ours)
        _fake_run(tmp_path, "sb3", seed, theirs)
    assert main(["--summary", "--out", str(tmp_path)]) == 0
    printed = capsys.readouterr().out
    assert "| 0 | 0.0 ± 0.0 (n=2) | 0.0 ± 0.0 (n=2) | - |" in printed  # untrained: not judged
    # 50 < 80 - 14.1: behind by more than the noise.
    assert "| 100 | 50.0 ± 0.0 (n=2) | 80.0 ± 14.1 (n=2) | no |" in printed
    assert "| 200 | 100.0 ± 0.0 (n=2) | 50.0 ± 0.0 (n=2) | yes |" in printed
    assert "| rsbench sac | 2 | 200 | 100.0 ± 0.0 | 3.0 | 20.0 |" in printed
    assert "NOT at least as sample-efficient" in printed
    assert "step(s) 100 (of 2 common steps)" in printed
    _fake_run(tmp_path, "sb3", 0, [0, .3, .5])  # now 50 >= 50 - 28.3: within the noise
    assert main(["--summary", "--out", str(tmp_path)]) == 0
    assert "is at least as sample-efficient" in capsys.readouterr().out
    suite = step_stats([{"evaluations": [{"step": 0, "success": 0.0},
                                         {"step": 100, "success": 0.4}]}])
    assert suite == {0: (0.0, 0.0, 1), 100: (0.4, 0.0, 1)}
    # one seed: no noise, the suite must not be behind; at step 0 nothing has trained
    assert failing_steps(suite, {0: (0.5, 0.0, 1), 100: (0.5, 0.0, 1)}) == ([100], [100])


def test_the_figure_is_drawn_from_the_stored_runs_only(tmp_path):
    for seed in (0, 1, 2):
        _fake_run(tmp_path / "runs", "suite", seed, [0, .2 * seed, .5])
        _fake_run(tmp_path / "runs", "sb3", seed, [0, .1, .4])
    script = [sys.executable, str(REPO / "paper" / "fig_sb3.py")]
    proc = subprocess.run([*script, "--results", str(tmp_path / "runs"),
                           "--out", str(tmp_path / "f")], capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "f" / "fig_sb3.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    empty = subprocess.run([*script, "--results", str(tmp_path / "none"),
                            "--out", str(tmp_path / "g")], capture_output=True, text=True)
    assert empty.returncode == 0 and "nothing drawn" in empty.stdout
    assert not (tmp_path / "g").exists()


def test_refused_input_says_what_was_wrong(tmp_path, capsys):
    with pytest.raises(SystemExit):
        main(["--learners", "suite,sb4", "--out", str(tmp_path)])
    assert "unknown learner(s) sb4; known: suite, sb3" in capsys.readouterr().err
    with pytest.raises(SystemExit):
        main(["--seeds", "0,one", "--out", str(tmp_path)])
    assert "--seeds takes a comma list of integers" in capsys.readouterr().err
    assert main(["--summary", "--out", str(tmp_path / "none")]) == 1
    assert "no runs under" in capsys.readouterr().err
