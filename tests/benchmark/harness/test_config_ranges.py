"""Valid ranges of numeric config fields: every field has one, resolve enforces it before any
run folder exists, and the CLI refuses with exit 2 and writes nothing."""

import dataclasses
import subprocess
import sys
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated

import pytest

from benchmark.floor.errors import ConfigError
from benchmark.floor.fm.config import FMConfig
from benchmark.floor.ranges import Range, check_ranges, declared_ranges
from benchmark.harness.config import (
    RunConfig,
    build_config,
    load_profile,
    part_tables,
    parts_of,
    resolve,
)
from envs import TASKS
from methods import METHODS
from methods.core.hierarchy import TwoLevelConfig
from methods.core.sac import AgentConfig

REPO = Path(__file__).resolve().parents[3]
CONFIGS = [RunConfig, FMConfig, *part_tables().values(), *(METHODS.get(m).Config for m in METHODS)]
field_ranges = declared_ranges


def _numeric(hint) -> bool:
    if typing.get_origin(hint) in (typing.Union, types.UnionType):
        return any(_numeric(h) for h in typing.get_args(hint))
    return hint in (int, float)


def _without_range(cls: type) -> list[str]:
    hints, ranges = typing.get_type_hints(cls), field_ranges(cls)
    return [f.name for f in dataclasses.fields(cls) if _numeric(hints[f.name])
            and f.name not in ranges]


@pytest.mark.parametrize("cls", CONFIGS, ids=lambda c: c.__name__)
def test_every_numeric_field_has_a_range_that_its_default_satisfies(cls):
    assert _without_range(cls) == [], f"{cls.__name__}: declare a Range for these fields"
    for f in dataclasses.fields(cls):
        rng = field_ranges(cls).get(f.name)
        assert rng is None or f.default in rng, (cls.__name__, f.name, f.default, str(rng))


def test_a_numeric_field_without_a_range_is_found():
    @dataclass(frozen=True)
    class Sloppy:
        declared: Annotated[int, Range(ge=1)] = 1
        """A field with a range."""
        forgotten: float = 0.5
        """A field someone added without one."""
        maybe: int | None = None
        """An optional number."""
        name: str = "x"
        """Not a number."""

    assert _without_range(Sloppy) == ["forgotten", "maybe"]


def test_every_part_is_defined_once_and_named_alike_by_every_method():
    assert set(part_tables()) == {"agent", "two_level", "demos", "feedback"}
    assert sum("agent" in parts_of(METHODS.get(m).Config) for m in METHODS) >= 10


def test_range_reads_as_its_bounds():
    assert str(Range(gt=0)) == "> 0" and str(Range(ge=1)) == ">= 1"
    assert str(Range(ge=0, le=1)) == "in [0, 1]" and str(Range(gt=0, le=1)) == "in (0, 1]"
    assert str(Range(ge=0, lt=1)) == "in [0, 1)" and str(Range(le=8)) == "<= 8"
    assert 0 not in Range(gt=0) and 1e-9 in Range(gt=0) and 1 in Range(ge=0, lt=1.5)
    assert 1 not in Range(ge=0, lt=1) and 1.0 in Range(gt=0, le=1)
    for bad in (float("nan"), float("inf"), True, "1", None):
        assert bad not in Range(), bad


def _outside(rng: Range, integer: bool) -> list:
    """Values just past each bound (and the non-finite ones a float field could be given)."""
    values = [] if integer else [float("inf"), float("nan")]
    if rng.gt is not None:
        values.append(rng.gt)
    if rng.ge is not None:
        values.append(rng.ge - 1)
    if rng.lt is not None:
        values.append(rng.lt)
    if rng.le is not None:
        values.append(rng.le + 1)
    return [int(v) if integer else v for v in values]


def _edges(rng: Range) -> list:
    return [b for b in (rng.ge, rng.le) if b is not None]


def _a_task(method: str) -> str:
    return next(t for t in TASKS.names() if METHODS.get(method).supports(TASKS.get(t)) is None)


METHOD_REFUSES = {("dac", "demos.episodes", 0)}
"""A part's edge value that a method refuses for a reason of its own (DAC imitates a
demonstration), with a message naming the field."""


@pytest.mark.parametrize("method", METHODS.names())
def test_resolve_refuses_every_field_just_outside_its_range(method):
    profile, task = load_profile("smoke"), _a_task(method)
    config = METHODS.get(method).Config
    for part, cls in [("", config), *((f"{p}.", c) for p, c in parts_of(config).items())]:
        hints = typing.get_type_hints(cls)
        for field, rng in field_ranges(cls).items():
            integer, key = hints[field] is int, f"method.{part}{field}"
            for value in _outside(rng, integer):
                with pytest.raises(ConfigError) as err:
                    resolve(profile, task, method, (f"{key}={value!r}",))
                assert str(err.value).startswith(f"{key} = {value!r} is out of range: "
                                                  f"it must be {rng} ("), str(err.value)
            for value in _edges(rng):  # an inclusive bound is itself valid
                value = int(value) if integer else float(value)
                if (method, f"{part}{field}", value) in METHOD_REFUSES:
                    with pytest.raises(ConfigError, match=f"{part}{field} must be"):
                        resolve(profile, task, method, (f"{key}={value!r}",))
                    continue
                resolved = resolve(profile, task, method, (f"{key}={value!r}",)).method
                holder = getattr(resolved, part[:-1]) if part else resolved
                assert getattr(holder, field) == value


@pytest.mark.parametrize("cls,section", [(RunConfig, "run"), (FMConfig, "fm")])
def test_resolve_refuses_run_and_fm_values_outside_their_range(cls, section):
    profile, hints = load_profile("smoke"), typing.get_type_hints(cls)
    for field, rng in field_ranges(cls).items():
        for value in _outside(rng, hints[field] is int):
            with pytest.raises(ConfigError, match=rf"^{section}\.{field} = .* is out of range"):
                resolve(profile, "reach", "random", (f"{section}.{field}={value!r}",))


def test_the_message_names_the_key_the_value_the_range_and_the_fields_meaning():
    with pytest.raises(ConfigError) as err:
        resolve(load_profile("smoke"), "reach", "sac", ("method.agent.update_ratio=-1",))
    assert str(err.value) == ("method.agent.update_ratio = -1 is out of range: it must be > 0 "
                              "(Gradient steps per environment step)")
    # An override of another method's section is checked too, though this run ignores it.
    with pytest.raises(ConfigError, match=r"^saga\.disc_updates_per_episode = 0 .*>= 1 .*"
                       "set adv_weight=0 to ablate"):
        resolve(load_profile("smoke"), "reach", "sac", ("saga.disc_updates_per_episode=0",))


def test_a_profile_value_out_of_range_names_the_file_and_the_section(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text("[two_level]\nk = 0\n")
    with pytest.raises(ConfigError) as err:
        load_profile(str(path))
    assert str(err.value).startswith(
        f"k = 0 in [two_level] of {path} is out of range: it must be >= 1")
    path.write_text("[tasks.reach.methods.vgrs.feedback]\nwindow = 1\n")
    with pytest.raises(ConfigError, match=r"window = 1 in \[tasks.reach.methods.vgrs.feedback\] "
                       r"of .* must be >= 2 \(.*a slope needs two averages\)"):
        load_profile(str(path))


def test_a_config_built_directly_checks_its_declared_ranges():
    with pytest.raises(ValueError, match=r"^hidden = 0 is out of range: it must be >= 1"):
        AgentConfig(hidden=0)
    with pytest.raises(ValueError, match=r"^k = 0 is out of range"):
        TwoLevelConfig(k=0)
    with pytest.raises(ValueError, match=r"^backoff_s = -1.0 is out of range"):
        FMConfig(backoff_s=-1.0)
    with pytest.raises(ConfigError, match=r"total_steps = -5 in \[run\] of x.toml"):
        build_config(RunConfig, {"total_steps": -5}, "[run]", "x.toml")
    check_ranges(RunConfig())  # the defaults pass


PROBES = [
    ("sac", "method.agent.update_ratio=-1",
     "method.agent.update_ratio = -1 is out of range: it must be > 0 (Gradient steps per "
     "environment step)"),
    ("sac", "method.agent.hidden=0", "method.agent.hidden = 0 is out of range: it must be >= 1 "
     "(Units per hidden layer"),
    ("sac", "method.agent.batch_size=-4",
     "method.agent.batch_size = -4 is out of range: it must be >= 1"),
    ("sac", "fm.backoff_s=-1", "fm.backoff_s = -1 is out of range: it must be >= 0 (First "
     "backoff delay"),
]


@pytest.mark.parametrize("method,override,message", PROBES, ids=[p[1] for p in PROBES])
def test_cli_refuses_with_exit_2_and_writes_nothing(tmp_path, method, override, message):
    done = subprocess.run(
        [sys.executable, "-m", "benchmark.cli.main", "run", "--task", "reach", "--method",
         method, "--profile", "smoke", "--progress", "none", "--results", str(tmp_path),
         "--set", override], cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert message in done.stderr and "Traceback" not in done.stderr
    assert list(tmp_path.iterdir()) == []  # no run folder, no .lock


def test_a_sweep_refuses_before_any_run_and_writes_nothing(tmp_path):
    # The random runs are valid; the sac runs are refused, so none of them starts.
    done = subprocess.run(
        [sys.executable, "-m", "benchmark.cli.main", "sweep", "--tasks", "reach",
         "--methods", "random,sac", "--seeds", "0-1", "--profile", "smoke", "--plain",
         "--results", str(tmp_path), "--set", "sac.agent.hidden=0"],
        cwd=REPO, capture_output=True, text=True, timeout=300)
    assert done.returncode == 2, done.stderr
    assert "sac.agent.hidden = 0 is out of range" in done.stderr and "Traceback" not in done.stderr
    assert list(tmp_path.iterdir()) == []
