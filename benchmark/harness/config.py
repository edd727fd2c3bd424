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
"""

from __future__ import annotations

import dataclasses
import sys
import types
import typing
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.errors import ConfigError, UnknownNameError, closest, unknown_name_message
from benchmark.fm.config import FMConfig, with_model_overrides
from envs import TASKS, get_task
from methods import METHODS, get_method

if sys.version_info >= (3, 11):
    import tomllib
else:  # pragma: no cover
    import tomli as tomllib

PROFILE_DIR = Path(__file__).parent / "profiles"


@dataclass(frozen=True)
class RunConfig:
    """The harness schedule of one run; the same protocol for every method."""

    total_steps: int = 10_000
    """Environment steps to train for."""
    eval_every: int = 2_000
    """Steps between evaluations; every evaluation is followed by a checkpoint."""
    eval_episodes: int = 10
    """Episodes per evaluation, on the task's fixed eval seeds."""
    torch_threads: int = 1
    """torch intra-op threads (fixed, so results do not depend on the machine's load)."""
    device: str = "cpu"
    """torch device to train on ("cpu" or "cuda")."""

    def __post_init__(self) -> None:
        if self.total_steps < 0:
            raise ValueError(f"total_steps must be >= 0, got {self.total_steps}")
        if self.eval_every <= 0:
            raise ValueError(f"eval_every must be > 0, got {self.eval_every}")
        if self.eval_episodes <= 0:
            raise ValueError(f"eval_episodes must be > 0, got {self.eval_episodes}")
        if self.torch_threads <= 0:
            raise ValueError(f"torch_threads must be > 0, got {self.torch_threads}")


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
    configs = [METHODS.get(name).Config for name in METHODS]
    known = sorted({f.name for c in configs for f in dataclasses.fields(c)})
    _check_keys(values, known, f"[{where}agent]", path)
    for config_cls in configs:
        build_config(config_cls, _agent_values(values, config_cls), f"[{where}agent]", path)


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


def build_config(cls: type, values: dict[str, Any], where: str, path: Path | str) -> Any:
    """Builds the frozen dataclass ``cls`` from ``values``, rejecting unknown or mistyped keys."""
    hints = typing.get_type_hints(cls)
    valid = [f.name for f in dataclasses.fields(cls)]
    _check_keys(values, valid, where, Path(path) if not isinstance(path, Path) else path)
    kwargs = {k: coerce(v, hints[k], k, where, path) for k, v in values.items()}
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
        answers (models, sampling), not retries, budgets or the server address.
        """
        out = {"run": dataclasses.asdict(self.run), "method": dataclasses.asdict(self.method)}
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
        if section == "run":
            build_config(RunConfig, {key: value}, "[run]", "--set")
            run_values[key] = value
        elif section == "fm":
            build_config(FMConfig, {key: value}, "[fm]", "--set")
            fm_values[key] = value
        elif section in ("method", method):
            build_config(config_cls, {key: value}, f"[methods.{method}]", "--set")
            method_values[key] = value
        elif section in METHODS:
            build_config(METHODS.get(section).Config, {key: value}, f"[methods.{section}]", "--set")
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
