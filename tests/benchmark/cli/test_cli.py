import argparse
import dataclasses
import subprocess
import sys

import pytest

from benchmark.cli.main import COMMANDS, build_parser, command_function, main
from benchmark.harness.runner import RunSpec, plan

RSBENCH = [sys.executable, "-m", "benchmark.cli.main"]


def test_list_shows_every_task_and_method(capsys):
    from envs import TASKS
    from methods import METHODS

    assert main(["list"]) == 0
    out = capsys.readouterr().out
    for name in [*TASKS, *METHODS, "smoke", "quick", "paper"]:
        assert f"  {name} " in out


def test_list_aligns_each_section_on_its_longest_name(capsys):
    assert main(["list"]) == 0
    sections = capsys.readouterr().out.split("\n")
    for title in ("tasks:", "methods:", "profiles:"):
        start = sections.index(title) + 1
        rows = []
        for line in sections[start:]:
            if not line.startswith("  "):
                break
            rows.append(line)
        name_width = max(len(r[2:].split(" ", 1)[0]) for r in rows)
        assert {r[2 + name_width:4 + name_width] for r in rows} == {"  "}, title
        assert all(r[4 + name_width] != " " for r in rows), title


def _parsers(parser, path=("rsbench",)):
    """Yields (command path, parser) for the parser and every subcommand under it."""
    yield " ".join(path), parser
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            for choice in action._choices_actions:
                yield " ".join((*path, choice.dest)), choice
            for name, sub in action.choices.items():
                yield from _parsers(sub, (*path, name))


def test_every_subcommand_runs_the_function_the_table_names():
    """COMMANDS names one function for each subcommand the parser has, and no other."""
    leaves = {path.removeprefix("rsbench ") for path, item in _parsers(build_parser())
              if hasattr(item, "_actions") and path != "rsbench"
              and not any(isinstance(a, argparse._SubParsersAction) for a in item._actions)}
    assert leaves == set(COMMANDS)
    assert all(callable(command_function(name)) for name in COMMANDS)


@pytest.mark.parametrize("argv", [["--help"], ["list", "--help"], ["fm", "ask", "--help"],
                                  ["cache", "stats", "--cache", "CACHE", "--cassettes", "NONE"]])
def test_the_parser_and_the_cache_commands_import_no_torch(argv, tmp_path):
    """Building the parser imports no command; a subcommand imports only its own module."""
    argv = [str(tmp_path / a) if a.isupper() else a for a in argv]
    done = subprocess.run([sys.executable, "-X", "importtime", *RSBENCH[1:], *argv],
                          capture_output=True, text=True)
    assert done.returncode == 0, done.stderr[-2000:]
    imported = {line.rsplit("|", 1)[-1].strip() for line in done.stderr.splitlines()
                if line.startswith("import time:")}
    assert "benchmark.cli.parsers" in imported
    assert not {"torch", "methods", "envs"} & imported


def test_list_config_prints_the_resolved_config_of_a_method(capsys):
    from benchmark.harness.config import describe_config

    assert main(["list", "--config", "vgrs", "--profile", "smoke", "--task", "reach"]) == 0
    assert capsys.readouterr().out == describe_config("vgrs", "smoke", "reach") + "\n"
    assert main(["list", "--config", "vgrs"]) == 0
    assert capsys.readouterr().out == describe_config("vgrs", "quick", "maze") + "\n"
    assert main(["list", "--config", "vgr"]) == 2
    assert "did you mean 'vgrs'" in capsys.readouterr().err
    assert main(["list", "--profile", "smoke"]) == 2
    assert "--profile choose what --config METHOD resolves" in capsys.readouterr().err


def test_help_texts_carry_no_docstring_markup():
    for where, item in _parsers(build_parser()):
        texts = [getattr(item, "description", None), getattr(item, "help", None)]
        texts += [a.help for a in getattr(item, "_actions", [])]
        for text in texts:
            assert "``" not in (text or ""), f"{where}: {text}"
    out = subprocess.run([*RSBENCH, "reproduce", "--help"], capture_output=True,
                         text=True).stdout
    assert "`rsbench reproduce`: re-run stored runs" in out and "``" not in out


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


def test_figures_runs_the_scripts_at_once_and_reports_them_in_name_order(tmp_path, monkeypatch,
                                                                         capsys):
    from benchmark.cli import results

    paper = tmp_path / "paper"
    paper.mkdir()
    draw = ("import sys, pathlib, time\n"
            "out = pathlib.Path(sys.argv[sys.argv.index('--out') + 1])\n"
            "out.mkdir(parents=True, exist_ok=True)\n"
            "time.sleep({wait})\n"
            "(out / '{name}.txt').write_text('{name}')\n"
            "print('{name}: wrote')\n"
            "sys.exit({code})\n")
    # The first script is the slowest, so a pool that printed as scripts end would misorder.
    for name, wait, code in (("fig_a", 0.5, 0), ("fig_b", 0.0, 3), ("table_c", 0.0, 0)):
        (paper / f"{name}.py").write_text(draw.format(name=name, wait=wait, code=code))
    monkeypatch.setattr(results, "REPO_ROOT", tmp_path)
    out = tmp_path / "figs"
    assert main(["figures", "--results", str(tmp_path), "--out", str(out), "--jobs", "3"]) == 1
    said = capsys.readouterr()
    assert said.err == "error: figure scripts failed: fig_b.py\n"
    printed = said.out.splitlines()
    assert printed == ["== fig_a.py", "fig_a: wrote", "== fig_b.py", "fig_b: wrote",
                       "== table_c.py", "table_c: wrote"]
    assert sorted(p.name for p in out.iterdir()) == ["fig_a.txt", "fig_b.txt", "table_c.txt"]
    assert main(["figures", "--out", str(out), "--jobs", "0"]) == 2
    assert "--jobs must be at least 1, got 0" in capsys.readouterr().err


def test_figures_without_results_lets_each_script_read_its_own_root(tmp_path, monkeypatch,
                                                                    capsys):
    # fig_sb3 reads the SB3 study, the others results/runs: without --results each gets
    # none and runs from the checkout's root, where its default path resolves.
    from benchmark.cli import results

    (tmp_path / "paper").mkdir()
    (tmp_path / "paper" / "fig_x.py").write_text(
        "import os, sys\nprint(os.getcwd(), '--results' in sys.argv)\n")
    monkeypatch.setattr(results, "REPO_ROOT", tmp_path)
    assert main(["figures", "--out", str(tmp_path / "f"), "--jobs", "1"]) == 0
    assert f"{tmp_path} False" in capsys.readouterr().out
    assert main(["figures", "--results", "somewhere", "--out", str(tmp_path / "f")]) == 0
    assert "True" in capsys.readouterr().out
