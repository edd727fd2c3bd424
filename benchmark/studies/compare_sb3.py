"""The suite's ``sac`` against stable-baselines3 SAC + HerReplayBuffer: learning curves.

Same environment, network sizes (3x256 ReLU), batch (256), update ratio (one gradient step
per environment step, taken after each episode), discount, Polyak rate, fixed entropy
temperature, HER "future" with 4 sampled goals (= relabelling probability 0.8), replay that
holds the whole run, and the same number of environment steps; SB3's side is built by
``benchmark.studies.speed.sb3_sac_her``, which ``rsbench speed`` times too.

Each (task, learner, seed) is one run, trained in turn. Both learners are evaluated at step
0 and every ``--eval-every`` environment steps on the task's fixed evaluation seeds with the
deterministic policy (``benchmark.harness.evaluation.evaluate``, ``--episodes`` episodes).
Training is split into chunks that end at those steps: the suite's ``learn(chunk)`` plays
whole episodes; SB3's ``learn(chunk, reset_num_timesteps=False)`` keeps its step count,
episode in progress and replay, and with ``train_freq=(1, "episode")`` each call ends at an
episode's end after its gradient steps, so the chunks train exactly as one long call does
(``learning_starts`` counts the same steps; tests/benchmark/studies/test_compare_sb3.py
checks that the weights come out identical). A run's curve, its settings, package versions
and CPU go to ``--out/<task>/<learner>/seed<N>.json``, rewritten after every evaluation
(``finished`` false until the last). After every evaluation the learner is also saved under
``seed<N>.checkpoints/`` (``benchmark.studies.compare_learners``: a run longer than a session
goes on in the next one, exactly as if it had not stopped; the folder is removed when the run
ends). On relaunch a finished run's file is skipped, an unfinished one resumes from its latest
checkpoint (``resumed_at`` lists the steps), and one without a checkpoint at the same settings
is run again from the start.

``--summary`` reads those files and prints, per task, each learner's mean +- std success over
its seeds at every evaluation step, final success, CPU minutes and steps/s, and a verdict by
this rule: the suite is **at least as sample-efficient** as SB3 when, at every evaluation
step after step 0 that both learners reached, suite mean >= SB3 mean - max(suite std, SB3
std) (std over seeds, ddof 1; 0 for one seed), i.e. it is never behind by more than the seed
noise; the steps that break the rule are listed. Step 0 is shown but not judged: there
neither learner has taken a sample, and success is the initial networks'.

Training imports torch, the envs and the learners where it needs them, so ``--summary`` and
paper/fig_sb3.py, which only read the JSON files, start fast.

Usage: python -m benchmark.studies.compare_sb3 [--steps 5000] [--tasks FetchReach-v4,FetchPush-v4]
           [--seeds 0,1,2] [--learners suite,sb3] [--eval-every 10000] [--episodes 50]
           [--threads 1] [--out results/studies/compare_sb3]
       python -m benchmark.studies.compare_sb3 --summary [--out results/studies/compare_sb3]
Needs the optional extra for SB3's side: pip install 'rsbench[compare]' (stable-baselines3).
"""

from __future__ import annotations

import argparse
import importlib.util
import json
import platform
import shutil
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from importlib import metadata
from pathlib import Path
from typing import Any

import numpy as np

from benchmark.harness import provenance
from benchmark.harness.run_folder import atomic_write
from benchmark.studies.compare_learners import BUILDERS, SHARED, Learner, fetch_task, shared_agent
from benchmark.studies.speed import NOT_INSTALLED

LEARNERS = {"suite": "rsbench sac", "sb3": "SB3 SAC+HER"}
"""Learner name -> its label in the summary and the figure."""
DEFAULT_OUT = Path(__file__).resolve().parents[2] / "results" / "studies" / "compare_sb3"
TOLERANCE = 1e-9
"""Slack on the verdict's comparison, for success rates that are equal up to rounding."""


@dataclass(frozen=True)
class Study:
    """What every run of one invocation shares."""

    steps: int
    """Environment steps per run (at least: both learners finish the episode in progress)."""
    eval_every: int
    """Environment steps between evaluations (the first is at step 0)."""
    episodes: int
    """Evaluation episodes, on the task's fixed eval seeds."""
    threads: int = 1
    """Torch threads of each learner."""


# ---- one run: a learning curve --------------------------------------------------------------


def eval_targets(steps: int, eval_every: int) -> list[int]:
    """Returns the steps to evaluate at: 0, every ``eval_every`` steps, and ``steps``."""
    return sorted({0, *range(eval_every, steps, eval_every), steps})


def run_curve(env_id: str, learner: str, seed: int, study: Study,
              on_evaluation: Callable[[list[dict[str, float]]], None], checkpoints: Path,
              evaluations: list[dict[str, float]] | None = None) -> dict[str, float]:
    """Trains one learner, evaluating it at ``eval_targets``; after each evaluation it calls
    ``on_evaluation`` with the evaluations so far and saves the learner under ``checkpoints``.
    Given the ``evaluations`` of an unfinished run, it restores the checkpoint of the last
    one and goes on from there. Returns the throughput of its training.

    CPU seconds (``time.process_time``) count from before the learner is built, training and
    evaluations together, and go on from the stored ones on a resume; ``train_*`` count only
    ``learn``.
    """
    from benchmark.harness.evaluation import evaluate
    from benchmark.harness.runner import seed_everything  # what a suite run does, exactly

    task = fetch_task(env_id)
    seed_everything(seed, study.threads, "cpu")
    evaluations = list(evaluations or [])
    last = evaluations[-1] if evaluations else {"cpu_s": 0.0, "train_cpu_s": 0.0,
                                                "train_wall_s": 0.0}
    cpu_start = time.process_time() - last["cpu_s"]
    train_wall, train_cpu = last["train_wall_s"], last["train_cpu_s"]
    run = BUILDERS[learner](task, shared_agent(task, study.steps), seed)
    if evaluations:
        run.restore(checkpoint_folder(checkpoints, int(last["step"])))
    eval_env = task.make_env()
    try:
        for target in eval_targets(study.steps, study.eval_every):
            if evaluations and target <= evaluations[-1]["step"]:
                continue
            if target > run.steps:
                wall, cpu = time.perf_counter(), time.process_time()
                run.learn(target - run.steps)
                train_wall += time.perf_counter() - wall
                train_cpu += time.process_time() - cpu
            result = evaluate(task, run.act, study.episodes, env=eval_env)
            evaluations.append({"step": run.steps, "success": result.success_rate,
                                "cpu_s": time.process_time() - cpu_start,
                                "train_cpu_s": train_cpu, "train_wall_s": train_wall})
            # The file first: a kill between the two leaves the previous checkpoint, which the
            # file also holds, so the run resumes from it and trains the last stretch again.
            on_evaluation(evaluations)
            save_checkpoint(run, checkpoints, run.steps)
    finally:
        eval_env.close()
        run.close()
    return {"steps": run.steps, "train_wall_s": train_wall, "train_cpu_s": train_cpu,
            "steps_per_s": run.steps / train_wall if train_wall > 0 else float("nan")}


def checkpoint_folder(checkpoints: Path, step: int) -> Path:
    """Returns the folder of the learner saved after the evaluation at ``step``."""
    return checkpoints / f"step{step}"


def save_checkpoint(run: Learner, checkpoints: Path, step: int) -> None:
    """Saves ``run`` as the checkpoint of ``step`` and drops the older ones: written into a
    temporary folder and renamed, so a kill leaves the previous checkpoint whole."""
    checkpoints.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=".tmp-", dir=checkpoints))
    run.save(tmp)
    final = checkpoint_folder(checkpoints, step)
    if final.exists():
        shutil.rmtree(final)
    tmp.rename(final)
    for old in checkpoints.iterdir():
        if old != final:
            shutil.rmtree(old)


def saved_steps(checkpoints: Path) -> list[int]:
    """Returns the steps that have a whole checkpoint under ``checkpoints``."""
    if not checkpoints.is_dir():
        return []
    return sorted(int(p.name[4:]) for p in checkpoints.iterdir()
                  if p.name.startswith("step") and p.name[4:].isdigit())


def run_path(out: Path, env_id: str, learner: str, seed: int) -> Path:
    """Returns where the curve of one run is stored."""
    return out / env_id / learner / f"seed{seed}.json"


def _versions() -> dict[str, str]:
    versions = provenance.package_versions()
    try:
        versions["stable-baselines3"] = metadata.version("stable-baselines3")
    except metadata.PackageNotFoundError:
        versions["stable-baselines3"] = "not installed"
    return versions


def run_config(env_id: str, learner: str, seed: int, study: Study) -> dict[str, Any]:
    """Returns what a run's file records about how it was run."""
    task = fetch_task(env_id)
    return {"task": env_id, "learner": learner, "seed": seed, "shared": dict(SHARED),
            "agent": asdict(shared_agent(task, study.steps)), **asdict(study),
            "versions": _versions(), "git": provenance.git_commit(),
            "machine": {**provenance.machine(), "processor": platform.processor()}}


def _write(path: Path, doc: dict[str, Any]) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    atomic_write(path, (json.dumps(doc, indent=1) + "\n").encode())


def checkpoints_path(out: Path, env_id: str, learner: str, seed: int) -> Path:
    """Returns the folder of one run's checkpoints (not committed; removed when it ends)."""
    return out / env_id / learner / f"seed{seed}.checkpoints"


SAME_RUN = ("shared", "agent", "steps", "eval_every", "episodes", "threads", "git")
"""The run-file settings a resumed run must share with the invocation (the commit too: a
run goes on only with the code that began it)."""


def _resumable(old: dict[str, Any], new: dict[str, Any], checkpoints: Path) -> list[dict]:
    """Returns the evaluations an unfinished run goes on from: those up to its latest
    checkpoint, when its settings are the invocation's ([]: run it again from the start)."""
    if any(old.get("config", {}).get(k) != new[k] for k in SAME_RUN):
        return []
    steps = [e["step"] for e in old.get("evaluations", [])]
    saved = [s for s in saved_steps(checkpoints) if s in steps]
    if not saved:
        return []
    return old["evaluations"][:steps.index(saved[-1]) + 1]


def run_one(out: Path, env_id: str, learner: str, seed: int, study: Study) -> Path:
    """Trains and stores one run unless its finished file exists; an unfinished one goes on
    from its latest checkpoint. Returns the file."""
    path = run_path(out, env_id, learner, seed)
    checkpoints = checkpoints_path(out, env_id, learner, seed)
    name = f"{env_id} {learner} seed {seed}"
    doc: dict[str, Any] = {"config": run_config(env_id, learner, seed, study),
                           "finished": False, "evaluations": [], "resumed_at": []}
    if path.exists():
        old = json.loads(path.read_text())
        if old.get("finished"):
            cfg = old["config"]
            if (cfg["steps"], cfg["eval_every"], cfg["episodes"]) != (
                    study.steps, study.eval_every, study.episodes):
                print(f"{name}: note: stored with steps {cfg['steps']}, eval every "
                      f"{cfg['eval_every']}, {cfg['episodes']} episodes; delete {path} to rerun "
                      "it with this invocation's settings", flush=True)
            print(f"{name}: finished already ({path}); skipped", flush=True)
            return path
        doc["evaluations"] = _resumable(old, doc["config"], checkpoints)
        if doc["evaluations"]:
            step = doc["evaluations"][-1]["step"]
            doc["resumed_at"] = [*old.get("resumed_at", []), step]
            print(f"{name}: {path} is unfinished; resuming from its checkpoint at step "
                  f"{step:,}", flush=True)
        else:
            print(f"{name}: {path} is unfinished and has no checkpoint at these settings; "
                  "running it again from the start", flush=True)

    def store(evaluations: list[dict[str, float]]) -> None:
        doc["evaluations"] = evaluations
        _write(path, doc)
        last = evaluations[-1]
        print(f"{name}: step {last['step']:>7,}  success {100 * last['success']:5.1f}%  "
              f"CPU {last['cpu_s'] / 60:6.1f} min", flush=True)

    doc["throughput"] = run_curve(env_id, learner, seed, study, store, checkpoints,
                                  doc["evaluations"])
    doc["finished"] = True
    _write(path, doc)
    shutil.rmtree(checkpoints, ignore_errors=True)
    print(f"{name}: {doc['throughput']['steps_per_s']:.1f} env steps/s (updates included); "
          f"wrote {path}", flush=True)
    return path


# ---- the summary ----------------------------------------------------------------------------


def load_runs(out: Path) -> list[dict[str, Any]]:
    """Returns the stored runs under ``out`` (``<task>/<learner>/seed<N>.json``), unfinished
    ones included, sorted by task, learner and seed."""
    # Every JSON file two levels down is a run (the suite's run folders are not involved).
    runs = [json.loads(p.read_text()) for p in sorted(Path(out).glob("*/*/*.json"))]
    runs = [r for r in runs if r.get("evaluations")]
    return sorted(runs, key=lambda r: (r["config"]["task"], r["config"]["learner"],
                                       r["config"]["seed"]))


def step_stats(runs: list[dict[str, Any]]) -> dict[int, tuple[float, float, int]]:
    """Returns step -> (mean, std, seeds) of the runs' success at that evaluation step (std
    over seeds with ddof 1; 0 for one seed)."""
    at: dict[int, list[float]] = {}
    for run in runs:
        for e in run["evaluations"]:
            at.setdefault(int(e["step"]), []).append(float(e["success"]))
    return {step: (float(np.mean(v)), float(np.std(v, ddof=1)) if len(v) > 1 else 0.0, len(v))
            for step, v in sorted(at.items())}


def failing_steps(suite: dict[int, tuple[float, float, int]],
                  sb3: dict[int, tuple[float, float, int]]) -> tuple[list[int], list[int]]:
    """Returns (the evaluation steps after step 0 both learners reached, those of them where
    the suite's mean is below SB3's by more than the larger std: the module docstring's
    rule). Step 0 is left out: neither learner has trained, so its success is the initial
    networks', which says nothing of how much either learns from its samples."""
    common = sorted((set(suite) & set(sb3)) - {0})
    fail = [s for s in common
            if suite[s][0] < sb3[s][0] - max(suite[s][1], sb3[s][1]) - TOLERANCE]
    return common, fail


def _cell(stats: dict[int, tuple[float, float, int]], step: int) -> str:
    if step not in stats:
        return "-"
    mean, std, n = stats[step]
    return f"{100 * mean:.1f} ± {100 * std:.1f} (n={n})"


def _final_row(learner: str, runs: list[dict[str, Any]]) -> str:
    last = [r["evaluations"][-1] for r in runs]
    success = np.array([e["success"] for e in last])
    std = float(np.std(success, ddof=1)) if len(success) > 1 else 0.0
    rates = [r["throughput"]["steps_per_s"] for r in runs if r.get("finished")]
    rate = f"{np.mean(rates):.1f}" if rates else "-"
    busy = sum(not r.get("finished") for r in runs)
    seeds = f"{len(runs)}" + (f" ({busy} unfinished)" if busy else "")
    return (f"| {LEARNERS[learner]} | {seeds} | {int(np.mean([e['step'] for e in last])):,} | "
            f"{100 * success.mean():.1f} ± {100 * std:.1f} | "
            f"{np.mean([e['cpu_s'] for e in last]) / 60:.1f} | {rate} |")


def _verdict(stats: dict[str, dict[int, tuple[float, float, int]]]) -> str:
    if set(stats) != set(LEARNERS):
        missing = ", ".join(sorted(set(LEARNERS) - set(stats)))
        return f"No verdict: no runs of {missing} yet."
    common, fail = failing_steps(stats["suite"], stats["sb3"])
    if not common:
        return "No verdict: the learners share no evaluation step."
    if not fail:
        return ("Verdict: the suite's sac is at least as sample-efficient as SB3 SAC+HER "
                f"(within seed noise at all {len(common)} common evaluation steps).")
    return ("Verdict: the suite's sac is NOT at least as sample-efficient as SB3 SAC+HER: its "
            "mean is below SB3's by more than the larger std at step(s) "
            + ", ".join(f"{s:,}" for s in fail) + f" (of {len(common)} common steps).")


def task_summary(task: str, runs: list[dict[str, Any]]) -> str:
    """Returns the Markdown summary of one task's runs (module docstring)."""
    by_learner = {name: [r for r in runs if r["config"]["learner"] == name]
                  for name in LEARNERS}
    by_learner = {name: group for name, group in by_learner.items() if group}
    stats = {name: step_stats(group) for name, group in by_learner.items()}
    cfg = runs[0]["config"]
    lines = [f"## {task}", "",
             f"Success (%) on {cfg['episodes']} fixed evaluation episodes, mean ± std over "
             "seeds; '≥' marks a step where the suite is within seed noise of SB3 or ahead "
             "(step 0, before any training, is not judged).",
             "", "| step | " + " | ".join(LEARNERS[n] for n in by_learner) + " | ≥ |",
             "|---:|" + "---:|" * len(by_learner) + ":---:|"]
    fail = failing_steps(stats["suite"], stats["sb3"])[1] if len(stats) == 2 else []
    for step in sorted({s for st in stats.values() for s in st}):
        both = len(stats) == 2 and step > 0 and all(step in st for st in stats.values())
        mark = ("no" if step in fail else "yes") if both else "-"
        lines.append(f"| {step:,} | " + " | ".join(_cell(stats[n], step) for n in by_learner)
                     + f" | {mark} |")
    lines += ["", "| learner | seeds | steps | final success (%) | CPU min | "
              "env steps/s (updates included) |", "|---|---:|---:|---:|---:|---:|"]
    lines += [_final_row(name, group) for name, group in by_learner.items()]
    settings = {json.dumps([r["config"]["shared"], r["config"]["episodes"],
                            r["config"]["eval_every"]]) for r in runs}
    if len(settings) > 1:
        lines += ["", "Warning: these runs do not all share the same settings (SHARED, "
                  "evaluation episodes, eval every); the comparison is not like for like."]
    return "\n".join([*lines, "", _verdict(stats)])


def summary_text(out: Path) -> str | None:
    """Returns the summary of every task's runs under ``out`` (None: there are none)."""
    runs = load_runs(out)
    if not runs:
        return None
    tasks = sorted({r["config"]["task"] for r in runs})
    return "\n\n".join(task_summary(t, [r for r in runs if r["config"]["task"] == t])
                       for t in tasks)


# ---- the command line -----------------------------------------------------------------------


def _names(text: str, known: dict[str, str], parser: argparse.ArgumentParser) -> list[str]:
    names = [n.strip() for n in text.split(",") if n.strip()]
    unknown = [n for n in names if n not in known]
    if unknown or not names:
        parser.error(f"unknown learner(s) {', '.join(unknown) or '(none given)'}; "
                     f"known: {', '.join(known)}")
    return names


def _seeds(text: str, parser: argparse.ArgumentParser) -> list[int]:
    try:
        return [int(s) for s in text.split(",") if s.strip()]
    except ValueError:
        parser.error(f"--seeds takes a comma list of integers such as 0,1,2, not '{text}'")
    return []  # not reached: parser.error exits


def build_parser() -> argparse.ArgumentParser:
    """Returns the study's argument parser."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="environment steps per run")
    parser.add_argument("--tasks", default="FetchReach-v4,FetchPush-v4",
                        help="comma list of Gymnasium-Robotics env ids")
    parser.add_argument("--seeds", default="0", help="comma list of seeds (default: 0)")
    parser.add_argument("--learners", default="suite,sb3",
                        help=f"comma list of {', '.join(LEARNERS)} (default: both)")
    parser.add_argument("--eval-every", type=int, default=10_000,
                        help="environment steps between evaluations (default: 10000)")
    parser.add_argument("--episodes", type=int, default=50,
                        help="evaluation episodes, fixed seeds (default: 50)")
    parser.add_argument("--threads", type=int, default=1, help="torch threads of each run")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help="folder of the runs' JSON files (default: %(default)s)")
    parser.add_argument("--summary", action="store_true",
                        help="print the stored runs' tables and verdict; train nothing")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Runs the study (or prints its summary); returns the exit status."""
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.summary:
        text = summary_text(args.out)
        if text is None:
            print(f"no runs under {args.out}; run the study first (see --help)",
                  file=sys.stderr)
            return 1
        print(text)
        return 0
    learners, seeds = _names(args.learners, LEARNERS, parser), _seeds(args.seeds, parser)
    if min(args.steps, args.eval_every, args.episodes) < 1:
        parser.error("--steps, --eval-every and --episodes must be at least 1")
    if "sb3" in learners and importlib.util.find_spec("stable_baselines3") is None:
        print(f"{NOT_INSTALLED}; or pass --learners suite", file=sys.stderr)
        return 2
    tasks = [t.strip() for t in args.tasks.split(",") if t.strip()]
    for env_id in tasks:
        try:
            fetch_task(env_id)
        except Exception as exc:  # gymnasium's NameNotFound and kin: say which id
            parser.error(f"--tasks: '{env_id}' is not a registered env id ({exc})")
    study = Study(args.steps, args.eval_every, args.episodes, args.threads)
    for env_id in tasks:
        for learner in learners:
            for seed in seeds:
                run_one(args.out, env_id, learner, seed, study)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
