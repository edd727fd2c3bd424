"""One run: resolve its config, seed everything, train in chunks, evaluate, checkpoint, resume.

The run folder's layout (DESIGN.md section 4) is benchmark/harness/run_folder.py. The
checkpoint is written atomically after every evaluation and records the byte length of every
log, so a relaunched run resumes exactly where the checkpoint left it, whatever was
half-written after it.
"""

from __future__ import annotations

import hashlib
import json
import os
import random
import shutil
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmark.floor import numerics
from benchmark.floor.context import RunContext
from benchmark.floor.errors import ConfigError, FolderError, RunError
from benchmark.floor.fm.config import fm_mode as resolve_mode
from benchmark.floor.fm.gateway import FMGateway
from benchmark.floor.runlog import LATENCY_AWARE_SUCCESS, RunLog
from benchmark.floor.tensorboard_log import write_tensorboard
from benchmark.harness import provenance
from benchmark.harness.config import (
    IDENTITY_SCHEMA,
    Profile,
    ResolvedConfig,
    RunConfig,
    load_profile,
    resolve,
)
from benchmark.harness.evaluation import evaluate, evaluate_latency_aware
from benchmark.harness.run_folder import (
    CHECKPOINT,
    DEFAULT_RESULTS,
    FolderLock,
    check_folder_path,
    is_run,
    make_folder,
    read_manifest,
    remove_leftovers,
    run_path,
    temporary_path,
    write_manifest,
)
from envs import get_task
from methods import get_method

# progress(state, step, total): state is "running", "finished" or "skipped".
Progress = Callable[[str, int, int], None]


@dataclass(frozen=True)
class RunSpec:
    """What identifies a run before its config is resolved."""

    profile: str
    task: str
    method: str
    seed: int
    overrides: tuple[str, ...] = ()
    fm_models: tuple[tuple[str, str], ...] = ()
    """Role -> model pairs chosen on the command line."""


@dataclass(frozen=True)
class PlannedRun:
    """A run with its resolved config, id and folder."""

    spec: RunSpec
    profile: Profile
    config: ResolvedConfig
    run_id: str
    run_dir: Path = field(compare=False)


def run_id(profile: str, task: str, method: str, seed: int, config: ResolvedConfig,
           identity: dict[str, Any] | None = None) -> str:
    """Returns the hash of (profile, task, method, seed, resolved config) that names a run;
    ``identity`` replaces the config's ``identity()`` (to ask what an older tree made)."""
    identity = {"profile": profile, "task": task, "method": method, "seed": seed,
                "config": config.identity() if identity is None else identity}
    blob = json.dumps(identity, sort_keys=True, separators=(",", ":"))
    return hashlib.sha256(blob.encode()).hexdigest()[:16]


def plan(spec: RunSpec, results_root: Path | None = None, out: Path | None = None) -> PlannedRun:
    """Resolves a spec's config (raising on any bad input) and places its run folder."""
    if spec.seed < 0:
        raise ConfigError(f"seed must be >= 0, got {spec.seed}")
    profile = load_profile(spec.profile)
    config = resolve(profile, spec.task, spec.method, spec.overrides, dict(spec.fm_models))
    rid = run_id(profile.name, spec.task, spec.method, spec.seed, config)
    root = Path(results_root) if results_root is not None else DEFAULT_RESULTS
    if out is not None:
        check_folder_path(out, "--out")
    else:
        check_folder_path(root, "the results root (--results)")
    run_dir = out or run_path(root, profile.name, spec.task, spec.method, spec.seed)
    return PlannedRun(spec, profile, config, rid, Path(run_dir))


def run_status(planned: PlannedRun) -> str:
    """Returns "new", "finished", "running", "interrupted" or "failed"; raises if the folder
    belongs to another configuration.

    It only reads, so it needs no lock (a finished run in a read-only tree is skipped).
    """
    if not is_run(planned.run_dir):
        return "new"
    manifest = read_manifest(planned.run_dir)
    if manifest.get("run_id") != planned.run_id:
        message = (f"results folder {planned.run_dir} belongs to another configuration "
                   f"(run id {manifest.get('run_id')}, this run is {planned.run_id}); nothing "
                   "was changed. Use --out (or --results) to write elsewhere, or move that "
                   "folder aside.")
        if manifest.get("status") == "failed" and not (planned.run_dir / CHECKPOINT).exists():
            message += (f" That run failed before its first checkpoint ({manifest.get('error')})"
                        f"; if it was a mistake, remove it: rm -r {planned.run_dir}")
        raise FolderError(message)
    return str(manifest.get("status", "running"))


def seed_everything(seed: int, threads: int, device: str) -> None:
    """Seeds Python, NumPy and torch, and makes torch's kernels deterministic on ``threads``
    threads, as every run does before it builds its method (DESIGN.md section 5)."""
    random.seed(seed)
    np.random.seed(seed % 2**32)
    torch.manual_seed(seed)
    if device.startswith("cuda"):
        os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", ":4096:8")
    torch.use_deterministic_algorithms(True)
    torch.set_num_threads(threads)


def rng_state() -> dict[str, Any]:
    """Returns the global generators' states (Python, NumPy, torch) that a resume restores."""
    return {"python": random.getstate(), "numpy": np.random.get_state(),
            "torch": torch.get_rng_state()}


def set_rng_state(state: dict[str, Any]) -> None:
    """Restores the global generators' states that ``rng_state`` returned."""
    random.setstate(state["python"])
    np.random.set_state(state["numpy"])
    torch.set_rng_state(state["torch"])


def _new_manifest(planned: PlannedRun, old: dict[str, Any] | None) -> dict[str, Any]:
    spec = planned.spec
    return {
        "run_id": planned.run_id,
        "identity_schema": IDENTITY_SCHEMA,
        "learner_version": planned.config.identity().get("learner"),
        "profile": planned.profile.name,
        "profile_file": str(planned.profile.path),
        "task": spec.task,
        "method": spec.method,
        "seed": spec.seed,
        "overrides": list(spec.overrides),
        "config": planned.config.to_dict(),
        # Role -> model of every FM role the method uses; stand-ins are "surrogate/...".
        "fm_models": {r: planned.config.fm.model_for(r) for r in planned.config.fm_roles},
        "fm_mode": None,
        "versions": provenance.package_versions(),
        "git": provenance.git_commit(),
        "machine": provenance.machine(),
        "numerics": numerics.settings(),
        "status": "running",
        "attempts": (old or {}).get("attempts", 0) + 1,
        "created": (old or {}).get("created", time.strftime("%Y-%m-%dT%H:%M:%S%z")),
    }


def execute(planned: PlannedRun, progress: Progress | None = None,
            fm_mode: str | None = None) -> dict[str, Any]:
    """Runs (or resumes, or skips) one planned run and returns its final manifest.

    Args:
        planned: the run.
        progress: called after every evaluation.
        fm_mode: FM cache mode (default: ``RSBENCH_FM_MODE`` or auto); not part of the run id,
            since replaying must give the results of the original run.

    Raises:
        FolderError: the folder belongs to another configuration or cannot be written.
        RunError: the folder is in use, or the run failed.
    """
    # "Finished" is read before the write lock is taken: a finished run only needs skipping,
    # which works in a read-only tree too.
    if run_status(planned) == "finished":
        return _skip(planned, progress)
    problem = numerics.problem(planned.config.run.portable_numerics)
    if problem:  # refused before the folder is touched: the floats would not be the run's
        raise RunError(problem)
    created = _first_missing(planned.run_dir)
    make_folder(planned.run_dir)
    with FolderLock(planned.run_dir):
        status = run_status(planned)  # again, under the lock: another process may have won
        if status == "finished":
            return _skip(planned, progress)
        remove_leftovers(planned.run_dir)
        old = read_manifest(planned.run_dir) if status != "new" else None
        manifest = _new_manifest(planned, old)
        manifest["fm_mode"] = resolve_mode(fm_mode)
        write_manifest(planned.run_dir, manifest)
        try:
            final = _train(planned, manifest, progress)
        except BaseException as exc:
            if isinstance(exc, ConfigError) and created is not None and not (
                    planned.run_dir / CHECKPOINT).exists():
                # A value refused as the run was built: what this call made goes, so the
                # corrected command does not find a folder of "another configuration".
                shutil.rmtree(created, ignore_errors=True)
                raise
            if isinstance(exc, (KeyboardInterrupt, SystemExit)):
                # Stopped from outside: the last checkpoint stands, and relaunching resumes.
                manifest.update(status="interrupted", error=type(exc).__name__)
                write_manifest(planned.run_dir, manifest)
                raise
            manifest.update(status="failed", error=f"{type(exc).__name__}: {exc}",
                            traceback=traceback.format_exc(limit=20))
            write_manifest(planned.run_dir, manifest)
            raise RunError(f"run {planned.run_dir} failed: {type(exc).__name__}: {exc}") from exc
        manifest.update(status="finished", final=final,
                        finished=time.strftime("%Y-%m-%dT%H:%M:%S%z"))
        write_manifest(planned.run_dir, manifest)
        return manifest


def _first_missing(path: Path) -> Path | None:
    """Returns the outermost folder of ``path`` that does not exist yet (None: it exists)."""
    missing = None
    for folder in (path, *path.parents):
        if folder.exists():
            return missing
        missing = folder
    return missing


def _skip(planned: PlannedRun, progress: Progress | None) -> dict[str, Any]:
    total = planned.config.run.total_steps
    if progress:
        progress("skipped", total, total)
    return read_manifest(planned.run_dir)


def _train(planned: PlannedRun, manifest: dict[str, Any], progress: Progress | None) -> dict:
    run_cfg = planned.config.run
    task = get_task(planned.spec.task)
    seed_everything(planned.spec.seed, run_cfg.torch_threads, run_cfg.device)
    ckpt_path = planned.run_dir / CHECKPOINT
    ckpt = torch.load(ckpt_path, weights_only=False) if ckpt_path.exists() else None
    if ckpt is not None and ckpt.get("run_id") != planned.run_id:
        raise RunError(f"checkpoint {ckpt_path} belongs to run {ckpt.get('run_id')}")
    latency_aware = run_cfg.latency_aware and get_method(planned.spec.method).model_in_loop
    log = RunLog(planned.run_dir, (LATENCY_AWARE_SUCCESS,) if latency_aware else ())
    log.open(ckpt["log_sizes"] if ckpt else None)
    ctx = RunContext(planned.spec.seed, planned.run_dir, log, run_cfg.device,
                     fm_factory=lambda on_call: _gateway(planned, manifest["fm_mode"], on_call))
    method = get_method(planned.spec.method)(task, planned.config.method, ctx)
    next_eval = 0
    if ckpt is not None:
        method.load_state_dict(ckpt["method"])
        ctx.load_state_dict(ckpt["ctx"])
        set_rng_state(ckpt["rng"])
        next_eval = ckpt["next_eval"]
        ctx.event("resumed", from_step=ctx.env_steps, attempt=manifest["attempts"])
    size = method.eval_render_size()
    eval_env = task.make_env("rgb_array", size) if size else task.make_env()
    last: dict[str, Any] = ckpt["last_eval"] if ckpt else {}
    try:
        while next_eval <= run_cfg.total_steps:
            clock = _Clock()
            if ctx.env_steps < next_eval:
                method.learn(next_eval - ctx.env_steps)
            train_clock = clock.lap()
            method.watch(eval_env)
            episodes = eval_episodes(run_cfg, next_eval)
            result = evaluate(task, method.act, episodes, env=eval_env,
                              reset=method.reset_episode)
            held = evaluate_latency_aware(task, method, episodes, eval_env,
                                          planned.config.fm.standin_latency_s) \
                if latency_aware else None
            log.eval_row(ctx.env_steps, result.episodes, result.success_rate, result.mean_return,
                         (held[0].success_rate,) if held else ())
            ctx.event("eval_path", seed=task.eval_seeds(1)[0], path=result.first_path)
            last = {"step": ctx.env_steps, "success_rate": result.success_rate,
                    "return": result.mean_return}
            if held:
                ctx.event("latency_aware_eval", success_rate=held[0].success_rate,
                          calls=len(held[1].held),
                          held_steps_median=float(np.median(held[1].held)),
                          control_period_s=held[1].clock.control_period_s)
                last[LATENCY_AWARE_SUCCESS] = held[0].success_rate
            ctx.event("timing", attempt=manifest["attempts"], **train_clock, **clock.lap("eval"))
            next_eval = _next_eval(ctx.env_steps, run_cfg.eval_every, run_cfg.total_steps)
            _checkpoint(ckpt_path, planned.run_id, method, ctx, log, next_eval, last)
            if progress and next_eval <= run_cfg.total_steps:
                progress("running", ctx.env_steps, run_cfg.total_steps)
    finally:
        eval_env.close()
        log.close()
    if progress:
        progress("finished", ctx.env_steps, run_cfg.total_steps)
    return last


class _Clock:
    """Wall and process CPU seconds between laps: a run's ``timing`` events say what each
    stretch of training and each evaluation cost (budget studies read them; the CPU figure
    holds when another process shares the core, the wall figure when nothing does)."""

    def __init__(self) -> None:
        self.wall, self.cpu = time.perf_counter(), time.process_time()

    def lap(self, what: str = "train") -> dict[str, float]:
        wall, cpu = time.perf_counter(), time.process_time()
        out = {f"{what}_wall_s": round(wall - self.wall, 3),
               f"{what}_cpu_s": round(cpu - self.cpu, 3)}
        self.wall, self.cpu = wall, cpu
        return out


def _gateway(planned: PlannedRun, mode: str, on_call):
    return FMGateway(planned.config.fm, mode, on_call=on_call)


def eval_episodes(run_cfg: RunConfig, target: int) -> int:
    """Episodes of the evaluation due at step ``target``: the last one (at ``total_steps``)
    plays ``final_eval_episodes``, never fewer than a periodic one's ``eval_episodes``."""
    if target >= run_cfg.total_steps:
        return max(run_cfg.final_eval_episodes, run_cfg.eval_episodes)
    return run_cfg.eval_episodes


def _next_eval(step: int, every: int, total: int) -> int:
    """Returns the step of the next evaluation; past ``total`` once the last one is done."""
    if step >= total:
        return total + 1
    return min((step // every + 1) * every, total)


def _checkpoint(path: Path, rid: str, method: Any, ctx: RunContext, log: RunLog,
                next_eval: int, last: dict[str, Any]) -> None:
    state = {"run_id": rid, "method": method.state_dict(), "ctx": ctx.state_dict(),
             "rng": rng_state(), "log_sizes": log.sync(), "next_eval": next_eval,
             "last_eval": last}
    # The CSVs are flushed by log.sync(); written before the checkpoint, so a kill between
    # the two is redone on resume.
    write_tensorboard(log.run_dir)
    tmp = temporary_path(path)
    try:
        torch.save(state, tmp)
        with open(tmp, "rb") as f:
            os.fsync(f.fileno())
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise
