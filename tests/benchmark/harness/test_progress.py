"""The sweep's ETA estimator and live-table rows, on fixed numbers (no terminal, no runs)."""

import io
from pathlib import Path
from types import SimpleNamespace

import pytest

from benchmark.harness.progress import PlainDisplay, estimate_eta, table_rows
from benchmark.harness.sweep import RunState


def _state(method: str, seed: int, state: str = "pending", total: int = 1000,
           profile: str = "quick", **kw) -> RunState:
    spec = SimpleNamespace(task="reach", method=method, seed=seed)
    planned = SimpleNamespace(spec=spec, profile=SimpleNamespace(name=profile),
                              run_dir=Path(f"/nonexistent/{profile}/reach/{method}/seed{seed}"))
    return RunState(planned, state=state, total=total, **kw)  # type: ignore[arg-type]


def _sweep() -> list[RunState]:
    return [
        # sac: 1000 steps in 100 s, then 500 in 50 s: 10 steps/s; start-up 5 s each.
        _state("sac", 0, "finished", step=1000, started=5, first_step=0, first_at=10,
               last_at=110),
        _state("sac", 1, "running", step=500, started=200, first_step=0, first_at=205,
               last_at=255),
        _state("sac", 2),
        # random: measured only on disk (40 steps/s), one run left.
        _state("random", 0, "skipped", step=1000, disk_rate=40.0),
        _state("random", 1),
        # hier: never measured: the mean of the measured methods, (10 + 40) / 2.
        _state("hier", 0),
    ]


def test_eta_adds_each_runs_steps_left_at_its_methods_measured_rate():
    eta = estimate_eta(_sweep(), workers=2, now=260)
    assert eta.rates == {"sac": (10.0, "sweep"), "random": (40.0, "disk")}
    assert eta.startup_s == 5
    run = "/nonexistent/quick/reach/{}".format
    assert eta.per_run == {run("sac/seed1"): 50.0,            # 500 left at 10/s
                           run("sac/seed2"): 105.0,           # 5 s start-up + 1000 at 10/s
                           run("random/seed1"): 30.0,         # 5 + 1000 at 40/s
                           run("hier/seed0"): 45.0}           # 5 + 1000 at 25/s
    assert eta.seconds == pytest.approx(230 / 2)
    # Four workers for four runs: the longest run bounds the sweep, not the sum over workers.
    assert estimate_eta(_sweep(), workers=4, now=260).seconds == 105.0
    assert eta.basis() == ("steps/s of random 40, sac 10 (this sweep and finished runs on "
                           "disk); hier not measured yet: their mean")


def test_the_eta_holds_steady_across_a_new_run_and_says_when_it_has_no_rate():
    states = _sweep()
    before = estimate_eta(states, workers=1, now=260).seconds
    states[2].started_now()  # a new run starts: no report of its own yet
    states[2].started -= 1   # one second into its start-up
    after = estimate_eta(states, workers=1, now=states[2].started + 1).seconds
    assert after is not None and before is not None and after == pytest.approx(before - 1)
    fresh = [_state("sac", 0, "running", started=1.0), _state("sac", 1)]
    eta = estimate_eta(fresh, workers=1, now=2.0)
    assert eta.seconds is None and eta.basis() == "no step rate measured yet"


def test_table_rows_always_show_running_runs_and_failures_and_count_the_rest():
    states = []
    for i in range(65):  # the running runs come late, where a table of the first rows ends
        state = ("finished" if i < 41 else "skipped" if i < 44 else "failed" if i < 56
                 else "running" if i in (60, 63) else "pending")
        timing = {"step": 300, "started": 0, "first_step": 0, "first_at": 1, "last_at": 31}
        states.append(_state("sac", i, state, **(timing if state == "running" else {})))
    rows = table_rows(states, estimate_eta(states, workers=2, now=40))
    labels = [row[0] for row in rows]
    assert labels[:2] == ["reach/sac/seed60", "reach/sac/seed63"]
    assert rows[0][1:] == ("running", "300/1000", "0:01:10")  # 700 left at 10 steps/s
    assert labels[2:12] == [f"reach/sac/seed{i}" for i in range(44, 54)]
    assert labels[12:] == ["2 more failed or interrupted", "41 finished, 3 skipped",
                           "7 pending"]


def test_plain_display_prints_a_line_per_state_change_with_the_eta_basis():
    stream = io.StringIO()
    display = PlainDisplay(1, stream, describe=lambda s: f"verdict of {s.label}")
    states = [_state("sac", 0), _state("sac", 1)]
    display.start(states)
    states[0].started_now()
    display.update(states)
    display.update(states)  # no change, no line
    states[0].report("running", 0, 1000)
    states[0].report("running", 1000, 1000)
    states[0].state = "finished"
    display.update(states)
    lines = stream.getvalue().splitlines()
    assert lines[0] == "sweep: 2 runs, 2 to run, 0 already finished, 1 workers"
    assert lines[1] == "[0/2] reach/sac/seed0: running (0/1000 steps) eta -"
    assert lines[2].startswith("[1/2] reach/sac/seed0: finished (1000/1000 steps) eta ")
    assert lines[2].endswith(": verdict of reach/sac/seed0")
    assert lines[3] == "  eta from steps/s of sac (this sweep)"
    assert len(lines) == 4


def test_two_runs_with_one_label_are_followed_apart():
    # reproduce replays quick's and the budget study's seed 0 of one method side by side:
    # the same label, two folders. Each change is printed once, and each run has its ETA.
    stream = io.StringIO()
    display = PlainDisplay(2, stream)
    states = [_state("sac", 0, "running", started=5, first_step=0, first_at=10, last_at=110,
                     show_profile=True),
              _state("sac", 0, "running", total=5000, profile="budget", started=5,
                     show_profile=True)]
    assert [s.label for s in states] == ["quick/reach/sac/seed0", "budget/reach/sac/seed0"]
    display.start(states)
    states[0].step, states[0].state = 1000, "finished"  # 1000 steps in 100 s: 10 steps/s
    for _ in range(3):
        display.update(states)
    lines = stream.getvalue().splitlines()[1:]
    assert sum("finished (1000/1000 steps)" in line for line in lines) == 1
    assert sum("running (0/5000 steps)" in line for line in lines) == 1
    eta = estimate_eta(states, workers=2, now=120)
    assert eta.per_run == {"/nonexistent/budget/reach/sac/seed0": 500.0}  # 5000 at 10/s


def test_the_live_table_shows_the_rows_and_what_its_eta_rests_on():
    from rich.console import Console

    from benchmark.harness.progress import RichDisplay

    states = _sweep()
    console = Console(width=120, record=True, file=io.StringIO())
    console.print(RichDisplay(2)._table(states))
    text = console.export_text()
    assert "reach/sac/seed1" in text and "1 finished, 1 skipped" in text and "3 pending" in text
    assert "eta from steps/s of random 40, sac 10" in text


def test_a_finished_run_on_disk_gives_its_rate_from_its_manifest(tmp_path):
    import json

    from benchmark.harness.sweep import _manifest_rate

    manifest = {"created": "2026-01-02T03:04:05+0000", "finished": "2026-01-02T03:05:45+0000",
                "attempts": 1}
    (tmp_path / "manifest.json").write_text(json.dumps(manifest))
    assert _manifest_rate(tmp_path, 20_000) == 200.0  # 20,000 steps in 100 s
    # A resumed run's "created" is its first start: its rate would mislead.
    (tmp_path / "manifest.json").write_text(json.dumps({**manifest, "attempts": 2}))
    assert _manifest_rate(tmp_path, 20_000) is None
    (tmp_path / "manifest.json").write_text("{not json")
    assert _manifest_rate(tmp_path, 20_000) is None


def test_a_sweep_of_several_profiles_names_the_profile_in_each_label(tmp_path):
    from benchmark.harness.runner import RunSpec, plan
    from benchmark.harness.sweep import initial_states

    one = [plan(RunSpec("smoke", "reach", "random", 0), tmp_path)]
    assert [s.label for s in initial_states(one)] == ["reach/random/seed0"]
    both = [*one, plan(RunSpec("quick", "reach", "random", 0), tmp_path)]
    assert [s.label for s in initial_states(both)] == ["smoke/reach/random/seed0",
                                                       "quick/reach/random/seed0"]
