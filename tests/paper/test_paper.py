import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from benchmark.harness.runner import RunSpec, execute, plan

REPO = Path(__file__).resolve().parents[2]


def test_success_figure_is_drawn_from_stored_runs(tmp_path):
    for seed in (0, 1):
        execute(plan(RunSpec("smoke", "reach", "random", seed), tmp_path / "runs"))
    out = tmp_path / "figs"
    proc = subprocess.run([sys.executable, str(REPO / "paper" / "fig_success.py"),
                           "--results", str(tmp_path / "runs"), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    png = out / "fig_success.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_aggregate_table_iqm_and_seeded_intervals(tmp_path, monkeypatch):
    import numpy as np
    import pandas as pd

    mod = _load_script(monkeypatch, "table_aggregate")
    assert mod.iqm(np.array([0.0, 0.2, 0.4, 0.6, 10.0, 1.0, 0.8, -5.0])) == 0.5
    for seed in (0, 1):
        execute(plan(RunSpec("smoke", "reach", "random", seed), tmp_path / "runs"))
    out = [tmp_path / "a", tmp_path / "b"]
    for o in out:
        proc = subprocess.run([sys.executable, str(REPO / "paper" / "table_aggregate.py"),
                               "--results", str(tmp_path / "runs"), "--out", str(o)],
                              capture_output=True, text=True)
        assert proc.returncode == 0, proc.stderr
        assert "only 2 seeds back this cell" in proc.stderr
    assert (out[0] / "table_aggregate.csv").read_bytes() == \
        (out[1] / "table_aggregate.csv").read_bytes()
    table = (out[0] / "table_aggregate.md").read_text()
    assert "| smoke | reach | random | 2 † |" in table
    # the mean's interval is the one `rsbench results` gives the cell
    from benchmark.harness.results import final_success, load_results

    ours = final_success(load_results(tmp_path / "runs")).iloc[0]
    row = pd.read_csv(out[0] / "table_aggregate.csv").iloc[0]
    assert (row["task"], row["mean_lo"], row["mean_hi"]) == (
        "reach", round(ours["ci_lo"], 4), round(ours["ci_hi"], 4))
    assert "| smoke | all tasks | random | 2 † |" in table


def test_densification_figure_reads_the_high_level_reward(tmp_path, monkeypatch):
    monkeypatch.setattr("benchmark.floor.fm.store.DEFAULT_CACHE", tmp_path / "fm-cache")
    for method in ("hier", "vgrs"):
        execute(plan(RunSpec("smoke", "reach", method, 0), tmp_path / "runs"))
    proc = subprocess.run([sys.executable, str(REPO / "paper" / "fig_densify.py"),
                           "--results", str(tmp_path / "runs"), "--out", str(tmp_path / "f")],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    assert (tmp_path / "f" / "fig_densify.png").read_bytes()[:4] == b"\x89PNG"


@pytest.mark.parametrize("script", ["fig_latency.py", "fig_case_study.py"])
def test_figures_draw_from_the_committed_runs_and_skip_empty_roots(tmp_path, script):
    run = lambda root: subprocess.run(  # noqa: E731
        [sys.executable, str(REPO / "paper" / script), "--results", str(root),
         "--out", str(tmp_path / "f")], capture_output=True, text=True)
    empty = run(tmp_path / "none")
    assert empty.returncode == 0 and "nothing drawn" in empty.stdout
    drawn = run(REPO / "results" / "runs")
    assert drawn.returncode == 0, drawn.stderr
    png = tmp_path / "f" / script.replace(".py", ".png")
    assert png.read_bytes()[:4] == b"\x89PNG"


def test_the_case_study_figure_leaves_the_study_profiles_out(monkeypatch):
    # The budget study ran vgrs on maze_wall too (200,000 steps); its seed 0 was drawn as the
    # case study's, with a panel at step 200,040 of a 40,000-step profile.
    from benchmark.harness.run_folder import find_runs, read_manifest

    runs = REPO / "results" / "runs"
    every = find_runs(runs, task="maze_wall", method="vgrs")
    assert "budget" in {read_manifest(r)["profile"] for r in every}  # there to be left out
    fig = _load_script(monkeypatch, "fig_case_study")
    drawn = fig._run_dirs(runs, "vgrs")
    assert drawn and {read_manifest(r)["profile"] for r in drawn} == {"case_study"}


def _load_script(monkeypatch, name):
    import importlib.util

    monkeypatch.syspath_prepend(str(REPO / "paper"))  # as the script finds _methods
    spec = importlib.util.spec_from_file_location(name, REPO / "paper" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_the_latency_figure_labels_each_bar_with_its_runs_final_success(tmp_path, monkeypatch):
    # rsbench latency times a policy on the observations of a few episodes and records their
    # success; the bar gives the run's own final success (its 50 episodes), as the tables do.
    src = REPO / "results" / "runs" / "quick" / "bin" / "vgrs" / "seed0"
    run_dir = tmp_path / "quick" / "bin" / "vgrs" / "seed0"
    run_dir.mkdir(parents=True)
    shutil.copy(src / "manifest.json", run_dir)
    record = json.loads((src / "latency.json").read_text())
    final = json.loads((src / "manifest.json").read_text())["final"]["success_rate"]
    record["eval_success"] = 1.0 - final  # what the latency command's episodes gave, apart
    (run_dir / "latency.json").write_text(json.dumps(record))
    fig = _load_script(monkeypatch, "fig_latency")
    bars = [b for b in fig._bars(tmp_path) if b["task"] == "bin"]
    assert {b["label"].split("\n")[1] for b in bars} == {"NumPy, batch 1", "PyTorch, batch 1"}
    assert all(b["success"] == pytest.approx(final) and b["n"] == 1 for b in bars)


def test_the_budget_figure_puts_each_evaluation_at_its_cpu_time_and_only_it_draws_the_study(
        tmp_path, monkeypatch):
    monkeypatch.setattr("benchmark.floor.fm.store.DEFAULT_CACHE", tmp_path / "fm-cache")
    tiny = ("run.total_steps=200", "run.eval_every=100", "run.eval_episodes=2")
    for method in ("hier", "sac"):
        execute(plan(RunSpec("budget", "reach", method, 0, tiny), tmp_path / "runs"))
    fig = _load_script(monkeypatch, "fig_budget")
    table = fig.budget_table(tmp_path / "runs", "budget")
    evals = table[table["metric"] == "eval/success_rate"]
    assert sorted(evals["step"].unique()) == [0, 100, 200]
    assert evals["cpu_h"].notna().all()
    for method, group in evals.groupby("method"):  # CPU time only grows along a run
        assert group.sort_values("step")["cpu_h"].is_monotonic_increasing, method
    reached = table[table["metric"] == "train/subgoal_reached"]
    assert set(reached["method"]) == {"hier"}  # a flat learner has no subgoals
    rows = fig.summary(table, level=0.0)  # level 0: every run is "there" at step 0
    assert list(rows["steps"]) == [200, 200] and list(rows["first_step"]) == [0, 0]
    assert (rows["cpu_min"] > rows["first_cpu_min"]).all()
    never = fig.summary(table, level=1.01)
    assert never["first_step"].isna().all()
    assert "| reach | hier | 0 | 200 | " in fig.summary_text(never)
    out = tmp_path / "f"
    assert fig.plot(tmp_path / "runs", out).read_bytes()[:4] == b"\x89PNG"
    proc = subprocess.run([sys.executable, str(REPO / "paper" / "fig_success.py"),
                           "--results", str(tmp_path / "runs"), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0 and "nothing drawn" in proc.stdout, proc.stderr


def test_figures_take_the_paper_tasks_in_its_order_then_the_rest_by_name(monkeypatch):
    import importlib

    monkeypatch.syspath_prepend(str(REPO / "paper"))
    methods = importlib.import_module("_methods")
    assert methods.task_order(["reach", "maze_wall", "kitchen", "bin", "maze", "pick_place",
                               "maze"]) == ["maze", "pick_place", "bin", "kitchen",
                                            "maze_wall", "reach"]
    assert methods.task_title("maze_wall") == "maze_wall (case study)"
    assert methods.task_title("maze") == "maze"


def test_the_comparison_table_reads_each_difference_from_its_interval(monkeypatch):
    import importlib

    import pandas as pd

    mod = _load_script(monkeypatch, "table_compare")
    finals = {"vgrs": [0.9, 0.95, 1.0, 0.9, 1.0], "sac": [0.1, 0.2, 0.15, 0.1, 0.2],
              "hier": [1.0, 1.0, 1.0, 1.0, 1.0], "l2r": [0.8, 1.0, 0.9], "eureka": [0.5],
              "vlm_only": [0.9, 0.95, 1.0, 0.9, 1.0]}
    runs = pd.DataFrame([{"profile": "quick", "task": t, "method": m, "seed": s, "value": v}
                         for t in ("bin", "maze") for m, vs in finals.items()
                         for s, v in enumerate(vs)])
    methods = importlib.import_module("_methods")
    tied = methods.Coincidence("quick", "bin", ("vgrs", "vlm_only"), (0, 1, 2, 3, 4), True)
    table = mod.compare(runs, "vgrs", found=[tied])
    got = {(r.task, r.method): r.verdict for r in table.itertuples()}
    assert got[("bin", "sac")] == got[("maze", "sac")] == mod.AHEAD
    assert got[("bin", "hier")] == mod.BEHIND
    assert got[("bin", "l2r")] == mod.OPEN
    assert got[("bin", "eureka")] == mod.ONE_SEED
    assert got[("bin", "vlm_only")] == mod.UNTESTED  # coinciding: not read from its numbers
    assert got[("maze", "vlm_only")] == mod.OPEN
    assert list(table["task"].unique()) == ["maze", "bin"]  # the paper's order
    assert table.set_index(["task", "method"]).loc[("bin", "l2r"), "few_seeds"]
    text = mod.markdown(table, "vgrs", {}, [])
    assert "| quick | bin | 95.0 | sac | 15.0 | 5 vs 5 | +80.0 [+75.0, +85.0] | ahead |" in text
    assert "| vlm_only ‡ |" in text
