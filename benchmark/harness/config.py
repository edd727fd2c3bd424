"""Profiles (TOML), frozen config dataclasses built from shared parts, typed ``--set``
overrides, and the run identity.

A method's Config names the shared parts it uses as nested dataclasses (``agent``:
methods/core/sac.py, ``two_level``: methods/core/hierarchy.py, ``feedback``:
methods/core/reward_synthesis.py) and adds its own fields. A profile file has this shape
(every section optional)::

    description = "..."
    [run]                      # RunConfig: the harness schedule
    [agent]                    # a part: applies to every method whose Config has it
    [two_level]
    [feedback]
    [methods.<method>]         # that method's own fields
    [methods.<method>.agent]   # one method's part
    [tasks.<task>.run]         # the same tables again, for one task
    [tasks.<task>.agent]
    [tasks.<task>.methods.<method>]
    [fm]                       # FMConfig: models of the FM roles, sampling, budget

A run's config resolves as: dataclass defaults < [run] / part tables < [methods.M] <
[tasks.T.run] / [tasks.T.<part>] < [tasks.T.methods.M] < --set.
Every key and value is checked against the dataclass it configures; mistakes name the key,
the file and the closest valid key. Every numeric field has a valid range, declared once in
its annotation (``benchmark/floor/ranges.py``) and checked here before a config is built.

What a run id hashes is ``ResolvedConfig.identity``, versioned by ``IDENTITY_SCHEMA``.
"""

from __future__ import annotations

import dataclasses
import functools
import sys
import textwrap
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Annotated, Any

from benchmark.floor.errors import ConfigError, UnknownNameError, closest, unknown_name_message
from benchmark.floor.fm.config import FMConfig, with_model_overrides
from benchmark.floor.ranges import Range, check_ranges, declared_ranges, field_doc, out_of_range
from envs import TASKS, get_task
from methods import METHODS, get_method
from methods.core.sac import LEARNER_VERSION, AgentConfig

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PROFILE_DIR = Path(__file__).parent / "profiles"

IDENTITY_SCHEMA = 4
"""The version of what a run id hashes (``ResolvedConfig.identity``): bump it when that
changes, so that runs made before carry an older schema in their manifest and ``rsbench
reproduce`` names them as such.

1. flat method configs, fields added later left out at their default (the runs committed
   before configs were built from parts);
2. {schema, run, method (every field, parts nested), learner version for a method with an
   ``agent`` part, FM settings of the method's roles};
3. as 2, where the run schedule has ``portable_numerics`` (and a frame sent to a model is
   keyed by what rendered it, so the FM requests of schema-2 runs differ too);
4. as 3, where the run schedule has ``final_eval_episodes``.
"""


@functools.cache
def parts_of(cls: type) -> dict[str, type]:
    """Returns the shared parts of the config dataclass ``cls``: field name -> part class
    (a field whose type is a dataclass). Cached: a class's fields do not change, and every
    profile check and override asks again."""
    hints = typing.get_type_hints(cls)
    return {f.name: hints[f.name] for f in dataclasses.fields(cls)
            if dataclasses.is_dataclass(hints[f.name])}


def part_tables() -> dict[str, type]:
    """Returns every part name used by a registered method -> its class (one class a name)."""
    out: dict[str, type] = {}
    for name in METHODS:
        for part, cls in parts_of(METHODS.get(name).Config).items():
            if out.setdefault(part, cls) is not cls:
                raise ConfigError(f"part '{part}' of method '{name}' is {cls.__name__}, "
                                  f"elsewhere {out[part].__name__}: one class a part name")
    return out


def nest_flat(cls: type, values: dict[str, Any]) -> dict[str, Any]:
    """Returns flat ``values`` (a method config as stored before parts, identity schema 1)
    nested by part: a key that is no own field of ``cls`` goes to the part that has it."""
    parts = parts_of(cls)
    owners = {f.name: part for part, pcls in parts.items() for f in dataclasses.fields(pcls)}
    own = {f.name for f in dataclasses.fields(cls)}
    out: dict[str, Any] = {}
    for key, value in values.items():
        if key in own or key not in owners:
            out[key] = value
        else:
            out.setdefault(owners[key], {})[key] = value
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
    final_eval_episodes: Annotated[int, Range(ge=1)] = 50
    """Episodes of the last evaluation (at ``total_steps``), the run's final success: on the
    same fixed eval seeds, of which every periodic evaluation plays the first
    ``eval_episodes``; a final evaluation never plays fewer than ``eval_episodes``. Fifty
    episodes put one episode at 2 points, so that a final success can tell methods apart
    where ten (10 points an episode) cannot."""
    torch_threads: Annotated[int, Range(ge=1)] = 1
    """torch intra-op threads (fixed, so results do not depend on the machine's load)."""
    device: str = "cpu"
    """torch device to train on ("cpu" or "cuda")."""
    latency_aware: bool = False
    """Also evaluate a method with a model in the control loop (cap, direct_vlm) as a robot
    runs it: its last action or waypoint held while a call is in flight, for ceil(latency /
    control period) steps (benchmark/harness/evaluation.py); evals.csv then has a
    ``latency_aware_success`` column. Other methods' evaluation is unchanged."""
    portable_numerics: bool = True
    """Pin every CPU-dependent kernel choice (torch, MKL, NumPy, OpenBLAS, llvmpipe) to
    x86-64-v3, so the run computes the same floats on any such CPU (benchmark/floor/
    numerics.py); false: each library uses what it finds, as fast as this CPU allows but
    replayable on the same kind of CPU only. The manifest records which."""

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


def _unknown(key: str, valid: list[str], where: str, path: Path | str,
             guess: str | None = None) -> ConfigError:
    """The refusal of ``key``, naming ``guess`` (default: the closest valid key)."""
    guess = guess or closest(key, valid)
    hint = f"; did you mean '{guess}'?" if guess else ""
    return ConfigError(
        f"unknown key '{key}' in {where} of {path}{hint} valid keys: {', '.join(valid)}")


def _check_keys(given: dict[str, Any], valid: list[str], where: str, path: Path) -> None:
    for key in given:
        if key not in valid:
            raise _unknown(key, valid, where, path)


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


def _check_parts(data: dict[str, Any], where: str, path: Path) -> None:
    """Each part table ([agent], [two_level], ...) must build its part."""
    for part, cls in part_tables().items():
        build_config(cls, _section(data, part, where, path), f"[{where}{part}]", path)


def _check_profile(data: dict[str, Any], path: Path) -> None:
    parts = list(part_tables())
    _check_keys(data, ["description", "run", *parts, "methods", "tasks", "fm"],
                "the top level", path)
    build_config(RunConfig, _section(data, "run", "", path), "[run]", path)
    build_config(FMConfig, _section(data, "fm", "", path), "[fm]", path)
    _check_parts(data, "", path)
    _check_methods(data, "", path)
    for task, values in _section(data, "tasks", "", path).items():
        if task not in TASKS:
            raise ConfigError(f"in {path}: {unknown_name_message('task', task, TASKS)}")
        if not isinstance(values, dict):
            raise ConfigError(f"[tasks.{task}] in {path} must be a table")
        _check_keys(values, ["run", *parts, "methods"], f"[tasks.{task}]", path)
        run_values = _section(values, "run", f"tasks.{task}", path)
        build_config(RunConfig, run_values, f"[tasks.{task}.run]", path)
        _check_parts(values, f"tasks.{task}.", path)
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


def _unknown_key(cls: type, key: str, where: str, path: Path | str) -> ConfigError:
    """The refusal of a key ``cls`` has no field for; a field of one of its parts is named
    as the part's (``window`` -> ``feedback.window``)."""
    in_parts = [f"{part}.{key}" for part, pcls in parts_of(cls).items()
                if key in {f.name for f in dataclasses.fields(pcls)}]
    return _unknown(key, [f.name for f in dataclasses.fields(cls)], where, path,
                    in_parts[0] if in_parts else None)


def build_config(cls: type, values: dict[str, Any], where: str, path: Path | str,
                 shown_as: str = "", base: Any = None) -> Any:
    """Builds the frozen dataclass ``cls`` from ``values``, rejecting unknown or mistyped keys
    and values outside their range; a part's values are a table (a dict) of its own.

    ``shown_as`` is the one key of ``values`` as the user wrote it (``agent.hidden`` for
    ``--set agent.hidden=0``); a refusal names it instead of the section and the file.
    ``base`` is the instance whose values the unset fields keep (default: the class's
    defaults); a part starts from its owner's default of it, so a method that gives a part
    defaults of its own (``dac``'s one demonstration) keeps them where a profile sets others.
    """
    hints = typing.get_type_hints(cls)
    parts = parts_of(cls)
    names = {f.name for f in dataclasses.fields(cls)}
    kwargs: dict[str, Any] = {}
    for key, value in values.items():
        if key not in names:
            raise _unknown_key(cls, key, where, path)
        if key in parts:
            if not isinstance(value, dict):
                raise ConfigError(f"'{key}' in {where} of {path} is a part of the config: "
                                  f"give it as a table ([...{key}] or {key}.field = value)")
            kwargs[key] = build_config(parts[key], value, f"{where[:-1]}.{key}]", path, shown_as,
                                       _default_of(cls, key))
        else:
            kwargs[key] = coerce(value, hints[key], key, where, path)
    ranges = declared_ranges(cls)
    for key, value in kwargs.items():
        if key in ranges and value is not None and value not in ranges[key]:
            raise ConfigError(out_of_range(cls, key, values[key], ranges[key], shown_as,
                                           "" if shown_as else f" in {where} of {path}"))
    try:
        return cls(**kwargs) if base is None else dataclasses.replace(base, **kwargs)
    except (TypeError, ValueError) as exc:
        raise ConfigError(f"invalid config in {where} of {path}: {exc}") from None


def _default_of(cls: type, name: str) -> Any:
    """Returns the default value of field ``name`` of ``cls`` (None if it has none)."""
    f = next(f for f in dataclasses.fields(cls) if f.name == name)
    if f.default_factory is not dataclasses.MISSING:
        return f.default_factory()
    return None if f.default is dataclasses.MISSING else f.default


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
    """Whether a method trains SAC agents (its config has the ``agent`` part)."""
    return isinstance(getattr(method_config, "agent", None), AgentConfig)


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
        """Returns what defines the run's results, hashed into the run id (schema
        ``IDENTITY_SCHEMA``): the run schedule, every method field (parts nested), the SAC
        update's version for a method with an ``agent`` part, and the FM settings that change
        the answers of the method's roles (models, sampling; not retries, budgets or the
        server address)."""
        out: dict[str, Any] = {"schema": IDENTITY_SCHEMA, "run": dataclasses.asdict(self.run),
                               "method": dataclasses.asdict(self.method)}
        if is_learner(self.method):
            out["learner"] = LEARNER_VERSION
        if self.fm is not None and self.fm_roles:
            out["fm"] = self.fm.identity(self.fm_roles)
        return out


def _merge(base: dict[str, Any], more: dict[str, Any]) -> dict[str, Any]:
    """Returns ``base`` updated by ``more``, tables merged key by key."""
    out = dict(base)
    for key, value in more.items():
        if isinstance(value, dict) and isinstance(out.get(key), dict):
            out[key] = _merge(out[key], value)
        else:
            out[key] = value
    return out


def _method_layers(data: dict[str, Any], method: str, config_cls: type) -> dict[str, Any]:
    """Returns one level of a profile (top or one task's) as ``method`` reads it: the part
    tables its Config has, then its [methods.<method>] table."""
    parts = {p: data[p] for p in parts_of(config_cls) if p in data}
    return _merge(parts, data.get("methods", {}).get(method, {}))


def _override(values: dict[str, Any], path: list[str], value: Any) -> dict[str, Any]:
    """Returns ``values`` with the key at ``path`` (a part's key: two names) set."""
    if len(path) == 1:
        return {**values, path[0]: value}
    return {**values, path[0]: _override(values.get(path[0], {}), path[1:], value)}


def _apply_override(text: str, method: str, config_cls: type) -> tuple[str, dict[str, Any]]:
    """Checks one ``--set`` and returns (its section: run, fm or method, and the values it
    sets there, nested as the section's config is)."""
    section, key, value = parse_override(text)
    shown = f"{section}.{key}"
    head, *sub = section.split(".")
    parts = part_tables()
    if section in ("run", "fm"):
        build_config(RunConfig if section == "run" else FMConfig, {key: value},
                     f"[{section}]", "--set", shown)
        return section, {key: value}
    if head in parts and not sub:  # a part, for the run's method when it has it
        build_config(parts[head], {key: value}, f"[{head}]", "--set", shown)
        return "method", ({head: {key: value}} if head in parts_of(config_cls) else {})
    if head in ("method", method, *METHODS) and len(sub) <= 1:
        target = config_cls if head in ("method", method) else METHODS.get(head).Config
        nested = _override({}, [*sub, key], value)
        build_config(target, nested, f"[methods.{method if target is config_cls else head}]",
                     "--set", shown)
        return "method", (nested if target is config_cls else {})
    sections = ["run", "fm", *parts, "method", *METHODS]
    raise ConfigError(f"override '{text}': " + unknown_name_message("section", section, sections))


def resolve(profile: Profile, task: str, method: str, overrides: tuple[str, ...] = (),
            fm_models: dict[str, str] | None = None) -> ResolvedConfig:
    """Resolves the run and method configs of (task, method) under ``profile``.

    Args:
        profile: a loaded profile.
        task: registered task name.
        method: registered method name.
        overrides: ``section.key=value`` strings; section ``run``, ``fm``, a part (``agent``,
            ``two_level``, ``feedback``: for the run's method when it has that part),
            ``method`` (the run's method; ``method.agent`` for its part) or a method name
            (applied only when that method runs).
        fm_models: role -> model chosen on the command line (wins over the environment's
            ``RSBENCH_<ROLE>_MODEL``, which wins over the profile).
    """
    method_cls = get_method(method)
    why_not = method_cls.supports(get_task(task))
    if why_not is not None:
        raise ConfigError(f"method '{method}' does not run on task '{task}': {why_not}")
    config_cls = method_cls.Config
    data = profile.data
    task_data = data.get("tasks", {}).get(task, {})
    values: dict[str, dict[str, Any]] = {
        "run": {**data.get("run", {}), **task_data.get("run", {})},
        "fm": dict(data.get("fm", {})),
        "method": _merge(_method_layers(data, method, config_cls),
                         _method_layers(task_data, method, config_cls)),
    }
    for text in overrides:
        section, more = _apply_override(text, method, config_cls)
        values[section] = _merge(values[section], more)
    run_cfg = build_config(RunConfig, values["run"], "[run]", profile.path)
    method_cfg = build_config(config_cls, values["method"], f"[methods.{method}]",
                              profile.path)
    fm_cfg = with_model_overrides(build_config(FMConfig, values["fm"], "[fm]", profile.path),
                                  fm_models or {})
    return ResolvedConfig(run_cfg, method_cfg, fm_cfg, tuple(method_cls.fm_roles))


def flat_config(cls: type, **values: Any) -> Any:
    """Builds the config dataclass ``cls`` from flat field values, each going to ``cls``'s
    own field or to the part that has it (``flat_config(VGRSConfig, hidden=16, k=5)``)."""
    return build_config(cls, nest_flat(cls, values), f"[{cls.__name__}]", "flat_config")


def describe_config(method: str, profile: str = "quick", task: str = "maze") -> str:
    """Returns the fully resolved config of ``method`` on ``task`` under ``profile``, part by
    part, one line a field with its value and docstring (``rsbench list --config``)."""
    resolved = resolve(load_profile(profile), task, method)
    lines = [f"{method} on {task}, profile {profile} "
             f"(run id schema {IDENTITY_SCHEMA}; defaults < profile < --set):"]

    def block(title: str, config: Any) -> None:
        cls: type = type(config)
        lines.append(f"\n[{title}]  {cls.__name__}")
        parts = parts_of(cls)
        for f in dataclasses.fields(cls):
            if f.name in parts:
                continue
            lines.append(f"  {f.name} = {getattr(config, f.name)!r}")
            doc = field_doc(cls, f.name)
            lines.extend(f"      {line}" for line in textwrap.wrap(doc, 88))

    block("run", resolved.run)
    method_cls: type = type(resolved.method)
    for part in parts_of(method_cls):
        block(part, getattr(resolved.method, part))
    block(f"methods.{method}", resolved.method)
    if resolved.fm_roles:
        block("fm", resolved.fm)
    return "\n".join(lines)
