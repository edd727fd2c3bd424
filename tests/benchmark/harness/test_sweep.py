import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from waiting import finish, run_command, wait_for

from benchmark.floor.errors import RsbenchError
from benchmark.harness.results import find_runs
from benchmark.harness.sweep import parse_names, parse_seeds

RSBENCH = [sys.executable, "-m", "benchmark.cli.main"]
SMOKE = ["--profile", "smoke", "--set", "run.total_steps=600", "--set", "run.eval_every=100"]


def test_seed_syntax():
    assert parse_seeds("0-4") == [0, 1, 2, 3, 4]
    assert parse_seeds("0,2,7") == [0, 2, 7]
    assert parse_seeds("0-1,5") == [0, 1, 5]
    with pytest.raises(RsbenchError, match="write it as 1-3"):
        parse_seeds("3-1")
    with pytest.raises(RsbenchError, match="cannot read seeds"):
        parse_seeds("a-b")


def test_names_are_checked():
    assert parse_names("all", ["reach", "maze"], "task") == ["reach", "maze"]
    with pytest.raises(RsbenchError, match="did you mean 'maze'"):
        parse_names("maz", ["reach", "maze"], "task")


def _sweep(root: Path, *extra: str, **kw) -> subprocess.Popen:
    cmd = [*RSBENCH, "sweep", "--tasks", "reach", "--methods", "random", "--seeds", "0-2",
           "--workers", "1", "--results", str(root), *SMOKE, *extra]
    return subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, **kw)


def _contents(root: Path) -> dict[str, bytes]:
    out = {}
    for run in find_runs(root):
        for name in ("evals.csv", "train.csv"):
            out[f"{run.relative_to(root)}/{name}"] = (run / name).read_bytes()
    return out


def _status(pid: int) -> list[str]:
    """The lines of ``/proc/<pid>/status``; fails the test, saying so, once ``pid`` is gone."""
    try:
        return Path(f"/proc/{pid}/status").read_text().splitlines()
    except FileNotFoundError:
        pytest.fail(f"the sweep's worker {pid} is gone (killed by the sweep's stop grace?)")


def _stopped(pid: int) -> bool:
    """Whether process ``pid`` has acted on SIGSTOP (state T), not merely been sent it."""
    return any(line.startswith("State:") and line.split()[1] == "T" for line in _status(pid))


def _sigint_pending(pid: int) -> bool:
    """Whether SIGINT waits, undelivered, for process ``pid`` (a stopped one keeps it)."""
    status = _status(pid)
    masks = [int(line.split()[1], 16) for line in status if line.startswith(("SigPnd", "ShdPnd"))]
    return any(mask & (1 << (signal.SIGINT - 1)) for mask in masks)


def _pids_with_parent(pid: int) -> list[int]:
    """Returns live processes whose RSBENCH_PARENT_PID is ``pid`` (the sweep's workers)."""
    found = []
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            env = (proc / "environ").read_bytes()
        except OSError:
            continue
        if f"RSBENCH_PARENT_PID={pid}".encode() in env.split(b"\0"):
            found.append(int(proc.name))
    return found


@pytest.mark.slow
def test_sigkilled_sweep_resumes_to_the_same_results(tmp_path):
    # Only seed1 is cut; seeds 0 and 2 run uninterrupted in both sweeps, so the reference
    # sweep makes seed1 alone (the later argument wins).
    whole = _sweep(tmp_path / "whole", "--seeds", "1")
    out, err = finish(whole, "the uninterrupted sweep")
    assert whole.returncode == 0, err

    cut_root = tmp_path / "cut"
    cut = _sweep(cut_root)
    second = cut_root / "smoke" / "reach" / "random" / "seed1"
    # Part-way: seed0 done, seed1 started.
    wait_for((second / "checkpoint.pt").exists, "seed1's first checkpoint", alive=cut)
    os.kill(cut.pid, signal.SIGKILL)
    cut.wait()
    # Workers die with the sweep (PR_SET_PDEATHSIG), as soon as the kernel delivers it.
    wait_for(lambda: not _pids_with_parent(cut.pid), "the workers to die with the sweep")
    assert not (cut_root / "smoke" / "reach" / "random" / "seed2" / "manifest.json").exists()

    again = _sweep(cut_root)
    out, err = finish(again, "the resumed sweep")
    assert again.returncode == 0, err
    assert "1 already finished" in out
    resumed = {name: data for name, data in _contents(cut_root).items() if "seed1/" in name}
    assert resumed == _contents(tmp_path / "whole")
    assert len(find_runs(cut_root, status="finished")) == 3
    for name, data in _contents(cut_root).items():
        steps = [line.split(",")[0] for line in data.decode().splitlines()[1:]]
        if name.endswith("evals.csv"):
            assert steps == [str(s) for s in range(0, 601, 100)], name  # none lost or doubled


@pytest.mark.slow
def test_failed_runs_are_listed_and_the_sweep_exits_nonzero(tmp_path):
    proc = _sweep(tmp_path, "--set", "run.device=nosuchdevice")
    out, err = finish(proc, "the sweep of failing runs")
    assert proc.returncode == 1
    assert "3 of 3 runs failed" in err and "nosuchdevice" in err


def test_executor_options_are_checked(capsys):
    from benchmark.cli.main import main

    base = ["sweep", "--tasks", "reach", "--methods", "random", "--seeds", "0"]
    assert main([*base, "--ray-address", "127.0.0.1:6379"]) == 2
    assert "--ray-address needs --executor ray" in capsys.readouterr().err
    assert main([*base, "--executor", "ray", "--ray-address", "h:6379", "--workers", "2"]) == 2
    assert "leave out --workers" in capsys.readouterr().err


def test_seed_count_is_capped_before_the_range_is_expanded():
    with pytest.raises(RsbenchError, match=r"names at least 100,000,000,001 seeds; at most 10,000"):
        parse_seeds("0-100000000000")
    with pytest.raises(RsbenchError, match="at most 10,000"):
        parse_seeds("0-5000,6000-11000")  # each range fits, the two together do not
    assert len(parse_seeds("0-9999")) == 10_000


def test_repeated_names_plan_one_run_each_in_order():
    assert parse_names("sac,random,sac,random", ["random", "sac"], "method") == ["sac", "random"]


def test_a_sweep_of_too_many_runs_is_refused_before_planning(tmp_path, capsys):
    from benchmark.cli.main import main

    assert main(["sweep", "--tasks", "reach,maze", "--methods", "random,sac", "--seeds", "0-9999",
                 "--profile", "smoke", "--results", str(tmp_path)]) == 2
    assert "would plan 40,000 runs (4 task-method pairs x 10000 seeds)" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


@pytest.mark.slow
def test_ctrl_c_stops_the_workers_says_what_was_kept_and_the_same_command_resumes(tmp_path):
    # Once the first checkpoint is written, the worker is frozen (SIGSTOP) until the sweep has
    # passed the interruption on to it, so however loaded the machine, the run cannot finish
    # before the signal: no race with the clock.
    cmd = [*RSBENCH, "sweep", "--tasks", "reach", "--methods", "random,random", "--seeds", "0",
           "--workers", "1", "--results", str(tmp_path), "--profile", "smoke",
           "--set", "run.total_steps=6000", "--set", "run.eval_every=100"]
    first = tmp_path / "smoke" / "reach" / "random" / "seed0"
    # SIGINT as a terminal delivers it: a test run started in the background (`make test &`)
    # inherits SIGINT ignored, and so would the sweep, which then never sees the signal.
    sweep = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                             preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    wait_for((first / "checkpoint.pt").exists, "the first run's checkpoint", alive=sweep)
    (worker,) = _pids_with_parent(sweep.pid)
    os.kill(worker, signal.SIGSTOP)
    # SIGSTOP acts only when the worker next runs. A SIGINT arriving before that is taken
    # first (the lower number), leaving nothing pending to see, and the sweep kills the
    # stopped worker after its grace: so wait until the worker has stopped.
    wait_for(lambda: _stopped(worker), "the worker stopping on SIGSTOP", alive=sweep)
    sweep.send_signal(signal.SIGINT)
    wait_for(lambda: _sigint_pending(worker), "the sweep passing SIGINT to its worker",
             alive=sweep)
    os.kill(worker, signal.SIGCONT)
    out, err = finish(sweep, "the sweep stopping on SIGINT")
    assert sweep.returncode == 130, err
    assert "Traceback" not in err
    assert ("interrupted: every worker stopped; kept: 0 finished, 1 interrupted with a "
            "checkpoint (they resume from it).") in err
    assert "To resume, run the same command again: rsbench sweep --tasks reach" in err
    assert "reach/random/seed0: interrupted" in out
    assert not _pids_with_parent(sweep.pid)
    assert json.loads((first / "manifest.json").read_text())["status"] != "finished"

    again = run_command(cmd, "the resumed sweep")
    assert again.returncode == 0, again.stderr
    runs = find_runs(tmp_path, status="finished")
    assert len(runs) == 1  # "random,random" planned one run
    steps = [line.split(",")[0] for line in (first / "evals.csv").read_text().splitlines()[1:]]
    assert steps == [str(s) for s in range(0, 6001, 100)]  # resumed: none lost or doubled


def test_the_interrupted_summary_counts_what_was_kept(tmp_path):
    from types import SimpleNamespace

    from benchmark.harness.sweep import RunState, interrupted_summary

    def state(name: str, seed: int, checkpoint: bool = False) -> RunState:
        run_dir = tmp_path / f"seed{seed}"
        run_dir.mkdir()
        if checkpoint:
            (run_dir / "checkpoint.pt").write_bytes(b"")
        spec = SimpleNamespace(task="reach", method="sac", seed=seed)
        return RunState(SimpleNamespace(spec=spec, run_dir=run_dir), state=name)  # type: ignore

    states = [state("finished", 0), state("skipped", 1), state("interrupted", 2, True),
              state("interrupted", 3), state("failed", 4), state("pending", 5)]
    assert interrupted_summary(states) == (
        "kept: 2 finished (1 before this sweep), 1 interrupted with a checkpoint (they resume "
        "from it), 1 interrupted before their first checkpoint (they start over), 1 failed, "
        "1 not started")
