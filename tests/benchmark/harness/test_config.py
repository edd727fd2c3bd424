from pathlib import Path

import pytest

from benchmark.floor.errors import ConfigError, UnknownNameError
from benchmark.harness.config import (
    PROFILE_DIR,
    RunConfig,
    build_config,
    describe_config,
    flat_config,
    load_profile,
    nest_flat,
    resolve,
)
from methods import METHODS


@pytest.mark.parametrize("name", sorted(p.stem for p in PROFILE_DIR.glob("*.toml")))
def test_builtin_profiles_resolve_for_every_task_and_method(name):
    from envs import TASKS
    from methods import METHODS

    profile = load_profile(name)
    for task in TASKS:
        for method in METHODS:
            if METHODS.get(method).supports(TASKS.get(task)) is not None:
                continue
            cfg = resolve(profile, task, method)
            assert cfg.run.total_steps >= cfg.run.eval_every or cfg.run.total_steps == 0


def test_task_section_overrides_the_profile_default():
    cfg = resolve(load_profile("quick"), "reach", "random")
    assert cfg.run.total_steps == 10_000


def _write(tmp_path: Path, text: str) -> Path:
    path = tmp_path / "mine.toml"
    path.write_text(text)
    return path


def test_part_tables_reach_every_method_that_has_the_part(tmp_path):
    profile = load_profile(str(_write(tmp_path, (
        "[agent]\nhidden = 32\n[two_level]\nk = 3\n"
        "[methods.vgrs.agent]\nhidden = 48\n"
        "[tasks.maze.agent]\nlayers = 1\n"))))
    assert resolve(profile, "reach", "sac").method.agent.hidden == 32
    assert resolve(profile, "reach", "hier").method.two_level.k == 3
    assert resolve(profile, "reach", "vgrs").method.agent.hidden == 48  # [methods.M] wins
    assert resolve(profile, "maze", "vgrs").method.agent.layers == 1
    assert resolve(profile, "reach", "vgrs").method.agent.layers != 1
    resolve(profile, "reach", "random")  # a Config without these parts takes none of them
    with pytest.raises(ConfigError, match="did you mean 'hidden'"):
        load_profile(str(_write(tmp_path, "[agent]\nhiden = 3\n")))
    with pytest.raises(ConfigError, match="must be int"):
        load_profile(str(_write(tmp_path, '[tasks.maze.agent]\nlayers = "2"\n')))


def test_a_part_field_given_flat_names_its_part(tmp_path):
    with pytest.raises(ConfigError, match="did you mean 'feedback.window'"):
        load_profile(str(_write(tmp_path, "[methods.vgrs]\nwindow = 3\n")))
    with pytest.raises(ConfigError, match="did you mean 'two_level.k'"):
        resolve(load_profile("smoke"), "maze", "vgrs", ("method.k=3",))
    with pytest.raises(ConfigError, match="is a part of the config"):
        load_profile(str(_write(tmp_path, "[methods.vgrs]\nagent = 3\n")))


def test_overrides_reach_parts_by_name_and_by_method():
    profile = load_profile("smoke")
    assert resolve(profile, "maze", "vgrs", ("agent.hidden=24",)).method.agent.hidden == 24
    assert resolve(profile, "maze", "vgrs", ("method.agent.hidden=24",)).method.agent.hidden == 24
    assert resolve(profile, "maze", "vgrs", ("vgrs.two_level.k=4",)).method.two_level.k == 4
    assert resolve(profile, "maze", "sac", ("two_level.k=4",)).method.agent.hidden == 64
    assert resolve(profile, "maze", "hier", ("vgrs.two_level.k=4",)).method.two_level.k == 10
    with pytest.raises(ConfigError, match="did you mean 'agent'"):
        resolve(profile, "maze", "vgrs", ("agnet.hidden=3",))


def test_describe_config_prints_each_part_with_its_docstrings():
    text = describe_config("vgrs", "quick", "maze")
    for title in ("[run]", "[agent]", "[two_level]", "[feedback]", "[methods.vgrs]"):
        assert title in text
    assert "hidden = 128" in text and "Units per hidden layer" in text
    assert "n_batches = 10" in text and "high_future_p = 0.0" in text


def test_configs_are_flat_in_schema_1_manifests_and_nest_back():
    cls = METHODS.get("vgrs").Config
    nested = nest_flat(cls, {"hidden": 8, "k": 3, "window": 4, "max_repairs": 1})
    assert nested == {"agent": {"hidden": 8}, "two_level": {"k": 3}, "feedback": {"window": 4},
                      "max_repairs": 1}
    assert flat_config(cls, hidden=8, k=3).two_level.k == 3


def test_unknown_key_names_the_key_the_file_and_the_closest(tmp_path):
    path = _write(tmp_path, "[run]\ntotl_steps = 10\n")
    with pytest.raises(ConfigError) as err:
        load_profile(str(path))
    msg = str(err.value)
    assert "'totl_steps'" in msg and str(path) in msg and "did you mean 'total_steps'" in msg


def test_wrong_type_is_an_error_not_a_cast(tmp_path):
    path = _write(tmp_path, '[run]\ntotal_steps = "100"\n')
    with pytest.raises(ConfigError, match="must be int, got str"):
        load_profile(str(path))


def test_unknown_method_and_task_sections(tmp_path):
    with pytest.raises(ConfigError, match="did you mean 'random'"):
        load_profile(str(_write(tmp_path, "[methods.randon]\naction_scale = 0.5\n")))
    with pytest.raises(ConfigError, match="did you mean 'reach'"):
        load_profile(str(_write(tmp_path, "[tasks.raech.run]\ntotal_steps = 5\n")))


def test_malformed_toml_and_missing_profile(tmp_path):
    with pytest.raises(ConfigError, match="not valid TOML"):
        load_profile(str(_write(tmp_path, "[run\n")))
    with pytest.raises(UnknownNameError, match="did you mean 'smoke'"):
        load_profile("smok")


def test_overrides_are_typed_against_the_dataclass():
    profile = load_profile("smoke")
    cfg = resolve(profile, "reach", "random",
                  ("run.total_steps=50", "method.action_scale=0.5", "random.action_scale=0.25"))
    assert cfg.run.total_steps == 50
    assert cfg.method.action_scale == 0.25  # the later override wins
    assert isinstance(cfg.method.action_scale, float)
    with pytest.raises(ConfigError, match="must be int"):
        resolve(profile, "reach", "random", ("run.total_steps=1.5",))
    with pytest.raises(ConfigError, match="section"):
        resolve(profile, "reach", "random", ("nosuch.key=1",))
    with pytest.raises(ConfigError, match="section.key=value"):
        resolve(profile, "reach", "random", ("total_steps=1",))


def test_values_are_validated():
    with pytest.raises(ConfigError, match=r"eval_every = 0 in \[run\] of x.toml is out of "
                       r"range: it must be >= 1 \(Steps between evaluations"):
        build_config(RunConfig, {"eval_every": 0}, "[run]", "x.toml")


def test_profiles_live_in_the_package():
    assert {p.stem for p in PROFILE_DIR.glob("*.toml")} >= {"smoke", "quick", "paper"}


def test_a_method_runs_only_on_the_tasks_it_supports(monkeypatch, tmp_path):
    from conftest import contract_pairs

    from benchmark.harness.sweep import plan_sweep
    from envs import TASKS
    from methods import METHODS
    from methods.random import RandomPolicy

    class FetchOnly(RandomPolicy):
        """Random actions, declared for Fetch tasks only (a test double)."""

        @classmethod
        def supports(cls, task):
            return None if task.name in ("reach", "pick_place") else "needs a Fetch arm"

    FetchOnly.name = "fetch_only"
    monkeypatch.setitem(METHODS._items, "fetch_only", FetchOnly)
    assert resolve(load_profile("smoke"), "reach", "fetch_only").method is not None
    with pytest.raises(ConfigError, match="does not run on task 'kitchen': needs a Fetch arm"):
        resolve(load_profile("smoke"), "kitchen", "fetch_only")
    tasks = {t for m, t in contract_pairs() if m == "fetch_only"}
    assert tasks == {"reach", "pick_place"} and "kitchen" in TASKS
    # A sweep over "all" methods leaves the pair out; naming it is an error.
    runs = plan_sweep(["reach", "kitchen"], ["fetch_only"], [0], "smoke", (), tmp_path,
                      only_supported=True)
    assert [r.spec.task for r in runs] == ["reach"]
    with pytest.raises(ConfigError, match="does not run on task 'kitchen'"):
        plan_sweep(["kitchen"], ["fetch_only"], [0], "smoke", (), tmp_path)


@pytest.mark.parametrize("task", ["pick_place", "bin", "kitchen"])
def test_quick_takes_the_learning_studys_setting_on_the_manipulation_tasks(task):
    # The reference sweep's budgets and levers come from the learning study
    # (docs/learning-study.md): each studied method gets the same method config and the same
    # number of steps in both profiles; only how often the run is evaluated may differ.
    import dataclasses

    quick, study = load_profile("quick"), load_profile("learning")
    for method in ("vgrs", "hier", "sac", "l2r"):
        ours, theirs = resolve(quick, task, method), resolve(study, task, method)
        assert dataclasses.asdict(ours.method) == dataclasses.asdict(theirs.method), method
        assert ours.run.total_steps == theirs.run.total_steps == 150_000, method
