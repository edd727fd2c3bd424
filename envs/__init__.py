"""Tasks: one module each, registered with ``register_task`` when the package is imported."""

import sys

from benchmark.registry import import_submodules
from envs.base import TASKS, TaskSpec, get_task, register_task

__all__ = ["TASKS", "TaskSpec", "get_task", "register_task"]

import_submodules(sys.modules[__name__], skip=frozenset({"base", "assets"}))
