import dataclasses
import subprocess
import sys

import pytest

from benchmark.harness.cli import build_parser, main
from benchmark.harness.runner import RunSpec, plan

RSBENCH = [sys.executable, "-m", "benchmark.harness.cli"]


def test_list_shows_every_task_and_method(capsys):
    from envs import TASKS
    from methods import METHODS

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in [*TASKS, *METHODS, "smoke", "quick", "paper"]:
        assert f"  {name} " in out


@pytest.mark.parametrize("command", ["run", "sweep", "results", "figures", "latency",
                                     "reproduce"])
def test_help_describes_every_option(command):
    parser = build_parser()
    sub = next(a for a in parser._actions if a.dest == "command").choices[command]
    for action in sub._actions:
        if action.dest != "help":
            assert action.help, f"{command} {action.option_strings} has no help text"
    out = subprocess.run([*RSBENCH, command, "--help"], capture_output=True, text=True).stdout
    for action in sub._actions:
        for opt in action.option_strings:
            assert opt in out


def test_bad_input_exits_nonzero_with_a_message(capsys):
    assert main(["run", "--task", "reach", "--method", "vgr", "--profile", "smoke"]) == 2
    assert "unknown method 'vgr'" in capsys.readouterr().err
    assert main(["sweep", "--tasks", "reach", "--seeds", "3-1", "--profile", "smoke"]) == 2
    assert "3-1" in capsys.readouterr().err


def test_failed_run_exits_nonzero(tmp_path, capsys):
    code = main(["run", "--task", "reach", "--method", "random", "--profile", "smoke",
                 "--results", str(tmp_path), "--set", "run.device=nosuchdevice"])
    assert code == 1
    assert "failed" in capsys.readouterr().err


def test_run_then_results(tmp_path, capsys):
    assert main(["run", "--task", "reach", "--method", "random", "--profile", "smoke",
                 "--results", str(tmp_path), "--progress", "none"]) == 0
    assert main(["results", str(tmp_path)]) == 0
    assert "| reach | random |" in capsys.readouterr().out
    planned = plan(RunSpec("smoke", "reach", "random", 0), tmp_path)
    assert dataclasses.asdict(planned.config.run)["total_steps"] == 200
