"""Declared valid ranges of numeric config fields.

A config dataclass declares a numeric field's valid values next to the field, in its
annotation::

    hidden: Annotated[int, Range(ge=1)] = 256
    \"\"\"Units per hidden layer.\"\"\"

``Annotated`` leaves the field's type and default as they were (``typing.get_type_hints``
without extras reads ``int``), so nothing that enters a run id changes. A config calls
``check_ranges(self)`` in ``__post_init__``; the harness checks each value before it builds
a config (``benchmark/harness/config.py``), so a bad value is refused, naming the key, the
value and the range, before any run folder exists. A refusal quotes the first sentence of
the field's docstring, so the range's reason is written once, under the field.
"""

from __future__ import annotations

import ast
import dataclasses
import functools
import inspect
import math
import re
import textwrap
import typing
from dataclasses import dataclass
from typing import Any


@dataclass(frozen=True)
class Range:
    """The valid values of a numeric field: finite, within the bounds given (each optional)."""

    gt: float | None = None
    """Values must be greater than this."""
    ge: float | None = None
    """Values must be at least this."""
    lt: float | None = None
    """Values must be less than this."""
    le: float | None = None
    """Values must be at most this."""
    note: str = ""
    """Added to a refusal after the field's docstring (why the bound, what to do instead)."""

    def __contains__(self, value: object) -> bool:
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            return False
        if isinstance(value, float) and not math.isfinite(value):
            return False
        return not ((self.gt is not None and not value > self.gt)
                    or (self.ge is not None and not value >= self.ge)
                    or (self.lt is not None and not value < self.lt)
                    or (self.le is not None and not value <= self.le))

    def __str__(self) -> str:
        low = self.gt if self.gt is not None else self.ge
        high = self.lt if self.lt is not None else self.le
        if low is not None and high is not None:
            return (f"in {'(' if self.gt is not None else '['}{low:g}, "
                    f"{high:g}{')' if self.lt is not None else ']'}")
        if low is not None:
            return f"{'>' if self.gt is not None else '>='} {low:g}"
        if high is not None:
            return f"{'<' if self.lt is not None else '<='} {high:g}"
        return "a finite number"


def declared_ranges(cls: type) -> dict[str, Range]:
    """Returns field -> Range of the dataclass ``cls`` as its annotations declare them
    (inherited fields included)."""
    return dict(_declared(cls))


@functools.cache
def _declared(cls: type) -> tuple[tuple[str, Range], ...]:
    hints = typing.get_type_hints(cls, include_extras=True)
    return tuple((f.name, extra) for f in dataclasses.fields(cls)
                 for extra in getattr(hints.get(f.name), "__metadata__", ())
                 if isinstance(extra, Range))


@functools.cache
def _class_docs(cls: type) -> dict[str, str]:
    try:
        body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0]
    except (OSError, TypeError, SyntaxError, IndexError):
        return {}
    stmts = getattr(body, "body", [])
    return {s.target.id: n.value.value for s, n in zip(stmts, stmts[1:])
            if isinstance(s, ast.AnnAssign) and isinstance(s.target, ast.Name)
            and isinstance(n, ast.Expr) and isinstance(n.value, ast.Constant)
            and isinstance(n.value.value, str)}


def field_doc(cls: type, name: str) -> str:
    """Returns the docstring under field ``name`` of ``cls`` (or of the base class that
    declares it), whitespace folded; empty if there is none."""
    for klass in cls.__mro__:
        doc = _class_docs(klass).get(name)
        if doc:
            return " ".join(doc.replace("``", "'").split())
    return ""


def field_summary(cls: type, name: str) -> str:
    """Returns the first sentence of the docstring under field ``name`` of ``cls`` (or of the
    base class that declares it); empty if there is none."""
    text = field_doc(cls, name)
    return re.split(r"(?<=\.)\s+(?=[A-Z])", text, maxsplit=1)[0].rstrip(".") if text else ""


def out_of_range(cls: type, name: str, value: Any, rng: Range, label: str = "",
                 where: str = "") -> str:
    """Returns the refusal of ``value`` for field ``name`` of ``cls``.

    Args:
        label: the key as the user wrote it (``method.hidden``); default: the field's name.
        where: where the value came from (`` in [run] of smoke.toml``), placed after it.
    """
    reasons = [r for r in (field_summary(cls, name), rng.note) if r]
    why = f" ({'; '.join(reasons)})" if reasons else ""
    return f"{label or name} = {value!r}{where} is out of range: it must be {rng}{why}"


def check_ranges(config: Any) -> None:
    """Raises ValueError naming the first field of ``config`` outside its declared range."""
    cls = type(config)
    for name, rng in declared_ranges(cls).items():
        value = getattr(config, name)
        if value is not None and value not in rng:  # None: an optional field left unset
            raise ValueError(out_of_range(cls, name, value, rng))
