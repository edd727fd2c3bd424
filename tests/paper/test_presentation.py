"""What the figures and tables say about methods: family styles, scripted stand-ins, the
'all tasks' pooling, the under-5-seeds flag and methods the stand-ins cannot tell apart."""

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pandas as pd
import pytest

from benchmark.harness.runner import RunSpec, execute, plan

REPO = Path(__file__).resolve().parents[2]

RUNS = {
    # maze_wall: the critic stand-in reads its frames, so the coder refines (versions 1, 2, ...).
    "vgrs": ("maze_wall", "vgrs", ("feedback.window=2", "feedback.level=1.0",
                                   "feedback.slope_eps=1.0", "run.total_steps=480",
                                   "run.eval_every=240")),
    "cap": ("maze", "cap", ("run.total_steps=0",)),
    # Every episode at the time limit: evaluations that never change, and no reward programs.
    "direct_vlm": ("pick_place", "direct_vlm", ()),
}
"""The runs these tests read: (task, method, overrides) at the smoke profile, seed 0."""


# Its module-scoped fixtures are built once: under --dist loadgroup the module runs in one worker.
pytestmark = pytest.mark.xdist_group("presentation")


@pytest.fixture(scope="module")
def built(tmp_path_factory) -> dict[str, Path]:
    """The run folders of ``RUNS``, made once per module by the runner with the offline
    stand-ins; the FM store and cassettes point at the module's own folder (as the
    ``isolated_fm_cache`` fixture does), so no real cache is read or written."""
    root = tmp_path_factory.mktemp("built")
    out = {}
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("benchmark.floor.fm.store.DEFAULT_CACHE", root / "fm-cache")
        mp.setattr("benchmark.floor.fm.store.DEFAULT_CASSETTES", root / "cassettes")
        for key, (task, method, overrides) in RUNS.items():
            planned = plan(RunSpec("smoke", task, method, 0, overrides), root / "runs")
            assert execute(planned)["status"] == "finished"
            out[key] = planned.run_dir
    return out


@pytest.fixture
def paper(monkeypatch):
    """The paper scripts' modules, imported the way the scripts import each other."""
    monkeypatch.syspath_prepend(str(REPO / "paper"))
    import _curves
    import _methods
    import table_aggregate

    return _methods, _curves, table_aggregate


def _copy_run(src: Path, root: Path, method: str, **manifest) -> Path:
    """Copies a run folder under ``root`` as a run of ``method``."""
    m = json.loads((src / "manifest.json").read_text())
    m.update(method=method, **manifest)
    dst = root / m["profile"] / m["task"] / method / f"seed{m['seed']}"
    shutil.copytree(src, dst)
    (dst / "manifest.json").write_text(json.dumps(m))
    return dst


def _table(root: Path, out: Path) -> str:
    """Runs paper/table_aggregate.py on ``root`` and returns the table it wrote."""
    proc = subprocess.run([sys.executable, str(REPO / "paper" / "table_aggregate.py"),
                           "--results", str(root), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    return (out / "table_aggregate.md").read_text()


def test_every_registered_method_has_a_family_and_a_distinct_style(paper):
    _methods, _, _ = paper
    from methods import METHODS

    looks = {name: _methods.style(name) for name in METHODS.names()}
    assert {n for n, s in looks.items() if s.family == _methods.DEFAULT_FAMILY} == set()
    pairs = [(s.color, str(s.linestyle)) for s in looks.values()]
    assert len(set(pairs)) == len(pairs)  # no two registered methods drawn alike
    assert _methods.style("not_a_method").family == _methods.DEFAULT_FAMILY
    assert _methods.style("not_a_method", ["zz_other"]).color != \
        _methods.style("zz_other", ["not_a_method"]).color


def _runs(cells: dict[tuple[str, str], list[float]]) -> pd.DataFrame:
    return pd.DataFrame([{"profile": "quick", "task": t, "method": m, "seed": s, "value": v}
                         for (t, m), values in cells.items() for s, v in enumerate(values)])


def test_all_tasks_pools_only_the_tasks_every_method_has(paper):
    _, _, table_aggregate = paper
    runs = _runs({("easy", "a"): [1.0] * 5, ("hard", "a"): [0.0] * 5,
                  ("hard", "b"): [0.5] * 5})  # b never ran 'easy'
    table = table_aggregate.aggregate(runs)
    pooled = table[table["task"] == "all tasks"].set_index("method")
    assert pooled.loc["a", "mean"] == 0.0  # 'easy' left out, though a has it
    assert pooled.loc["b", "mean"] == 0.5
    assert list(pooled["n"]) == [5, 5] and list(pooled["runs"]) == [5, 5]  # seeds, not runs
    marked = table_aggregate.mark(table, runs, {}, [])
    text = table_aggregate.markdown(marked, {}, table_aggregate.notes(marked, runs, {}, []))
    assert "pools only the tasks every method has: hard (left out: easy)" in text


def test_every_cell_under_five_seeds_is_flagged(paper):
    _, _, table_aggregate = paper
    runs = _runs({("t1", "a"): [1.0] * 5, ("t2", "a"): [0.0] * 3, ("t1", "b"): [0.0] * 5,
                  ("t2", "b"): [0.0] * 5})
    table = table_aggregate.mark(table_aggregate.aggregate(runs), runs, {}, [])
    text = table_aggregate.markdown(table, {}, table_aggregate.notes(table, runs, {}, []))
    rows = {tuple(line.split(" | ")[1:4]): line for line in text.splitlines()
            if line.startswith("| quick")}
    assert "| 3 † |" in rows[("t2", "a", "3 †")]
    assert "| 3 † |" in rows[("all tasks", "a", "3 †")]  # the fewest seeds it pools
    assert ("all tasks", "b", "5") in rows and ("t1", "a", "5") in rows  # 5 seeds: no flag
    assert "- † fewer than 5 seeds back this cell" in text


def _change_a_coefficient(run_dir: Path) -> None:
    """Changes the first coefficient of the first accepted reward program (0.1 -> 0.2)."""
    path = run_dir / "reward_versions" / "attempts.jsonl"
    attempts = [json.loads(line) for line in path.read_text().splitlines()]
    first = next(a for a in attempts if a.get("accepted"))
    code, n = re.subn(r"\b(\d+)\.(\d+) \*", lambda m: f"{m[1]}.{m[2]}1 *", first["code"],
                      count=1)
    assert n == 1, "no coefficient in the first accepted program"
    first["code"] = code
    path.write_text("".join(json.dumps(a) + "\n" for a in attempts))


def _change_one_byte(path: Path) -> None:
    """Changes the last digit of a file (the last evaluation's return)."""
    data = bytearray(path.read_bytes())
    i = max(i for i, b in enumerate(data) if chr(b).isdigit())
    data[i] = ord("1") if data[i] != ord("1") else ord("2")
    path.write_bytes(bytes(data))


def test_coincidence_is_detected_from_the_files_and_marked(paper, built, tmp_path,
                                                           monkeypatch):
    _methods, _curves, _ = paper
    root = tmp_path / "runs"
    _copy_run(built["vgrs"], root, "vgrs")
    twin = _copy_run(built["vgrs"], root, "twin")
    found = _methods.coincidences(root)
    assert [(c.task, c.methods, c.seeds, c.programs) for c in found] == \
        [("maze_wall", ("twin", "vgrs"), (0,), True)]
    table = _table(root, tmp_path / "t")
    assert "| smoke | maze_wall | twin ‡ |" in table
    assert "| smoke | maze_wall | vgrs ‡ |" in table
    assert "‡ twin = vgrs on maze_wall [smoke] under the offline stand-ins: identical " \
           "evaluations and reward programs" in table
    drawn = {}
    monkeypatch.setattr(_curves.plt, "close", lambda fig: drawn.setdefault("fig", fig))
    from benchmark.harness.results import SUCCESS, load_results

    df = load_results(root)
    _curves.draw_curves(df[df["metric"] == SUCCESS], root, tmp_path / "f.png", "y", "t")
    fig = drawn["fig"]
    assert all(ax.get_legend() is None for ax in fig.axes)  # one legend, the figure's
    (legend,) = fig.legends
    assert sorted(t.get_text() for t in legend.get_texts()) == \
        ["twin ‡ [smoke], n=1", "vgrs ‡ [smoke], n=1"]
    assert any("‡ twin = vgrs on maze_wall" in t.get_text() for t in fig.texts)

    program = twin / "reward_versions" / "attempts.jsonl"
    saved = program.read_bytes()
    _change_a_coefficient(twin)
    assert _methods.coincidences(root) == []  # one reward program differs
    program.write_bytes(saved)
    assert len(_methods.coincidences(root)) == 1
    _change_one_byte(twin / "evals.csv")
    assert _methods.coincidences(root) == []  # one byte of one evaluation differs


def test_live_models_and_uninformative_runs_are_not_called_coincident(paper, built, tmp_path):
    _methods, _, _ = paper
    live = tmp_path / "live"
    _copy_run(built["vgrs"], live, "vgrs")
    _copy_run(built["vgrs"], live, "twin",
              fm_models={"coder": "openai/gpt-4o", "critic": "openai/gpt-4o"})
    assert _methods.coincidences(live) == []
    # No reward programs and evaluations that never change (every episode at the time
    # limit): identical files say nothing about the methods.
    rows = (built["direct_vlm"] / "evals.csv").read_text().splitlines()[1:]
    assert len(rows) > 1 and len({r.split(",", 1)[1] for r in rows}) == 1
    flat = tmp_path / "flat"
    for method in ("direct_vlm", "twin"):
        _copy_run(built["direct_vlm"], flat, method)
    assert _methods.coincidences(flat) == []


def test_scripted_stand_ins_are_labelled(paper, built, tmp_path):
    _methods, _, _ = paper
    root = tmp_path / "runs"
    _copy_run(built["cap"], root, "cap")
    _copy_run(built["cap"], root, "cap_live", fm_models={"policy": "openai/x"})
    _copy_run(built["direct_vlm"], root, "direct_vlm")
    assert _methods.scripted_cells(root) == {
        ("smoke", "maze", "cap"): "policy: the task's scripted controller",
        ("smoke", "pick_place", "direct_vlm"): "planner: the task's scripted route planner"}
    table = _table(root, tmp_path / "t")
    assert "| smoke | maze | cap (scripted stand-in) |" in table
    assert "| smoke | maze | cap_live |" in table
    assert "| smoke | pick_place | direct_vlm (scripted stand-in) |" in table


def test_the_legend_names_each_line_once_with_its_seeds_per_panel(paper):
    import pandas as pd

    _, _curves, _ = paper
    rows = [("quick", task, method, seed)
            for task, seeds in (("maze", 3), ("bin", 2)) for method in ("sac", "vgrs")
            for seed in range(seeds)] + [("quick", "maze", "hier", 0)]
    df = pd.DataFrame(rows, columns=["profile", "task", "method", "seed"])
    entries = _curves._entries(df, ["vgrs", "hier", "sac"], {}, [])
    assert [e.label for e in entries.values()] == \
        ["vgrs [quick], n=2-3", "hier [quick], n=1", "sac [quick], n=2-3"]
    assert entries[("quick", "vgrs")].color != entries[("quick", "sac")].color
