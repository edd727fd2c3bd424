"""``rsbench cache export|import|stats|verify|bench``: the FM cache from the command line."""

from __future__ import annotations

import argparse
import json
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.floor.errors import RsbenchError
from benchmark.floor.fm import cassettes
from benchmark.floor.fm.backends import Answer
from benchmark.floor.fm.config import FMConfig
from benchmark.floor.fm.gateway import FMGateway
from benchmark.floor.fm.request import to_png
from benchmark.floor.fm.store import CassetteLayer, Store, open_store


def _store(args: argparse.Namespace) -> Store:
    return open_store(args.cache)


def _layer(args: argparse.Namespace) -> CassetteLayer:
    return CassetteLayer(args.cassettes) if args.cassettes else CassetteLayer()


def cmd_export(args: argparse.Namespace) -> int:
    n = cassettes.export(_store(args), Path(args.file), args.task, args.run or (), _layer(args))
    print(f"exported {n} entries to {args.file}")
    return 0


def cmd_import(args: argparse.Namespace) -> int:
    store = _store(args)
    n, problems = cassettes.import_cassette(store, Path(args.file))
    print(f"imported {n} entries from {args.file} into {store.path}")
    for p in problems:
        print(f"skipped: {p}")
    return 1 if problems else 0


def cmd_verify(args: argparse.Namespace) -> int:
    checked, problems = cassettes.verify(_store(args), _layer(args))
    print(f"checked {checked} entries: {len(problems)} damaged")
    for p in problems:
        print(f"- {p}")
    return 1 if problems else 0


def cmd_stats(args: argparse.Namespace) -> int:
    print(json.dumps(cassettes.stats(_store(args), _layer(args)), indent=2))
    return 0


class _CannedGateway(FMGateway):
    """A gateway that answers every miss with the same text: the bench times cache hits, so
    what fills the cache does not matter (and needs no task, stage or model)."""

    def _call(self, model: str, role: str, messages: list[dict], context: Any, key: str,
              params: dict[str, Any]) -> Answer:
        return Answer("A canned answer.", model, {"total_tokens": 0}, 0.0, 0.0, "stop")


def cmd_bench(args: argparse.Namespace) -> int:
    """Times cache-hit lookups through the full ``complete`` path; prints median and p99."""
    n = args.n
    with tempfile.TemporaryDirectory() as tmp:
        gateway = _CannedGateway(FMConfig(), "auto", store=Path(tmp) / "cache",
                                 cassettes=Path(tmp) / "none")
        prompt = "Write a reward program for the task. " * 40  # ~1.5 kB, like a real prompt
        frame = np.random.default_rng(0).integers(0, 255, (256, 256, 3), dtype=np.uint8)
        rows = []
        for label, images in (("text only", ()), ("with one 256x256 PNG frame", (to_png(frame),))):
            ctxs = [{"request": i} for i in range(n)]  # one key each
            msgs = [{"role": "user", "content": prompt}]
            for c in ctxs:  # fill: one miss each
                gateway.complete("coder", msgs, images, c)
            times = []
            for c in ctxs:
                start = time.perf_counter()
                r = gateway.complete("coder", msgs, images, c)
                times.append(time.perf_counter() - start)
                if not r.cached:
                    raise RsbenchError("benchmark lookup was not a hit")
            times.sort()
            rows.append((label, statistics.median(times), times[int(0.99 * (len(times) - 1))]))
        print(f"cache-hit lookup through FMGateway.complete, {n} keys, diskcache store:")
        for label, med, p99 in rows:
            print(f"  {label:<28} median {med * 1e3:.3f} ms   p99 {p99 * 1e3:.3f} ms")
    return 0
