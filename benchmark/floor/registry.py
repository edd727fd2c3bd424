"""One registry per kind of plugin (methods, tasks), filled by decorators in plugin files."""

from __future__ import annotations

import importlib
import pkgutil
from collections.abc import Callable, Iterator
from types import ModuleType
from typing import Generic, TypeVar

from benchmark.floor.errors import RsbenchError, UnknownNameError, unknown_name_message

T = TypeVar("T")


class Registry(Generic[T]):
    """Maps plugin names to objects; lookups of unknown names suggest the closest one."""

    def __init__(self, kind: str) -> None:
        self.kind = kind
        self._items: dict[str, T] = {}

    def register(self, name: str) -> Callable[[T], T]:
        """Returns a decorator that registers its argument under ``name``."""

        def decorator(obj: T) -> T:
            if name in self._items and self._items[name] is not obj:
                raise RsbenchError(f"{self.kind} '{name}' is registered twice")
            self._items[name] = obj
            return obj

        return decorator

    def add(self, name: str, obj: T) -> None:
        """Registers ``obj`` under ``name`` (the non-decorator form)."""
        self.register(name)(obj)

    def get(self, name: str) -> T:
        """Returns the plugin called ``name`` or raises an error naming the closest one."""
        try:
            return self._items[name]
        except KeyError:
            raise UnknownNameError(unknown_name_message(self.kind, name, self._items)) from None

    def names(self) -> list[str]:
        """Returns the registered names in registration order."""
        return list(self._items)

    def __contains__(self, name: object) -> bool:
        return name in self._items

    def __iter__(self) -> Iterator[str]:
        return iter(self._items)

    def __len__(self) -> int:
        return len(self._items)


def import_submodules(package: ModuleType, skip: frozenset[str] = frozenset()) -> None:
    """Imports every direct submodule of ``package`` so their decorators run.

    Plugins are discovered by import rather than by a hand-kept list (STYLE.md, rule 2):
    dropping a file into the package is all it takes to add one.
    """
    for info in pkgutil.iter_modules(package.__path__):
        if info.name.startswith("_") or info.name in skip:
            continue
        importlib.import_module(f"{package.__name__}.{info.name}")
