"""``rsbench speed``: one measuring process per row, the table, the JSON, refused input."""

import importlib.util
import json
import os
import shutil
import subprocess
import sys

import pytest
import torch
from waiting import run_command

from benchmark.cli.main import build_parser, main
from benchmark.studies.speed import NOT_INSTALLED, Row, plan_jobs, table

pytestmark = pytest.mark.usefixtures("isolated_fm_cache")

RSBENCH = [sys.executable, "-m", "benchmark.cli.main"]


def _table(printed: str) -> dict[str, list[str]]:
    """Returns measured -> cells of the printed table's rows (after its header)."""
    body = printed.split("\ntask ", 1)[1].splitlines()[2:]
    return {line.split()[1]: line.split() for line in body if line.startswith("reach ")}


@pytest.mark.slow
def test_speed_times_each_row_and_the_table_and_json_agree(tmp_path, capsys):
    out = tmp_path / "speed.json"
    assert main(["speed", "--tasks", "reach", "--methods", "random,sac", "--steps", "30",
                 "--warmup", "0", "--out", str(out)]) == 0
    printed = capsys.readouterr().out
    data = json.loads(out.read_text())
    rows = {r["measured"]: r for r in data["rows"]}
    assert list(rows) == ["env-only", "random", "sac", "sb3"]
    assert data["profile"] == "quick" and data["steps"] == 30 and data["tasks"] == ["reach"]
    env_rate = rows["env-only"]["steps_per_s"]
    table = _table(printed)
    for name in ("env-only", "random", "sac"):
        row = rows[name]
        assert row["steps"] >= 30 and row["seconds"] > 0 and not row["failed"]
        assert row["steps_per_s"] == pytest.approx(row["steps"] / row["seconds"])
        assert row["ratio_to_env_only"] == pytest.approx(row["steps_per_s"] / env_rate)
        assert float(table[name][2]) == pytest.approx(row["steps_per_s"], abs=0.06)
        assert float(table[name][3]) == pytest.approx(row["ratio_to_env_only"], abs=6e-4)
    assert rows["env-only"]["ratio_to_env_only"] == pytest.approx(1.0)
    # sac's two random-action warm-up episodes (50 steps each on reach) are not timed.
    assert rows["sac"]["warmup_steps"] == 100 and rows["random"]["warmup_steps"] == 0
    if importlib.util.find_spec("stable_baselines3") is None:
        assert rows["sb3"]["steps_per_s"] is None and rows["sb3"]["note"] == NOT_INSTALLED
        assert NOT_INSTALLED in printed and data["sac_over_sb3"] == {}
    else:
        assert rows["sb3"]["steps_per_s"] > 0
        assert data["sac_over_sb3"]["reach"] == pytest.approx(
            rows["sac"]["steps_per_s"] / rows["sb3"]["steps_per_s"])
        assert "suite sac / SB3 SAC+HER: reach" in printed


def test_sb3_is_not_run_where_its_update_schedule_has_no_equal():
    # The smoke profile takes one gradient step per four env steps; SB3 cannot.
    plan = plan_jobs(["reach"], ["random"], "smoke", 10, 0, sb3=True)
    assert [(job.subject, type(job).__name__) for job in plan] == [
        ("env-only", "Job"), ("random", "Job"), ("sb3", "Row")]
    sb3 = plan[-1]
    assert isinstance(sb3, Row) and sb3.rate is None and not sb3.failed
    assert sb3.note == ("not run: update_ratio 0.25 has no SB3 equal (12.5 gradient steps per "
                        "50-step episode; SB3 takes a whole number after each episode)")
    assert sb3.note in table(plan[-1:])


@pytest.mark.skipif(torch.cuda.is_available(), reason="needs a machine without CUDA")
@pytest.mark.slow
def test_a_failed_measurement_is_reported_and_exits_1_after_the_others(tmp_path, capsys):
    profile = tmp_path / "gpu.toml"
    profile.write_text('description = "asks for a GPU"\n[run]\ndevice = "cuda"\n')
    out = tmp_path / "speed.json"
    assert main(["speed", "--tasks", "reach", "--methods", "sac", "--steps", "10",
                 "--warmup", "0", "--profile", str(profile), "--no-sb3",
                 "--out", str(out)]) == 1
    captured = capsys.readouterr()
    rows = {r["measured"]: r for r in json.loads(out.read_text())["rows"]}
    assert rows["env-only"]["steps_per_s"] > 0 and not rows["env-only"]["failed"]
    assert rows["sac"]["failed"] and rows["sac"]["steps_per_s"] is None
    assert "error: 1 measurement(s) failed: reach sac: " in captured.err
    assert "Traceback" not in captured.err + captured.out


def test_an_unknown_method_is_refused_with_exit_2_before_anything_runs(tmp_path):
    out = tmp_path / "speed.json"
    done = run_command([*RSBENCH, "speed", "--tasks", "maze", "--methods", "sac,vgr",
                        "--out", str(out)], "rsbench speed refusing a method")
    assert done.returncode == 2, done.stderr
    assert "unknown method 'vgr'; did you mean 'vgrs'?" in done.stderr
    assert "Traceback" not in done.stderr and not out.exists()


@pytest.mark.parametrize(("argv", "message"), [
    (["--tasks", "mazee"], "unknown task 'mazee'; did you mean 'maze'?"),
    (["--steps", "0"], "--steps must be >= 1, got 0"),
    (["--warmup", "-1"], "--warmup must be >= 0, got -1"),
    (["--core", "4096"], "--core 4096 is not a CPU this process may run on"),
])
def test_bad_options_exit_2_and_write_nothing(tmp_path, capsys, argv, message):
    out = tmp_path / "speed.json"
    assert main(["speed", "--methods", "sac", *argv, "--out", str(out)]) == 2
    assert message in capsys.readouterr().err and not out.exists()


def _read_only(folder):
    """Makes ``folder`` unwritable for a command; returns the prefix that runs it so (root
    ignores permission bits: it gets a mount namespace with a read-only bind mount)."""
    if os.geteuid() != 0:
        folder.chmod(0o500)
        return []
    script = 'mount --bind "$0" "$0" && mount -o remount,bind,ro "$0" "$0" && exec "$@"'
    prefix = ["unshare", "--mount", "--", "sh", "-c", script, str(folder)]
    if not shutil.which("unshare") or subprocess.run(
            [*prefix, "sh", "-c", f'! touch "{folder}/probe"'], capture_output=True).returncode:
        pytest.skip("root without mount namespaces: no way to be refused a write")
    return prefix


def test_an_out_that_cannot_be_written_is_refused_before_measuring(tmp_path, capsys):
    assert main(["speed", "--methods", "sac", "--out", str(tmp_path)]) == 2
    assert f"cannot write --out {tmp_path}: it is a folder" in capsys.readouterr().err
    locked = tmp_path / "locked"
    locked.mkdir()
    try:
        done = run_command([*_read_only(locked), *RSBENCH, "speed", "--methods", "sac",
                            "--out", str(locked / "a" / "s.json")],
                           "rsbench speed refusing an unwritable --out")
    finally:
        locked.chmod(0o700)
    assert done.returncode == 2, done.stderr
    assert f"{locked} is not writable by this user" in done.stderr
    assert "measurements" not in done.stdout and not (locked / "a").exists()


def test_help_gives_every_option_and_the_expected_duration():
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices["speed"]
    assert all(action.help for action in sub._actions)
    assert "about 15 minutes on one idle core" in sub.format_help()


def test_a_set_override_is_timed_for_its_method_only_and_a_bad_one_exits_2(tmp_path, capsys):
    plan = plan_jobs(["maze"], ["sac", "hier"], "quick", 10, 0, False,
                     ("hier.two_level.n_batches=5",))
    configs = {job.subject: job.config for job in plan if not isinstance(job, Row)
               and job.config is not None}
    assert configs["hier"].method.two_level.n_batches == 5
    assert not hasattr(configs["sac"].method, "n_batches")
    out = tmp_path / "speed.json"
    assert main(["speed", "--tasks", "maze", "--methods", "sac", "--set",
                 "method.two_level.high_update_ratio=0.1", "--out", str(out)]) == 2
    assert "unknown key 'two_level'" in capsys.readouterr().err and not out.exists()


@pytest.mark.skipif(importlib.util.find_spec("stable_baselines3") is None,
                    reason="needs the compare extra")
def test_sb3_takes_the_suites_update_ratio_as_whole_steps_per_episode():
    from benchmark.harness.config import load_profile, resolve
    from benchmark.studies.speed import sb3_sac_her
    from envs import get_task

    task = get_task("reach")  # 50-step episodes
    half = resolve(load_profile("quick"), "reach", "sac",
                   ("method.agent.update_ratio=0.5",)).method.agent
    assert sb3_sac_her(task, half, 0, 1000).gradient_steps == 25
    one = resolve(load_profile("quick"), "reach", "sac",
                  ("method.agent.update_ratio=1.0",)).method.agent
    assert sb3_sac_her(task, one, 0, 1000).gradient_steps == -1  # one per collected step
