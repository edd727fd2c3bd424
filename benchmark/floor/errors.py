"""Errors a user can hit, each with a message that says what was wrong and what to do."""

from __future__ import annotations

import difflib
import errno
from collections.abc import Iterable


class RsbenchError(Exception):
    """An error caused by the user's input; the CLI prints it without a traceback."""


class ConfigError(RsbenchError):
    """A profile, an override or a config value that cannot be used."""


class UnknownNameError(RsbenchError):
    """A task, method, profile or key that is not registered."""


class RunError(RsbenchError):
    """A run that failed, or cannot continue (its folder is in use); the CLI exits 1."""


class FolderError(RsbenchError):
    """A path that cannot be used as given: a file where a folder is needed, a folder that
    cannot be written, a run folder of another configuration, a missing input file."""


def path_problem(exc: OSError, what: str = "path") -> FolderError:
    """Returns a FolderError that names the path an OSError was about and a likely fix."""
    path = exc.filename if exc.filename is not None else "?"
    if isinstance(exc, PermissionError) or exc.errno == errno.EROFS:
        why = (exc.strerror or "permission denied").lower()
        hint = f"{why}; choose a location this user can write"
    elif isinstance(exc, (NotADirectoryError, FileExistsError)):
        hint = "a regular file stands where a folder is needed; give a folder"
    elif isinstance(exc, IsADirectoryError):
        hint = "it is a folder where a file is needed; give a file"
    elif isinstance(exc, FileNotFoundError):
        hint = "it does not exist"
    else:
        hint = exc.strerror or str(exc)
    return FolderError(f"cannot use {what} {path}: {hint} ({type(exc).__name__})")


def closest(name: str, known: Iterable[str]) -> str | None:
    """Returns the known name most similar to ``name``, or None when nothing is close."""
    matches = difflib.get_close_matches(name, list(known), n=1, cutoff=0.5)
    return matches[0] if matches else None


def unknown_name_message(kind: str, name: str, known: Iterable[str]) -> str:
    """Formats "unknown method 'vgr'; did you mean 'vgrs'? (known: ...)".

    Args:
        kind: what the name denotes ("task", "method", "key", ...).
        name: the name the user gave.
        known: the valid names.
    """
    known = sorted(known)
    guess = closest(name, known)
    hint = f"; did you mean '{guess}'?" if guess else ""
    return f"unknown {kind} '{name}'{hint} (known: {', '.join(known) or 'none'})"
