"""``rsbench fm ask`` and ``rsbench cache ...``: the gateway from the command line."""

from __future__ import annotations

import argparse
import dataclasses
import json
import statistics
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.floor.errors import ConfigError, FolderError, RsbenchError, path_problem
from benchmark.floor.fm.backends import is_standin
from benchmark.floor.fm.config import MODES, PAPER_MODELS, FMConfig, fm_mode, with_model_overrides
from benchmark.floor.fm.errors import FMCutOff
from benchmark.floor.fm.request import ROLES


def add_fm_options(p: argparse.ArgumentParser) -> None:
    """Adds the options that choose models and the cache mode (run, sweep, fm ask)."""
    p.add_argument("--fm-mode", choices=MODES, default=None,
                   help="FM cache mode: auto (hit, else call and store), replay (a miss is an "
                        "error), record (always call), off (default: $RSBENCH_FM_MODE or auto)")
    for role in ROLES:
        p.add_argument(f"--{role}-model", default=None, metavar="MODEL",
                       help=f"model of the {role} role, a litellm string such as "
                            f"openai/gpt-4o-mini (default: profile [fm], "
                            f"$RSBENCH_{role.upper()}_MODEL, else surrogate/{role})")
    p.add_argument("--paper-models", action="store_true",
                   help="use the paper's live models: " + ", ".join(
                       f"{r}={m}" for r, m in PAPER_MODELS.items()))


def cli_models(args: argparse.Namespace) -> dict[str, str]:
    """Returns the role -> model choices given on the command line."""
    chosen = dict(PAPER_MODELS) if getattr(args, "paper_models", False) else {}
    for role in ROLES:
        if getattr(args, f"{role}_model", None):
            chosen[role] = getattr(args, f"{role}_model")
    return chosen


def _stage_context(task, stage: str, args: argparse.Namespace, gateway) -> tuple[dict, dict, list]:
    """Returns (template values, stand-in context, images) for one stage of ``fm ask``."""
    from benchmark.floor.fm.prompts import render
    from envs.base import record_episode

    values: dict[str, Any] = {}
    context: dict[str, Any] = {"task": task.name, "stage": stage}
    images: list = []
    needs_episode = stage in ("critic", "vlm_only", "refine", "policy", "planner")
    frames: list = []
    if stage in ("critic", "vlm_only", "refine") and args.images:
        frames = [_read_png(path) for path in args.images]
    elif needs_episode:
        # A sample failed episode: random actions from the first eval start state.
        episode = record_episode(task, None, task.eval_seeds(1)[0], n_frames=args.frames)
        frames = episode.frames
    if needs_episode:
        values.update(n_frames=len(frames))
        if stage in ("critic", "vlm_only"):
            images = frames
    if stage in ("refine", "vlm_only", "repair", "eureka"):
        program = _read_program(args.program) if args.program else _ask_initial(task, gateway)
        values.update(program=program.strip(), version=args.version,
                      next_version=args.version + 1, code=program.strip(),
                      category="forbidden", error="(example) the checker's message")
        context.update(program=program, version=args.version + 1, code=program)
    if stage == "refine":
        diagnosis = args.diagnosis or _whole(gateway.complete(
            "critic", render(task, "critic", n_frames=len(frames)), frames,
            {"task": task.name, "stage": "critic"}), gateway,
            "the critic's diagnosis the refine prompt needs").text
        values["diagnosis"] = diagnosis
        context["diagnosis"] = diagnosis
    if stage == "eureka":
        values["statistics"] = _example_statistics(task, values["program"], args.version)
    if stage in ("policy", "planner"):
        last = episode.records[-1]
        state = {k: v for k, v in last.items() if k != "info"}
        values["state"] = json.dumps(state)
        context["state"] = state
    return values, context, images


def _l2r_request(task, stage: str, gateway) -> tuple[list[dict], dict, list]:
    """Returns (messages, stand-in context, images) of an L2R stage as methods/l2r.py asks
    it; ``l2r_params`` first asks the motion descriptor for the description it reads."""
    from methods.l2r import motion_prompt, params_prompt

    context: dict[str, Any] = {"task": task.name, "stage": "l2r_motion"}
    if stage == "l2r_motion":
        return motion_prompt(task), context, []
    motion = gateway.complete("coder", motion_prompt(task), context=context,
                              meta={"task": task.name, "stage": "l2r_motion"})
    description = _whole(motion, gateway, "the motion description l2r_params needs").text.strip()
    context = {"task": task.name, "stage": stage, "description": description, "attempt": 0}
    return params_prompt(task, description), context, []


def _ask_initial(task, gateway) -> str:
    from benchmark.floor.fm.prompts import render
    from benchmark.floor.reward_code.extract import extract_code

    answer = gateway.complete("coder", render(task, "initial"), (),
                              {"task": task.name, "stage": "initial", "version": 1},
                              meta={"task": task.name, "stage": "initial"})
    answer = _whole(answer, gateway, "the initial program this stage starts from")
    return extract_code(answer.text, task.reward_signature.function)


def _read_program(path: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise path_problem(exc, "program file (--program)") from None
    except UnicodeDecodeError:
        raise FolderError(f"cannot use program file (--program) {path}: it is not UTF-8 "
                          "text; give the Python file of a reward program") from None


def _example_statistics(task, program: str, version: int) -> str:
    """Eureka's reflection table for ``program`` on states the task samples (a run shows the
    statistics of its recent training windows; here there is no training: success 0)."""
    import numpy as np

    from benchmark.floor.reward_code import compile_reward
    from methods.core.reward_stats import Reflection, render_table, term_statistics

    compiled = compile_reward(program, task)
    rows = task.sample_reward_inputs(256, np.random.default_rng(0))
    inputs = tuple(rows[k] for k in task.reward_signature.array_args)
    terms = term_statistics(compiled, task, inputs)
    return render_table(Reflection(version, 0.0, 20, 0, 256, terms))


def _read_png(path: str) -> bytes:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise path_problem(exc, "frame (--images)") from None
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise FolderError(f"cannot use frame (--images) {path}: it is not a PNG file; give PNG "
                          "frames such as rsbench render writes")
    return data


def cut_off_message(response, max_tokens: int, what: str = "the answer") -> str:
    """Says that ``what`` was cut off at the length limit and how to get a whole one."""
    return (f"{what} was cut off at the length limit (finish_reason=length, "
            f"fm.max_tokens={max_tokens}, key {response.key[:16]}); a method would not use "
            "it. Raise the limit (fm ask: --max-tokens N; run or sweep: --set "
            "fm.max_tokens=N; a new limit is a new cache key) or ask for a shorter answer")


def _whole(response, gateway, what: str):
    """Returns ``response`` when it is complete; raises FMCutOff when it was cut off."""
    if response.cut_off:
        raise FMCutOff(cut_off_message(response, gateway.cfg.max_tokens, what))
    return response


# Settings ``fm ask`` takes from its options: name -> (lowest value, the rule in words).
_ASK_LIMITS: dict[str, tuple[float, str]] = {
    "timeout_s": (1e-3, "> 0 seconds"), "retries": (0, ">= 0"), "max_tokens": (1, ">= 1")}


def make_gateway(args: argparse.Namespace, cfg: FMConfig | None = None):
    """Builds a gateway from the command line's models, mode, api base, timeout, retries
    and answer length limit."""
    from benchmark.floor.fm.gateway import FMGateway

    cfg = with_model_overrides(cfg or FMConfig(), cli_models(args))
    changes = {name: getattr(args, name) for name in _ASK_LIMITS
               if getattr(args, name, None) is not None}
    for name, value in changes.items():
        low, rule = _ASK_LIMITS[name]
        if not value >= low:
            raise ConfigError(f"--{name.replace('_', '-')} must be {rule}, got {value}")
    if getattr(args, "api_base", None):
        changes["api_base"] = args.api_base
    try:
        cfg = dataclasses.replace(cfg, **changes)
    except ValueError as exc:
        raise ConfigError(f"fm settings cannot be used: {exc}") from None
    return FMGateway(cfg, fm_mode(args.fm_mode))


def cmd_ask(args: argparse.Namespace) -> int:
    try:
        return _ask(args)
    except FMCutOff as exc:  # an answer the asked stage depends on was cut off: exit 1
        print(f"error: {exc}", file=sys.stderr)
        return 1


def _ask(args: argparse.Namespace) -> int:
    import methods  # noqa: F401  (methods declare the prompt stages they ask)
    from benchmark.floor.fm.prompts import STAGES, render
    from envs import get_task

    role = STAGES.get(args.stage).role
    task = get_task(args.task)
    gateway = make_gateway(args)
    if args.stage in ("l2r_motion", "l2r_params"):
        messages, context, images = _l2r_request(task, args.stage, gateway)
    else:
        values, context, images = _stage_context(task, args.stage, args, gateway)
        messages = render(task, args.stage, **values)
    response = gateway.complete(role, messages, images, context, sample=args.sample,
                                meta={"task": task.name, "stage": args.stage})
    _print_exchange(messages, images, role, response)
    if response.cut_off:
        print(f"error: {cut_off_message(response, gateway.cfg.max_tokens)}", file=sys.stderr)
        return 1
    return 0


def _print_exchange(messages: list[dict], images: list, role: str, response) -> None:
    for m in messages:
        print(f"----- {m['role']} -----\n{m['content']}")
    if images:
        print(f"----- {len(images)} frames attached as PNG data URLs -----")
    print(f"----- answer ({role}) -----\n{response.text.rstrip()}")
    standin = " (offline stand-in)" if is_standin(response.model) else ""
    print(f"----- model: {response.model}{standin}; cached: {response.cached}; "
          f"key: {response.key[:16]}; recorded latency: {response.latency_s:.3f} s; "
          f"tokens: {response.usage.get('total_tokens', 0)}"
          + ("; cut off at the length limit" if response.cut_off else ""))


def _store(args):
    from benchmark.floor.fm.store import open_store

    return open_store(args.cache)


def _layer(args):
    from benchmark.floor.fm.store import CassetteLayer

    return CassetteLayer(args.cassettes) if args.cassettes else CassetteLayer()


def cmd_cache(args: argparse.Namespace) -> int:
    from benchmark.floor.fm import cassettes

    if args.cache_command == "bench":
        return cache_bench(args.n)
    store = _store(args)
    if args.cache_command == "export":
        n = cassettes.export(store, Path(args.file), args.task, args.run or (), _layer(args))
        print(f"exported {n} entries to {args.file}")
    elif args.cache_command == "import":
        n, problems = cassettes.import_cassette(store, Path(args.file))
        print(f"imported {n} entries from {args.file} into {store.path}")
        for p in problems:
            print(f"skipped: {p}")
        return 1 if problems else 0
    elif args.cache_command == "verify":
        checked, problems = cassettes.verify(store, _layer(args))
        print(f"checked {checked} entries: {len(problems)} damaged")
        for p in problems:
            print(f"- {p}")
        return 1 if problems else 0
    elif args.cache_command == "stats":
        print(json.dumps(cassettes.stats(store, _layer(args)), indent=2))
    return 0


def cache_bench(n: int) -> int:
    """Times cache-hit lookups through the full ``complete`` path; prints median and p99."""
    from benchmark.floor.fm.gateway import FMGateway

    with tempfile.TemporaryDirectory() as tmp:
        gateway = FMGateway(FMConfig(), "auto", store=Path(tmp) / "cache",
                            cassettes=Path(tmp) / "none")
        prompt = "Write a reward program for the task. " * 40  # ~1.5 kB, like a real prompt
        frame = np.random.default_rng(0).integers(0, 255, (256, 256, 3), dtype=np.uint8)
        from benchmark.floor.fm.request import to_png

        png = to_png(frame)
        rows = []
        for label, images in (("text only", ()), ("with one 256x256 PNG frame", (png,))):
            ctxs = [{"task": "reach", "stage": "initial", "version": i} for i in range(n)]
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


def add_parsers(sub) -> None:
    """Registers ``fm`` and ``cache`` under the main parser's subcommands."""
    fm = sub.add_parser("fm", help="talk to the foundation-model gateway")
    fm_sub = fm.add_subparsers(dest="fm_command", required=True, metavar="COMMAND")
    ask = fm_sub.add_parser("ask", help="render one stage's prompt, ask its model, print both")
    ask.add_argument("--task", required=True, help="task whose prompts are used")
    # The stages are declared by the methods that ask them; importing the methods (torch)
    # to list them here would make every rsbench command a second slower to start.
    ask.add_argument("--stage", required=True,
                     help="prompt stage, declared by the methods that ask it (initial, critic, "
                          "refine, repair, ...; an unknown name lists them all)")
    ask.add_argument("--program", default=None,
                     help="file with the current program (refine, vlm_only, repair; default: the "
                          "coder's answer to the initial stage)")
    ask.add_argument("--diagnosis", default=None,
                     help="diagnosis for the refine stage (default: the critic's answer)")
    ask.add_argument("--version", type=int, default=1, help="current program version")
    ask.add_argument("--frames", type=int, default=4, help="frames of the sample failed episode")
    ask.add_argument("--images", nargs="+", default=None, metavar="PNG",
                     help="critic, vlm_only, refine: these PNG frames (in time order) instead "
                          "of a sample failed episode's (rsbench render writes such frames)")
    ask.add_argument("--sample", type=int, default=0, help="sample index (part of the key)")
    ask.add_argument("--api-base", default=None,
                     help="base URL of an OpenAI-compatible server for openai/... models")
    defaults = FMConfig()
    ask.add_argument("--timeout-s", type=float, default=None, metavar="SECONDS",
                     help=f"timeout of one live request (default: {defaults.timeout_s:g})")
    ask.add_argument("--retries", type=int, default=None, metavar="N",
                     help="retries after a rate limit (429), a timeout or a refused "
                          f"connection (default: {defaults.retries})")
    ask.add_argument("--max-tokens", type=int, default=None, metavar="N",
                     help="answer length limit sent to live models, part of the cache key "
                          f"(default: {defaults.max_tokens})")
    add_fm_options(ask)
    ask.set_defaults(func=cmd_ask)

    cache = sub.add_parser("cache", help="inspect, export and import cached FM answers")
    cache_sub = cache.add_subparsers(dest="cache_command", required=True, metavar="COMMAND")
    helps = {"export": "write entries to a cassette (.jsonl, sorted by key; .jsonl.gz compressed)",
             "import": "add a cassette's entries to the local store",
             "stats": "entries, hits, misses, models, recorded latencies and tokens",
             "verify": "check every entry's checksum and key",
             "bench": "time cache-hit lookups (median and p99)"}
    for name, text in helps.items():
        p = cache_sub.add_parser(name, help=text)
        p.add_argument("--cache", default=None,
                       help="store: a folder, or redis://HOST:PORT/DB for the shared Redis "
                            "store (default: $RSBENCH_FM_CACHE or .rsbench/fm-cache)")
        p.add_argument("--cassettes", default=None,
                       help="cassette folder (default: results/cassettes)")
        if name in ("export", "import"):
            p.add_argument("file", help="cassette file (.jsonl, or .jsonl.gz: gzip-compressed)")
        if name == "export":
            p.add_argument("--task", default=None, help="only entries of this task")
            p.add_argument("--run", action="append", type=Path,
                           help="only entries this run folder used (repeatable)")
        if name == "bench":
            p.add_argument("--n", type=int, default=1000, help="number of keys")
        p.set_defaults(func=cmd_cache)
