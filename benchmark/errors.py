"""Errors a user can hit, each with a message that says what was wrong and what to do."""

from __future__ import annotations

import difflib
from collections.abc import Iterable


class RsbenchError(Exception):
    """An error caused by the user's input; the CLI prints it without a traceback."""


class ConfigError(RsbenchError):
    """A profile, an override or a config value that cannot be used."""


class UnknownNameError(RsbenchError):
    """A task, method, profile or key that is not registered."""


class RunError(RsbenchError):
    """A run that cannot start or continue (e.g. its folder belongs to another config)."""


def closest(name: str, known: Iterable[str]) -> str | None:
    """Returns the known name most similar to ``name``, or None when nothing is close."""
    matches = difflib.get_close_matches(name, list(known), n=1, cutoff=0.5)
    return matches[0] if matches else None


def unknown_name_message(kind: str, name: str, known: Iterable[str]) -> str:
    """Formats "unknown method 'vgr'; did you mean 'vgrs'? known: ...".

    Args:
        kind: what the name denotes ("task", "method", "key", ...).
        name: the name the user gave.
        known: the valid names.
    """
    known = sorted(known)
    guess = closest(name, known)
    hint = f"; did you mean '{guess}'?" if guess else ""
    return f"unknown {kind} '{name}'{hint} known: {', '.join(known) or '(none)'}"
