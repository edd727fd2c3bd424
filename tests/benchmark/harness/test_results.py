import math

from benchmark.harness.results import COLUMNS, final_success, load_results, markdown_table
from benchmark.harness.runner import RunSpec, execute, plan


def test_sweep_folders_load_into_one_tidy_table(tmp_path):
    for seed in (0, 1):
        execute(plan(RunSpec("smoke", "reach", "random", seed), tmp_path))
    df = load_results(tmp_path)
    assert list(df.columns) == COLUMNS
    assert set(df["seed"]) == {0, 1}
    assert {"eval/success_rate", "eval/return", "train/episode_return"} <= set(df["metric"])
    evals = df[df["metric"] == "eval/success_rate"]
    assert len(evals) == 2 * 3  # two seeds, evaluations at 0, 100, 200

    table = final_success(df)
    assert len(table) == 1 and table.iloc[0]["n"] == 2
    last = evals[evals["step"] == 200]["value"]
    assert math.isclose(table.iloc[0]["mean"], last.mean())
    assert [seed for seed, _ in table.iloc[0]["seeds"]] == [0, 1]
    md = markdown_table(table)
    by_seed = ", ".join(f"{seed}: {100 * v:.0f}" for seed, v in
                        zip(evals[evals["step"] == 200]["seed"], last, strict=True))
    assert md.splitlines()[2].startswith("| smoke | reach | random |")
    assert f"| 2 | {by_seed} |" in md.splitlines()[2]


def test_unfinished_runs_are_left_out_unless_asked(tmp_path):
    planned = plan(RunSpec("smoke", "reach", "random", 0), tmp_path)
    execute(planned)
    manifest = planned.run_dir / "manifest.json"
    manifest.write_text(manifest.read_text().replace('"finished"', '"running"'))
    assert load_results(tmp_path).empty
    assert not load_results(tmp_path, include_unfinished=True).empty


def test_a_cell_with_a_run_made_without_portable_numerics_says_so():
    import pandas as pd

    from benchmark.harness.results import SUCCESS, final_success, markdown_table

    rows = [{"profile": "quick", "task": "maze", "method": m, "seed": 0, "run_id": m,
             "step": 100, "metric": SUCCESS, "value": 0.5} for m in ("sac", "hier")]
    runs = pd.DataFrame([{"profile": "quick", "task": "maze", "method": m, "run_id": m,
                          "models": "no foundation model", "scripted": False,
                          "native": m == "hier"} for m in ("sac", "hier")])
    table = markdown_table(final_success(pd.DataFrame(rows), runs))
    assert "| quick | maze | hier (native numerics) | 50.0 |" in table
    assert "| quick | maze | sac | 50.0 |" in table


def test_a_cell_has_the_bootstrap_interval_of_its_mean_and_one_seed_has_none():
    import numpy as np
    import pandas as pd

    from benchmark.harness.results import SUCCESS
    from benchmark.harness.seed_stats import bootstrap_ci, iqm, mean_ci

    values = {"sac": [0.2, 0.4, 0.9], "hier": [0.5]}
    rows = [{"profile": "quick", "task": "maze", "method": m, "seed": s, "run_id": f"{m}{s}",
             "step": 100, "metric": SUCCESS, "value": v}
            for m, vs in values.items() for s, v in enumerate(vs)]
    table = final_success(pd.DataFrame(rows)).set_index("method")
    lo, hi = table.loc["sac", ["ci_lo", "ci_hi"]]
    assert 0.2 <= lo < np.mean(values["sac"]) < hi <= 0.9
    assert (lo, hi) == mean_ci(np.array(values["sac"]))  # seeded: the same every time
    assert np.isnan(table.loc["hier", "ci_lo"]) and np.isnan(table.loc["hier", "ci_hi"])
    md = markdown_table(table.reset_index())
    assert "| 50.0 | - | - | 1 | 0: 50 |" in md
    assert f"| {100 * np.mean(values['sac']):.1f} | [{100 * lo:.1f}, {100 * hi:.1f}] |" in md
    # one draw of resamples serves both statistics: the mean's interval is the same alone
    both = bootstrap_ci([np.array(values["sac"])], [np.mean, iqm])
    assert both[0] == (lo, hi)
    assert np.isnan(bootstrap_ci([np.array([0.3])], [np.mean, iqm])).all()


def test_a_difference_interval_excludes_zero_only_where_the_seeds_separate():
    import numpy as np

    from benchmark.harness.seed_stats import difference_ci

    apart = difference_ci(np.array([0.9, 0.95, 1.0]), np.array([0.1, 0.2, 0.15]))
    assert 0.7 <= apart[0] < apart[1] <= 0.9
    overlap = difference_ci(np.array([0.2, 0.8, 0.5]), np.array([0.3, 0.7, 0.4]))
    assert overlap[0] < 0 < overlap[1]
    assert overlap == difference_ci(np.array([0.2, 0.8, 0.5]), np.array([0.3, 0.7, 0.4]))
    assert np.isnan(difference_ci(np.array([0.9, 1.0]), np.array([0.1]))).all()
