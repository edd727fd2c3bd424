"""``rsbench list``: the registered tasks, methods and profiles, or one method's config.

Importing the registries is the cost of this command (~1.5 s, nearly all of it torch, which
every method module imports to define its networks): names and summaries come from the
registered objects themselves (STYLE.md rule 2), not from a second list.
"""

from __future__ import annotations

import argparse

from benchmark.floor.errors import RsbenchError
from benchmark.harness.config import PROFILE_DIR, describe_config, load_profile
from envs import TASKS
from methods import METHODS

CONFIG_DEFAULTS = {"profile": "quick", "task": "maze"}
"""What ``--config`` resolves a method's config under when ``--profile`` or ``--task`` is not
given."""


def cmd_list(args: argparse.Namespace) -> int:
    if args.config is not None:
        print(describe_config(args.config, args.profile or CONFIG_DEFAULTS["profile"],
                              args.task or CONFIG_DEFAULTS["task"]))
        return 0
    given = [f"--{name}" for name in CONFIG_DEFAULTS if getattr(args, name) is not None]
    if given:
        raise RsbenchError(f"{' and '.join(given)} choose what --config METHOD resolves; give "
                           "--config METHOD too, or leave them out to list everything")
    tasks = [(name, TASKS.get(name)) for name in TASKS]
    _section("tasks", [(name, f"{spec.summary}  [{spec.env_id}, {spec.episode_steps} steps]")
                       for name, spec in tasks])
    _section("methods", [(name, METHODS.get(name).summary()) for name in METHODS])
    _section("profiles", [(path.stem, load_profile(str(path)).description)
                          for path in sorted(PROFILE_DIR.glob("*.toml"))])
    return 0


def _section(title: str, rows: list[tuple[str, str]]) -> None:
    """Prints a titled section, each name padded to the longest."""
    print(f"{title}:")
    width = max((len(name) for name, _ in rows), default=0)
    for name, text in rows:
        print(f"  {name:<{width}}  {text}")
