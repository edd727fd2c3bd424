"""Methods: one module each, registered with ``register_method`` when the package is imported.

``core/`` holds the shared RL pieces; a method imports from there and never from another method.
"""

import sys

from benchmark.floor.registry import import_submodules
from methods.base import METHODS, Method, get_method, register_method

__all__ = ["METHODS", "Method", "get_method", "register_method"]

import_submodules(sys.modules[__name__], skip=frozenset({"base", "core"}))
