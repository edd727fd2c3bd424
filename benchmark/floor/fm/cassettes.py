"""Portable cassettes: export, import, verify and summarise cached FM answers.

A cassette is a ``.jsonl`` file with one entry a line in canonical JSON, sorted by key, so
exporting the same entries always gives the same bytes (clean git diffs) and an
export -> import -> export round trip is byte-identical. A name ending in ``.jsonl.gz``
gives the same lines gzip-compressed (also byte-identical from one export to the next).
"""

from __future__ import annotations

import contextlib
import os
import statistics
from collections import Counter
from collections.abc import Iterable
from pathlib import Path
from typing import Any

from benchmark.floor.errors import RsbenchError, path_problem
from benchmark.floor.fm.errors import FMDamagedEntry
from benchmark.floor.fm.request import canonical_json
from benchmark.floor.fm.store import (
    CassetteLayer,
    Store,
    cassette_bytes,
    check_entry,
    damaged_stream,
    parse_line,
    read_cassette,
)
from benchmark.floor.runlog import EVENTS, read_events


def run_keys(run_dir: Path) -> set[str]:
    """Returns the cache keys a run used (its ``fm_call`` events)."""
    path = Path(run_dir) / EVENTS
    if not path.exists():
        raise RsbenchError(f"{run_dir} has no {EVENTS}; is it a run folder?")
    return {event["key"] for event in read_events(run_dir, "fm_call")}


def _sources(store: Store, layer: CassetteLayer | None) -> list[tuple[str, str, bool]]:
    """Returns (JSON text, where, is local) of every cassette line (a key in two cassettes,
    or twice in one, gives every copy), then of every local entry."""
    sources = [(line, where, False) for _, line, where in layer.items()] if layer else []
    sources += [(text, f"local store {store.path}", True) for k in store.iter_keys()
                if (text := store.get_raw(k)) is not None]
    return sources


def _valid_entries(store: Store, layer: CassetteLayer | None) -> dict[str, dict[str, Any]]:
    """Returns key -> entry as the gateway would answer it: a local entry, else the first
    valid cassette copy."""
    entries: dict[str, dict[str, Any]] = {}
    for text, where, local in _sources(store, layer):
        try:
            entry = check_entry(parse_line(text, where), where)
        except FMDamagedEntry:
            continue
        if local:
            entries[entry["key"]] = entry
        else:
            entries.setdefault(entry["key"], entry)
    return entries


def export(store: Store, out: Path, task: str | None = None,
           runs: Iterable[Path] = (), layer: CassetteLayer | None = None) -> int:
    """Writes the valid entries (optionally of one task, or used by some runs) to ``out``."""
    entries = _valid_entries(store, layer)
    wanted = None
    runs = list(runs)
    if runs:
        wanted = set().union(*(run_keys(r) for r in runs))
    chosen = [e for k, e in sorted(entries.items())
              if (wanted is None or k in wanted)
              and (task is None or e.get("meta", {}).get("task") == task)]
    # Written beside it and renamed over it, so an interrupted export leaves the old cassette.
    tmp = out.with_name(f"{out.name}.tmp{os.getpid()}")
    try:
        out.parent.mkdir(parents=True, exist_ok=True)
        tmp.write_bytes(cassette_bytes("".join(canonical_json(e) + "\n" for e in chosen), out))
        os.replace(tmp, out)
    except OSError as exc:
        if exc.filename in (str(tmp), None):  # the message names the file the user gave
            exc.filename = str(out)
        raise path_problem(exc, "cassette") from None
    finally:
        with contextlib.suppress(OSError):
            tmp.unlink(missing_ok=True)
    return len(chosen)


def import_cassette(store: Store, path: Path) -> tuple[int, list[str]]:
    """Imports a cassette's valid entries into the store; returns (count, problems)."""
    imported, problems = 0, []
    try:  # a damaged byte spoils its line (it fails its checksum), or a gzip stream's rest
        text, whole = read_cassette(Path(path))
    except OSError as exc:
        raise path_problem(exc, "cassette") from None
    n = 0
    for n, line in enumerate(text.splitlines(), 1):
        if not line.strip():
            continue
        try:
            entry = check_entry(parse_line(line, f"{path}:{n}"), f"{path}:{n}")
        except FMDamagedEntry as exc:
            problems.append(str(exc))
            continue
        store.put(entry)
        imported += 1
    if not whole:
        problems.append(f"{damaged_stream(path, n + 1)}: these entries could not be read")
    return imported, problems


def verify(store: Store, layer: CassetteLayer | None) -> tuple[int, list[str]]:
    """Checks every entry of the store and every line of every cassette (each copy of a
    key, too); returns (checked, problems)."""
    checked, problems = 0, []
    for text, where, _ in _sources(store, layer):
        checked += 1
        try:
            check_entry(parse_line(text, where), where)
        except FMDamagedEntry as exc:
            problems.append(str(exc))
    return checked, problems


def stats(store: Store, layer: CassetteLayer | None) -> dict[str, Any]:
    """Returns entries, hit/miss counters, models, recorded latencies and tokens."""
    entries = _valid_entries(store, layer)
    latencies = [e["response"]["latency_s"] for e in entries.values()]
    tokens = [e["response"]["usage"].get("total_tokens", 0) for e in entries.values()]
    costs = [e["response"].get("cost_usd") or 0.0 for e in entries.values()]
    return {
        "entries": len(entries),
        "local_entries": sum(1 for _ in store.iter_keys()),
        "hits": store.counter("hits"), "misses": store.counter("misses"),
        "damaged_seen": store.counter("damaged"),
        "models": dict(Counter(e["request"]["model"] for e in entries.values())),
        "latency_s_median": statistics.median(latencies) if latencies else None,
        "latency_s_max": max(latencies) if latencies else None,
        "tokens_total": sum(tokens), "cost_usd_total": round(sum(costs), 6),
    }
