"""Profiles (TOML), frozen config dataclasses and typed ``--set`` overrides.

A profile file has this shape (every section optional)::

    description = "..."
    [run]                      # RunConfig: the harness schedule
    [agent]                    # fields shared by method Configs (each method takes the
                               # ones its Config has: networks, batch, exploration, ...)
    [methods.<method>]         # that method's Config
    [tasks.<task>.run]         # RunConfig overrides for one task
    [tasks.<task>.agent]
    [tasks.<task>.methods.<method>]
    [fm]                       # FMConfig: models of the FM roles, sampling, budget

A run's config resolves as: dataclass defaults < [run] / [agent] < [methods.M] <
[tasks.T.run] / [tasks.T.agent] < [tasks.T.methods.M] < --set.
Every key and value is checked against the dataclass it configures; mistakes name the key,
the file and the closest valid key.

Every numeric field has a valid range, checked here before a config is built (so before any
run folder exists). A range is declared once, in the annotation of the field where the field
is defined (``hidden: Annotated[int, Range(ge=1)] = 256``, see ``benchmark/floor/ranges.py``). A
method's Config that spells out a shared group's fields (``AgentConfig``, ``TwoLevelConfig``,
``FeedbackConfig``: tests check that the copies agree) takes the group's ranges by field name
and declares only its own fields' ranges; ``field_ranges`` merges the two. A test fails when a
numeric field of any config has no range.
"""

from __future__ import annotations

import dataclasses
import sys
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from benchmark.floor.errors import ConfigError, UnknownNameError, closest, unknown_name_message
from benchmark.floor.fm.config import FMConfig, with_model_overrides
from benchmark.floor.ranges import (
    AddedLater,
    Range,
    added_later,
    check_ranges,
    declared_ranges,
    out_of_range,
)
from envs import TASKS, get_task
from methods import METHODS, get_method
from methods.core.hierarchy import TwoLevelConfig
from methods.core.reward_synthesis import FeedbackConfig
from methods.core.sac import LEARNER_VERSION, AgentConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PROFILE_DIR = Path(__file__).parent / "profiles"

SHARED_PARTS: tuple[type, ...] = (AgentConfig, TwoLevelConfig, FeedbackConfig)
"""The field groups of the shared learners; a Config with all of a group's fields has its
ranges."""


def field_ranges(cls: type) -> dict[str, Range]:
    """Returns field -> valid Range of the config dataclass ``cls``: those of each shared
    group whose fields it has, then its own declared ones (which win)."""
    names = {f.name for f in dataclasses.fields(cls)}
    out: dict[str, Range] = {}
    for part in SHARED_PARTS:
        if {f.name for f in dataclasses.fields(part)} <= names:
            out.update(declared_ranges(part))
    out.update(declared_ranges(cls))
    return out


def fields_added_later(cls: type) -> frozenset[str]:
    """Returns the fields of the config dataclass ``cls`` marked ``AddedLater``: its own and
    those of each shared group whose fields it has (a copy takes the group's marker, as it
    takes its range)."""
    names = {f.name for f in dataclasses.fields(cls)}
    out = set(added_later(cls))
    for part in SHARED_PARTS:
        if {f.name for f in dataclasses.fields(part)} <= names:
            out |= added_later(part)
    return frozenset(out & names)


def config_identity(config: Any) -> dict[str, Any]:
    """Returns a config dataclass as plain data without the ``AddedLater`` fields that hold
    their default: a field added after results were committed leaves their run ids as they
    were until it is changed (then the run is another configuration, as it should be)."""
    out, added = dataclasses.asdict(config), fields_added_later(type(config))
    for f in dataclasses.fields(config):
        if f.name in added and out[f.name] == f.default:
            del out[f.name]
    return out


@dataclass(frozen=True)
class RunConfig:
    """The harness schedule of one run; the same protocol for every method."""

    total_steps: Annotated[int, Range(ge=0)] = 10_000
    """Environment steps to train for."""
    eval_every: Annotated[int, Range(ge=1)] = 2_000
    """Steps between evaluations; every evaluation is followed by a checkpoint."""
    eval_episodes: Annotated[int, Range(ge=1)] = 10
    """Episodes per evaluation, on the task's fixed eval seeds."""
    torch_threads: Annotated[int, Range(ge=1)] = 1
    """torch intra-op threads (fixed, so results do not depend on the machine's load)."""
    device: str = "cpu"
    """torch device to train on ("cpu" or "cuda")."""
    latency_aware: Annotated[bool, AddedLater("issue 16")] = False
    """Also evaluate a method with a model in the control loop (cap, direct_vlm) as a robot
    runs it: its last action or waypoint held while a call is in flight, for ceil(latency /
    control period) steps (benchmark/harness/evaluation.py); evals.csv then has a
    ``latency_aware_success`` column. Other methods' evaluation is unchanged."""

    def __post_init__(self) -> None:
        check_ranges(self)


@dataclass(frozen=True)
class Profile:
    """A parsed, validated profile file."""

    name: str
    path: Path
    description: str
    data: dict[str, Any]


def profile_path(name_or_path: str) -> Path:
    """Returns the file of a built-in profile name, or the given path to a .toml file."""
    builtin = PROFILE_DIR / f"{name_or_path}.toml"
    if "/" not in name_or_path and builtin.is_file():
        return builtin
    path = Path(name_or_path)
    if path.suffix == ".toml" or "/" in name_or_path:
        if not path.is_file():
            raise ConfigError(f"profile file '{path}' does not exist")
        return path
    known = sorted(p.stem for p in PROFILE_DIR.glob("*.toml"))
    raise UnknownNameError(unknown_name_message("profile", name_or_path, known))


def load_profile(name_or_path: str) -> Profile:
    """Reads and validates a profile against the registered tasks, methods and configs."""
    path = profile_path(name_or_path)
    try:
        data = tomllib.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError) as exc:
        raise ConfigError(f"cannot read profile '{path}': {exc}") from None
    except tomllib.TOMLDecodeError as exc:
        raise ConfigError(f"profile '{path}' is not valid TOML: {exc}") from None
    _check_profile(data, path)
    return Profile(path.stem, path, str(data.get("description", "")), data)


def _check_keys(given: dict[str, Any], valid: list[str], where: str, path: Path) -> None:
    for key in given:
        if key not in valid:
            guess = closest(key, valid)
            hint = f"; did you mean '{guess}'?" if guess else ""
            raise ConfigError(
                f"unknown key '{key}' in {where} of {path}{hint} valid keys: {', '.join(valid)}"
            )


def _section(data: dict[str, Any], key: str, where: str, path: Path) -> dict[str, Any]:
    value = data.get(key, {})
    if not isinstance(value, dict):
        raise ConfigError(f"{where}.{key} in {path} must be a table, got {type(value).__name__}")
    return value


def _check_methods(data: dict[str, Any], where: str, path: Path) -> None:
    for method, values in _section(data, "methods", where, path).items():
        if method not in METHODS:
            raise ConfigError(f"in {path}: {unknown_name_message('method', method, METHODS)}")
        build_config(METHODS.get(method).Config, values, f"[{where}methods.{method}]", path)


def _agent_values(values: dict[str, Any], config_cls: type) -> dict[str, Any]:
    """Returns the [agent] entries that ``config_cls`` has a field for."""
    names = {f.name for f in dataclasses.fields(config_cls)}
    return {k: v for k, v in values.items() if k in names}


def _check_agent(data: dict[str, Any], where: str, path: Path) -> None:
    """Each [agent] key must configure some method; each value must suit every such one."""
    values = _section(data, "agent", where, path)
    configs = {name: METHODS.get(name).Config for name in METHODS}
    known = sorted({f.name for c in configs.values() for f in dataclasses.fields(c)})
    _check_keys(values, known, f"[{where}agent]", path)
    for name, config_cls in configs.items():
        build_config(config_cls, _agent_values(values, config_cls),
                     f"[{where}agent] (as method {name} reads it)", path)


def _check_profile(data: dict[str, Any], path: Path) -> None:
    _check_keys(data, ["description", "run", "agent", "methods", "tasks", "fm"],
                "the top level", path)
    build_config(RunConfig, _section(data, "run", "", path), "[run]", path)
    build_config(FMConfig, _section(data, "fm", "", path), "[fm]", path)
    _check_agent(data, "", path)
    _check_methods(data, "", path)
    for task, values in _section(data, "tasks", "", path).items():
        if task not in TASKS:
            raise ConfigError(f"in {path}: {unknown_name_message('task', task, TASKS)}")
        if not isinstance(values, dict):
            raise ConfigError(f"[tasks.{task}] in {path} must be a table")
        _check_keys(values, ["run", "agent", "methods"], f"[tasks.{task}]", path)
        run_values = _section(values, "run", f"tasks.{task}", path)
        build_config(RunConfig, run_values, f"[tasks.{task}.run]", path)
        _check_agent(values, f"tasks.{task}.", path)
        _check_methods(values, f"tasks.{task}.", path)


def _type_name(hint: Any) -> str:
    return getattr(hint, "__name__", str(hint))


def coerce(value: Any, hint: Any, key: str, where: str, path: Path | str) -> Any:
    """Checks ``value`` against the type annotation ``hint`` and returns it in that type.

    Ints are accepted for floats and lists for tuples; nothing else is converted, so
    ``total_steps = "100"`` is an error rather than a silent cast.
    """

    def fail() -> ConfigError:
        return ConfigError(
            f"value of '{key}' in {where} of {path} must be {_type_name(hint)}, "
            f"got {type(value).__name__} {value!r}"
        )

    origin = typing.get_origin(hint)
    if origin in (typing.Union, types.UnionType):
        for option in typing.get_args(hint):
            if option is type(None) and value is None:
                return None
            try:
                return coerce(value, option, key, where, path)
            except ConfigError:
                continue
        raise fail()
    if origin is tuple:
        args = typing.get_args(hint)
        if not isinstance(value, (list, tuple)):
            raise fail()
        item = args[0] if len(args) == 2 and args[1] is Ellipsis else None
        if item is None and len(args) != len(value):
            raise fail()
        hints = [item] * len(value) if item is not None else list(args)
        return tuple(coerce(v, h, key, where, path) for v, h in zip(value, hints))
    if origin is typing.Literal:
        if value not in typing.get_args(hint):
            raise ConfigError(
                f"value of '{key}' in {where} of {path} must be one of "
                f"{list(typing.get_args(hint))}, got {value!r}"
            )
        return value
    if hint is bool:
        if not isinstance(value, bool):
            raise fail()
        return value
    if hint is int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise fail()
        return value
    if hint is float:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise fail()
        return float(value)
    if hint is str:
        if not isinstance(value, str):
            raise fail()
        return value
    raise ConfigError(f"'{key}' in {where}: unsupported config field type {hint!r}")


def build_config(cls: type, values: dict[str, Any], where: str, path: Path | str,
                 shown_as: str = "") -> Any:
    """Builds the frozen dataclass ``cls`` from ``values``, rejecting unknown or mistyped keys
    and values outside their range.

    ``shown_as`` is the one key of ``values`` as the user wrote it (``method.hidden`` for
    ``--set method.hidden=0``); a refusal names it instead of the section and the file.
    """
    hints = typing.get_type_hints(cls)
    valid = [f.name for f in dataclasses.fields(cls)]
    _check_keys(values, valid, where, Path(path) if not isinstance(path, Path) else path)
    kwargs = {k: coerce(v, hints[k], k, where, path) for k, v in values.items()}
    ranges = field_ranges(cls)
    for key, value in kwargs.items():
        if key in ranges and value is not None and value not in ranges[key]:
            raise ConfigError(out_of_range(cls, key, values[key], ranges[key], shown_as,
                                           "" if shown_as else f" in {where} of {path}"))
    try:
        return cls(**kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid config in {where} of {path}: {exc}") from None


def parse_override(text: str) -> tuple[str, str, Any]:
    """Parses ``section.key=value`` into (section, key, value); the value is a TOML literal.

    A value that is not a TOML literal (``--set run.device=cuda``) is taken as a string.
    """
    if "=" not in text or "." not in text.split("=", 1)[0]:
        raise ConfigError(
            f"override '{text}' must look like section.key=value "
            "(sections: run, fm, method, or a method's name)"
        )
    lhs, raw = text.split("=", 1)
    section, key = lhs.strip().rsplit(".", 1)
    try:
        value = tomllib.loads(f"v = {raw.strip()}")["v"]
    except tomllib.TOMLDecodeError:
        value = raw.strip()
    return section.strip(), key.strip(), value


def is_learner(method_config: object) -> bool:
    """Whether a method's config holds every SAC field (the method trains SAC agents)."""
    return all(hasattr(method_config, f.name) for f in dataclasses.fields(AgentConfig))


@dataclass(frozen=True)
class ResolvedConfig:
    """The configuration one run actually uses."""

    run: RunConfig
    method: Any
    fm: Any = None
    fm_roles: tuple[str, ...] = ()

    def to_dict(self) -> dict[str, Any]:
        """Returns the whole resolved config as plain data (saved in the manifest)."""
        out = {"run": dataclasses.asdict(self.run), "method": dataclasses.asdict(self.method)}
        if self.fm is not None:
            out["fm"] = dataclasses.asdict(self.fm)
        return out

    def identity(self) -> dict[str, Any]:
        """Returns what defines the run's results (hashed into the run id).

        FM settings count only for the roles the method uses, and only those that change
        answers (models, sampling), not retries, budgets or the server address. A field
        marked ``AddedLater`` counts only once it leaves its default (``config_identity``).
        A method that trains SAC agents counts ``LEARNER_VERSION`` from version 2 on.
        """
        out: dict[str, Any] = {"run": config_identity(self.run),
                               "method": config_identity(self.method)}
        if is_learner(self.method) and LEARNER_VERSION > 1:
            out["learner"] = LEARNER_VERSION
        if self.fm is not None and self.fm_roles:
            out["fm"] = self.fm.identity(self.fm_roles)
        return out


def resolve(profile: Profile, task: str, method: str, overrides: tuple[str, ...] = (),
            fm_models: dict[str, str] | None = None) -> ResolvedConfig:
    """Resolves the run and method configs of (task, method) under ``profile``.

    Args:
        profile: a loaded profile.
        task: registered task name.
        method: registered method name.
        overrides: ``section.key=value`` strings; section ``run``, ``fm``, ``method`` (the
            run's method) or a method name (applied only when that method runs).
        fm_models: role -> model chosen on the command line (wins over the environment's
            ``RSBENCH_<ROLE>_MODEL``, which wins over the profile).
    """
    method_cls = get_method(method)
    why_not = method_cls.supports(get_task(task))
    if why_not is not None:
        raise ConfigError(f"method '{method}' does not run on task '{task}': {why_not}")
    config_cls = method_cls.Config
    data = profile.data
    fm_values = dict(data.get("fm", {}))
    task_data = data.get("tasks", {}).get(task, {})
    run_values = {**data.get("run", {}), **task_data.get("run", {})}
    method_values = {
        **_agent_values(data.get("agent", {}), config_cls),
        **data.get("methods", {}).get(method, {}),
        **_agent_values(task_data.get("agent", {}), config_cls),
        **task_data.get("methods", {}).get(method, {}),
    }
    for text in overrides:
        section, key, value = parse_override(text)
        shown = f"{section}.{key}"
        if section == "run":
            build_config(RunConfig, {key: value}, "[run]", "--set", shown)
            run_values[key] = value
        elif section == "fm":
            build_config(FMConfig, {key: value}, "[fm]", "--set", shown)
            fm_values[key] = value
        elif section in ("method", method):
            build_config(config_cls, {key: value}, f"[methods.{method}]", "--set", shown)
            method_values[key] = value
        elif section in METHODS:
            build_config(METHODS.get(section).Config, {key: value}, f"[methods.{section}]",
                         "--set", shown)
        else:
            raise ConfigError(
                f"override '{text}': "
                + unknown_name_message("section", section, ["run", "fm", "method", *METHODS])
            )
    run_cfg = build_config(RunConfig, run_values, "[run]", profile.path)
    method_cfg = build_config(config_cls, method_values, f"[methods.{method}]", profile.path)
    fm_cfg = with_model_overrides(build_config(FMConfig, fm_values, "[fm]", profile.path),
                                  fm_models or {})
    return ResolvedConfig(run_cfg, method_cfg, fm_cfg, tuple(method_cls.fm_roles))
