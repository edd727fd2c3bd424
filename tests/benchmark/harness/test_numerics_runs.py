"""Portable numerics end to end: a two-level run with a critic call, trained by `rsbench run`
under two kernel selections of this machine, computes the same run when portable (train.csv,
evals, reward programs, FM request keys); with portable numerics off it does not, and
`rsbench reproduce` names the step where the replay diverges and why."""

import os
import re
import subprocess
import sys

import pytest

from benchmark.cli.main import main
from benchmark.floor import numerics
from benchmark.harness.reproduce import compare_run

pytestmark = [pytest.mark.slow,
              pytest.mark.skipif(not numerics.can_pin(), reason="needs AVX2 and FMA")]

RUN = ["--profile", "smoke", "--task", "maze_wall", "--method", "vgrs", "--seed", "0",
       "--set", "feedback.window=2", "--set", "feedback.level=1.0",
       "--set", "feedback.slope_eps=1.0", "--set", "run.total_steps=600",
       "--set", "run.eval_every=300"]
OTHER_KERNELS = {"ATEN_CPU_CAPABILITY": "default", "MKL_CBWR": "COMPATIBLE",
                 "NPY_DISABLE_CPU_FEATURES": "X86_V3", "GALLIUM_OVERRIDE_CPU_CAPS": "sse4.1"}
"""What another CPU would make the libraries choose, as far as this one can imitate it."""


def _train(tmp_path, name, selection, *extra):
    """`rsbench run` in a fresh process whose user environment holds ``selection``."""
    env = {k: v for k, v in os.environ.items() if k not in numerics.PINS
           and k not in (numerics.MODE_ENV, numerics.BEFORE_ENV)}
    env.update(selection, RSBENCH_FM_CACHE=str(tmp_path / "cache" / name))
    out = tmp_path / "runs" / name
    subprocess.run([sys.executable, "-m", "benchmark.cli.main", "run", *RUN, *extra,
                    "--out", str(out), "--fm-mode", "record", "--progress", "none"],
                   env=env, check=True, capture_output=True)
    return out


def _critic_calls(run_dir):
    return (run_dir / "events.jsonl").read_text().count('"role": "critic"')


def test_a_portable_run_computes_the_same_under_other_kernels(tmp_path):
    mine = _train(tmp_path, "mine", {})
    other = _train(tmp_path, "other", OTHER_KERNELS)
    assert _critic_calls(mine) >= 1  # the frames reached the critic
    assert compare_run(mine, other) == []
    assert (mine / "train.csv").read_bytes() == (other / "train.csv").read_bytes()


def test_without_portable_numerics_reproduce_names_the_divergence(tmp_path, capsys,
                                                                   monkeypatch):
    off = ("--set", "run.portable_numerics=false")
    stored = _train(tmp_path, "stored", {"ATEN_CPU_CAPABILITY": "default"}, *off)
    assert '"portable": false' in (stored / "manifest.json").read_text()
    results = tmp_path / "results"
    placed = results / "smoke" / "maze_wall" / "vgrs" / "seed0"
    placed.parent.mkdir(parents=True)
    stored.rename(placed)
    cassettes = tmp_path / "cassettes"
    assert main(["cache", "export", str(cassettes / "maze_wall.jsonl"), "--cache",
                 str(tmp_path / "cache" / "stored"), "--run", str(placed)]) == 0
    capsys.readouterr()
    # The replay runs natively too (the run asks for it), with this CPU's own kernels.
    monkeypatch.setenv("RSBENCH_FM_CACHE", str(tmp_path / "unused"))
    monkeypatch.setenv("RSBENCH_CASSETTES", str(tmp_path / "unused"))
    assert main(["reproduce", "--task", "maze_wall", "--results", str(results),
                 "--cassettes", str(cassettes), "--workers", "1",
                 "--work", str(tmp_path / "work")]) == 1
    out = capsys.readouterr().out
    assert "DIFFERS" in out and "diverge" in out and "train.csv" in out
    # The replay's kernels are this CPU's own: AVX2 on one dev machine, AVX512 on another.
    here = re.search(r"torch_cpu_capability DEFAULT recorded, (\w+) here", out)
    assert here and here.group(1) in ("AVX2", "AVX512"), out
    assert "ATEN_CPU_CAPABILITY='default' recorded, None here" in out
