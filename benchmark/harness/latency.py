"""Deployment latency: how fast a trained policy controls, measured here, not quoted.

``rsbench latency --run RUN_DIR`` loads a run's checkpoint and times its deployment policy
at batch 1 on one core (torch and BLAS held to one thread, the process pinned to one CPU),
normalisation included, on observations the policy itself visits. Two forms of the same
networks are timed side by side on the same observations:

- ``torch``: the method's own ``act`` (PyTorch forward passes, as the evaluation runs it);
- ``numpy``: ``Method.deployed()``, the policy as NumPy matrix products
  (methods/core/deploy.py), checked against the first to float32 rounding.

For a two-level policy each call is one control step: the high level runs every ``k`` calls,
so the median is a low-level step and the p99 and the mean rate include the high level.
A method with a model in the loop (cap, direct_vlm) is reported from the per-call latencies
its run's cache recorded instead (``model_calls``), from the run folder alone: it needs no
checkpoint, so the committed runs of those methods are measured as they are.
Results go to ``latency.json`` in the run folder; ``paper/fig_latency.py`` reads them. The
VLA-sized transformer drawn beside them is timed by ``python -m benchmark.studies.vla_latency``.
"""

from __future__ import annotations

import argparse
import json
import os
import time
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.floor.errors import RunError
from benchmark.floor.fm.backends import is_standin
from benchmark.floor.runlog import read_events
from benchmark.harness import provenance
from benchmark.harness.run_folder import (
    CHECKPOINT,
    EVENTS,
    LATENCY,
    MANIFEST,
    find_runs,
    read_manifest,
)


def pin_to_one_core() -> int:
    """Pins this process to one CPU and torch to one thread; returns the CPU."""
    import torch

    cpu = min(os.sched_getaffinity(0))
    os.sched_setaffinity(0, {cpu})
    torch.set_num_threads(1)
    return cpu


def load_trained(run_dir: Path) -> tuple[Any, Any, dict[str, Any]]:
    """Returns (method, task, manifest) of a run, with the method restored from its
    checkpoint (the state after the run's last evaluation)."""
    import torch

    from benchmark.floor.context import RunContext
    from benchmark.harness.config import build_config, nest_flat
    from envs import get_task
    from methods import get_method

    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir)
    ckpt_path = run_dir / CHECKPOINT
    if not ckpt_path.exists():
        raise RunError(f"{run_dir} has no {CHECKPOINT} (checkpoints are not committed; "
                       "measure where the run was trained, or train it again)")
    ckpt = torch.load(ckpt_path, weights_only=False)
    if ckpt.get("run_id") != manifest["run_id"]:
        raise RunError(f"{ckpt_path} belongs to run {ckpt.get('run_id')}, not to this folder's "
                       f"run {manifest['run_id']}")
    task = get_task(manifest["task"])
    method_cls = get_method(manifest["method"])
    values = manifest["config"]["method"]
    if manifest.get("identity_schema", 1) < 2:  # a flat config, stored before parts
        values = nest_flat(method_cls.Config, values)
    cfg = build_config(method_cls.Config, values, "[methods]", run_dir / MANIFEST)
    # Timing only: the method is loaded, never trained, so nothing is logged.
    ctx = RunContext(manifest["seed"], run_dir, log=None)  # type: ignore[arg-type]
    method = method_cls(task, cfg, ctx)
    method.load_state_dict(ckpt["method"])
    return method, task, manifest


def visited_observations(task: Any, act, reset, episodes: int) -> tuple[list[dict], float]:
    """Plays ``episodes`` evaluation episodes; returns every observation met and the success
    rate (so the timed inputs are ones the policy really sees)."""
    env = task.make_env()
    observations, successes = [], []
    try:
        for seed in task.eval_seeds(episodes):
            obs, info = env.reset(seed=seed)
            reset()
            done = False
            while not done:
                observations.append(obs)
                obs, _, terminated, truncated, info = env.step(act(obs))
                done = terminated or truncated
            successes.append(float(bool(info.get("is_success", False))))
    finally:
        env.close()
    return observations, float(np.mean(successes))


def time_calls(act, reset, observations: list[dict], calls: int, episode_steps: int,
               warmup: int = 500) -> np.ndarray:
    """Returns the duration (s) of each of ``calls`` calls of ``act``, cycling through the
    observations and resetting every ``episode_steps`` calls, after ``warmup`` untimed ones."""
    n, clock = len(observations), time.perf_counter_ns
    out = np.empty(calls)
    for i in range(-warmup, calls):
        if i % episode_steps == 0:
            reset()
        obs = observations[i % n]
        start = clock()
        act(obs)
        if i >= 0:
            out[i] = clock() - start
    return out * 1e-9


def summarise(durations: np.ndarray) -> dict[str, float]:
    """Median and p99 per call (microseconds) and the rates they give (Hz)."""
    median, p99 = float(np.median(durations)), float(np.percentile(durations, 99))
    return {"calls": int(len(durations)), "median_us": median * 1e6, "p99_us": p99 * 1e6,
            "median_hz": 1.0 / median, "mean_hz": 1.0 / float(np.mean(durations))}


# Roles whose model is called while the policy acts (code-as-policies, the direct planner).
IN_THE_LOOP_ROLES = ("policy", "planner")


def in_the_loop_roles(manifest: dict[str, Any]) -> list[str]:
    """The run's model roles called while it acts (none: it is timed from its checkpoint; some:
    it is measured from the latencies its run recorded, which needs no checkpoint)."""
    return [r for r in manifest.get("fm_models", {}) if r in IN_THE_LOOP_ROLES]


def recorded_model_latency(run_dir: Path, manifest: dict[str, Any],
                           k: int | None) -> dict[str, Any] | None:
    """Returns the per-call latencies of in-the-loop models as the run's ``fm_call`` events
    recorded them (a cache hit carries the original call's latency), and the control rate
    they allow: one call per step for code-as-policies, one per ``k`` steps for a planner.
    None when the run calls no model while acting."""
    roles = in_the_loop_roles(manifest)
    if not roles:
        return None
    latencies = [float(event["latency_s"]) for event in read_events(run_dir, "fm_call")
                 if event.get("role") in roles]
    if not latencies:
        raise RunError(f"{run_dir}: no recorded {'/'.join(roles)} calls in {EVENTS}")
    record: dict[str, Any] = dict(summarise(np.array(latencies)))
    steps_per_call = 1 if roles == ["policy"] else (k or 1)
    models = {r: manifest["fm_models"][r] for r in roles}
    record.update(role="/".join(roles), models=models, steps_per_call=steps_per_call,
                  standin=all(is_standin(m) for m in models.values()),
                  # Calls alone, the low level's own compute left out: an upper bound.
                  control_hz=steps_per_call * record["median_hz"])
    return record


def measure_run(run_dir: Path, calls: int = 20_000, episodes: int = 5) -> dict[str, Any]:
    """Times a run's deployment policy in both forms; returns the record (not yet written).

    A method that calls a model while it acts (code-as-policies, the direct planner) is not
    timed by calling it (that would time the cache); its record holds the model latencies its
    run recorded (``model_calls``) and its evaluation success, read from the run folder alone
    (manifest and events), so a committed run without its checkpoint is measured too."""
    run_dir = Path(run_dir)
    manifest = read_manifest(run_dir)
    # A planner's interval is its two-level config's ``k``, as the run recorded it.
    k = ((manifest.get("config", {}).get("method") or {}).get("two_level") or {}).get("k")
    in_loop = recorded_model_latency(run_dir, manifest, k)
    if in_loop is not None:
        return {"run": str(run_dir), "task": manifest["task"], "method": manifest["method"],
                "seed": manifest["seed"], "step": (manifest.get("final") or {}).get("step"),
                "eval_success": (manifest.get("final") or {}).get("success_rate"),
                "fm_models": manifest.get("fm_models", {}), "model_calls": in_loop,
                "machine": provenance.machine()}
    method, task, manifest = load_trained(run_dir)
    observations, success = visited_observations(task, method.act, method.reset_episode,
                                                 episodes)
    forms: dict[str, tuple[Any, Any]] = {"torch": (method.act, method.reset_episode)}
    fast = method.deployed()
    if fast is not None:
        forms["numpy"] = (fast.act, fast.reset)
    record: dict[str, Any] = {
        "run": str(run_dir), "task": task.name, "method": manifest["method"],
        "seed": manifest["seed"], "step": (manifest.get("final") or {}).get("step"),
        "eval_success": success, "observations": len(observations),
        "k": getattr(getattr(method.cfg, "two_level", None), "k", None),
        "hidden": getattr(getattr(method.cfg, "agent", None), "hidden", None),
        "layers": getattr(getattr(method.cfg, "agent", None), "layers", None),
        "fm_models": manifest.get("fm_models", {}), "machine": provenance.machine(),
    }
    # Alternate the forms in rounds so a slow spell of the machine hits both alike.
    rounds = 4
    samples: dict[str, list[np.ndarray]] = {name: [] for name in forms}
    for _ in range(rounds):
        for name, (act, reset) in forms.items():
            samples[name].append(time_calls(act, reset, observations, calls // rounds,
                                            task.episode_steps))
    for name in forms:
        record[name] = summarise(np.concatenate(samples[name]))
    if fast is not None:
        record["max_action_difference"] = _largest_difference(method, fast, observations,
                                                              task.episode_steps)
        record["speedup"] = record["torch"]["median_us"] / record["numpy"]["median_us"]
    return record


def _largest_difference(method, fast, observations: list[dict], episode_steps: int) -> float:
    """Largest |action difference| between the two forms over the observations."""
    worst = 0.0
    for i, obs in enumerate(observations):
        if i % episode_steps == 0:
            method.reset_episode()
            fast.reset()
        worst = max(worst, float(np.max(np.abs(method.act(obs) - fast.act(obs)))))
    return worst


def measurable_runs(paths: list[Path]) -> list[Path]:
    """Returns the run folders under ``paths`` that can be measured: those holding a
    checkpoint, and those of a method with a model in the loop (measured from their events).

    Raises:
        RunError: there is none.
    """
    runs = [r for r in find_runs(paths)
            if (r / CHECKPOINT).exists() or in_the_loop_roles(read_manifest(r))]
    if not runs:
        raise RunError(f"no run folder with a checkpoint (or a model in the loop) under "
                       f"{', '.join(map(str, paths))}")
    return runs


def cmd_latency(args: argparse.Namespace) -> int:
    """``rsbench latency``: times each run's deployment policy and writes its latency.json."""
    cpu = pin_to_one_core()
    print(f"pinned to CPU {cpu}; torch threads 1; batch 1")
    for run_dir in measurable_runs([Path(p) for p in args.run]):
        record = measure_run(run_dir, args.calls, args.episodes)
        (run_dir / LATENCY).write_text(json.dumps(record, indent=1) + "\n")
        line = f"{record['task']}/{record['method']}/seed{record['seed']}:"
        for name in ("torch", "numpy"):
            if name in record:
                r = record[name]
                line += (f" {name} median {r['median_us']:.1f} us ({r['median_hz']:,.0f} Hz) "
                         f"p99 {r['p99_us']:.1f} us, mean rate {r['mean_hz']:,.0f} Hz;")
        if "model_calls" in record:
            r = record["model_calls"]
            standin = " (offline stand-in: no model inference)" if r["standin"] else ""
            line += (f" {r['role']} model calls recorded{standin}: {r['calls']} calls, median "
                     f"{r['median_us'] / 1e3:.2f} ms, p99 {r['p99_us'] / 1e3:.2f} ms; one call "
                     f"per {r['steps_per_call']} steps -> at most {r['control_hz']:,.0f} Hz")
        if "speedup" in record:
            line += (f" numpy/torch {record['speedup']:.1f}x, largest action difference "
                     f"{record['max_action_difference']:.1e}")
        print(line)
    return 0

