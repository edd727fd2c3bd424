"""Tasks: one module each, registered with ``register_task`` when the package is imported."""

import os
import sys

# Off-screen rendering on machines without a screen: MuJoCo picks its GL backend when it is
# first imported, so this must run before any task module imports it.
if not os.environ.get("DISPLAY"):
    os.environ.setdefault("MUJOCO_GL", "egl")

from benchmark.floor.registry import import_submodules
from envs.base import TASKS, TaskSpec, get_task, register_task

__all__ = ["TASKS", "TaskSpec", "get_task", "register_task"]

import_submodules(sys.modules[__name__], skip=frozenset({"base", "assets"}))
