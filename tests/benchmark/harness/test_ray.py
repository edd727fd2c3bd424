"""Sweeps on Ray with the Redis FM cache: a real Ray head and redis-server on 127.0.0.1.

The Ray runs must equal the local pool's run for run, replay from Redis alone, and survive a
worker killed mid-run with every run present once.
"""

from __future__ import annotations

import importlib.util
import json
import os
import shutil
import signal
import subprocess
import sys
from pathlib import Path

import pytest
from services import ray_env, ray_head, redis_server, require
from waiting import finish, wait_for

from benchmark.floor.fm.redis_store import RedisStore
from benchmark.floor.fm.store import DiskStore
from benchmark.harness.results import find_runs

require(importlib.util.find_spec("ray") is not None and importlib.util.find_spec("redis")
        is not None, "the [ray] extra (make setup-ray)")
require(shutil.which("redis-server") is not None, "redis-server (Debian package redis-server)")

# Every test here runs whole sweeps on a Ray head, which the module starts once: under
# --dist loadgroup the module runs in one worker.
pytestmark = [pytest.mark.slow, pytest.mark.xdist_group("ray")]

RSBENCH = [sys.executable, "-m", "benchmark.cli.main"]
SMOKE = ["--tasks", "reach", "--seeds", "0-1", "--profile", "smoke", "--plain",
         "--set", "run.total_steps=600", "--set", "run.eval_every=100"]


@pytest.fixture(scope="module")
def redis_url():
    with redis_server() as url:
        yield url


@pytest.fixture(scope="module")
def ray_address():
    with ray_head(num_cpus=2) as address:
        yield address


def _sweep(root: Path, cache: str, *extra: str) -> subprocess.Popen:
    env = {**ray_env(), "MUJOCO_GL": "egl", "RSBENCH_FM_CACHE": cache}
    return subprocess.Popen([*RSBENCH, "sweep", *SMOKE, "--results", str(root), *extra],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)


def _finish(proc: subprocess.Popen) -> tuple[str, str]:
    out, err = finish(proc, "the Ray sweep")
    assert proc.returncode == 0, err[-3000:]
    return out, err


def _contents(root: Path) -> dict[str, object]:
    """What must not depend on where a run ran: logs, reward programs, events in order.

    Events keep their kind, step and cache key; an FM call's latency and whether it was a hit
    depend on which run asked first, and a resume adds its "resumed" event. Reward programs
    are compared byte for byte: their headers hold no measured time.
    """
    out: dict[str, object] = {}
    for run in find_runs(root):
        name = run.relative_to(root).as_posix()
        for f in ("evals.csv", "train.csv"):
            out[f"{name}/{f}"] = (run / f).read_bytes()
        for f in sorted(run.glob("reward_versions/*.py")):
            out[f"{name}/{f.name}"] = f.read_bytes()
        events = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()]
        out[f"{name}/events"] = [(e["step"], e["kind"], e.get("key")) for e in events
                                 if e["kind"] != "resumed"]
    return out


@pytest.fixture(scope="module")
def local_run(tmp_path_factory):
    """The local pool's sweep (random and llm_static, seeds 0-1), with its own disk cache."""
    root = tmp_path_factory.mktemp("local")
    _finish(_sweep(root / "runs", str(root / "cache"), "--methods", "random,llm_static",
                   "--workers", "2"))
    return root


def test_ray_sweep_with_redis_cache_equals_the_local_pool(tmp_path, local_run, ray_address,
                                                          redis_url):
    cache = f"{redis_url}/1"
    ray_args = ["--executor", "ray", "--ray-address", ray_address, "--ray-sync-s", "0"]
    _finish(_sweep(tmp_path / "ray", cache, "--methods", "random,llm_static", *ray_args))
    reference = _contents(local_run / "runs")
    assert len(find_runs(tmp_path / "ray")) == 4
    assert _contents(tmp_path / "ray") == reference
    shared, disk = RedisStore(cache), DiskStore(local_run / "cache")
    keys = sorted(disk.iter_keys())
    assert sorted(shared.iter_keys()) == keys and len(keys) == 1  # both seeds ask one prompt
    asked = shared.counter("hits") + shared.counter("misses")
    assert asked == disk.counter("hits") + disk.counter("misses") == 2  # one ask a llm_static run

    # Replay: workers must find every answer in Redis (a miss would fail the run).
    hits = shared.counter("hits")
    _finish(_sweep(tmp_path / "replay", cache, "--methods", "llm_static", "--fm-mode", "replay",
                   *ray_args))
    assert shared.counter("hits") == hits + 2
    replayed = _contents(tmp_path / "replay")
    assert replayed == {k: v for k, v in reference.items() if "/llm_static/" in k}
    for run in find_runs(tmp_path / "replay"):
        calls = [json.loads(line) for line in (run / "events.jsonl").read_text().splitlines()
                 if '"fm_call"' in line]
        assert calls and all(c["cached"] for c in calls)

    # Nothing left to do: a second sweep over the same folders skips every run.
    out, _ = _finish(_sweep(tmp_path / "ray", cache, "--methods", "random,llm_static",
                            *ray_args))
    assert "4 already finished" in out


def _run_child(label_args: list[str]) -> int | None:
    """Returns the pid of the child `rsbench run` a Ray task started for these arguments."""
    for proc in Path("/proc").iterdir():
        if not proc.name.isdigit():
            continue
        try:
            cmd = (proc / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        args = [a.decode(errors="replace") for a in cmd]
        joined = " ".join(args)
        if "benchmark.cli.main run" in joined and all(a in args for a in label_args) \
                and "rsbench-ray-" in joined:
            return int(proc.name)
    return None


def _parent(pid: int) -> int:
    status = Path(f"/proc/{pid}/status").read_text()
    return int(next(line.split()[1] for line in status.splitlines() if line.startswith("PPid:")))


def test_a_killed_ray_worker_is_resumed_and_every_run_appears_once(tmp_path, local_run,
                                                                   ray_address, redis_url):
    root = tmp_path / "ray"
    sweep = _sweep(root, f"{redis_url}/2", "--methods", "llm_static", "--executor", "ray",
                   "--ray-address", ray_address, "--ray-sync-s", "0")
    target = root / "smoke" / "reach" / "llm_static" / "seed0"
    wait_for((target / "checkpoint.pt").exists, "the driver to hold a mid-run checkpoint",
             alive=sweep)
    child = _run_child(["--method", "llm_static", "--seed", "0"])
    assert child is not None, "the run finished before its worker could be killed"
    worker = _parent(child)
    assert Path(f"/proc/{worker}/cmdline").read_bytes().startswith(b"ray::"), worker
    os.kill(worker, signal.SIGKILL)

    out, err = _finish(sweep)
    assert "worker lost" in err and "resubmitted from its checkpoint at step" in err
    assert len(find_runs(root)) == 2
    reference = _contents(local_run / "runs")
    assert _contents(root) == {k: v for k, v in reference.items() if "/llm_static/" in k}
    manifest = json.loads((target / "manifest.json").read_text())
    assert manifest["status"] == "finished" and manifest["attempts"] == 2
    events = (target / "events.jsonl").read_text().splitlines()
    assert sum('"resumed"' in line for line in events) == 1
    steps = [line.split(",")[0] for line in (target / "evals.csv").read_text().splitlines()[1:]]
    assert steps == [str(s) for s in range(0, 601, 100)]  # no evaluation lost or doubled


def test_failed_ray_runs_are_listed_and_the_sweep_exits_nonzero(tmp_path, ray_address):
    proc = _sweep(tmp_path, str(tmp_path / "cache"), "--methods", "random", "--executor", "ray",
                  "--ray-address", ray_address, "--set", "run.device=nosuchdevice")
    out, err = finish(proc, "the Ray sweep of failing runs")
    assert proc.returncode == 1
    assert "2 of 2 runs failed" in err and "(exit 1)" in err and "nosuchdevice" in err
    for run in find_runs(tmp_path):
        assert json.loads((run / "manifest.json").read_text())["status"] == "failed"


def test_ctrl_c_cancels_the_ray_tasks_and_says_how_to_resume(tmp_path, ray_address):
    sweep = _sweep(tmp_path, str(tmp_path / "cache"), "--methods", "random", "--seeds", "0",
                   "--executor", "ray", "--ray-address", ray_address, "--ray-sync-s", "0",
                   "--set", "run.total_steps=3000")
    target = tmp_path / "smoke" / "reach" / "random" / "seed0"
    wait_for((target / "checkpoint.pt").exists, "the driver to hold a mid-run checkpoint",
             alive=sweep)
    sweep.send_signal(signal.SIGINT)
    out, err = finish(sweep, "the Ray sweep stopping on SIGINT")
    assert sweep.returncode == 130, err[-3000:]
    assert "Traceback" not in err
    assert "kept: 0 finished, 1 interrupted with a checkpoint (they resume from it)" in err
    assert "To resume, run the same command again: rsbench sweep" in err
    wait_for(lambda: _run_child(["--method", "random", "--seed", "0"]) is None,
             "the cancelled run (the worker's) to stop", poll_s=0.2)
