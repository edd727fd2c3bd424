"""The ``rsbench`` command line: list, run, sweep, results, figures, latency, ..."""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

from benchmark.floor.errors import RsbenchError, RunError, path_problem

REPO_ROOT = Path(__file__).resolve().parents[2]


def _die_with_parent() -> None:
    """In a sweep worker, asks Linux to SIGKILL this process when the sweep process dies."""
    parent = os.environ.get("RSBENCH_PARENT_PID")
    if not parent or not sys.platform.startswith("linux"):
        return
    import ctypes
    import signal

    pr_set_pdeathsig = 1
    ctypes.CDLL("libc.so.6", use_errno=True).prctl(pr_set_pdeathsig, signal.SIGKILL)
    if os.getppid() != int(parent):  # the parent died before prctl took effect
        raise SystemExit(1)


def cmd_list(args: argparse.Namespace) -> int:
    # Importing the registries is the cost of this command (~1.5 s, nearly all of it torch,
    # which every method module imports to define its networks): names and summaries come
    # from the registered objects themselves (STYLE.md rule 2), not from a second list.
    from benchmark.harness.config import PROFILE_DIR, load_profile
    from envs import TASKS
    from methods import METHODS

    def section(title: str, rows: list[tuple[str, str]]) -> None:
        print(f"{title}:")
        width = max((len(name) for name, _ in rows), default=0)
        for name, text in rows:
            print(f"  {name:<{width}}  {text}")

    tasks = [(name, TASKS.get(name)) for name in TASKS]
    section("tasks", [(name, f"{spec.summary}  [{spec.env_id}, {spec.episode_steps} steps]")
                      for name, spec in tasks])
    section("methods", [(name, METHODS.get(name).summary()) for name in METHODS])
    section("profiles", [(path.stem, load_profile(str(path)).description)
                         for path in sorted(PROFILE_DIR.glob("*.toml"))])
    return 0


def _progress_printer(mode: str):
    from benchmark.harness.sweep import PROGRESS_PREFIX

    def jsonl(state: str, step: int, total: int) -> None:
        msg = json.dumps({"state": state, "step": step, "total": total})
        print(PROGRESS_PREFIX + msg, flush=True)

    def text(state: str, step: int, total: int) -> None:
        print(f"{state}: {step}/{total} steps", file=sys.stderr, flush=True)

    return {"jsonl": jsonl, "text": text, "none": None}[mode]


def cmd_run(args: argparse.Namespace) -> int:
    from benchmark.cli.fm import cli_models
    from benchmark.harness.runner import RunSpec, execute, plan

    _die_with_parent()
    spec = RunSpec(args.profile, args.task, args.method, args.seed, tuple(args.set or ()),
                   tuple(sorted(cli_models(args).items())))
    planned = plan(spec, args.results, args.out)
    manifest = execute(planned, _progress_printer(args.progress), args.fm_mode)
    final = manifest.get("final", {})
    if args.progress != "jsonl":
        held = final.get("latency_aware_success")
        aware = "" if held is None else f", latency-aware {held:.3f}"
        print(f"{planned.run_dir}: {manifest.get('status')}, final success "
              f"{final.get('success_rate', float('nan')):.3f}{aware} at step {final.get('step')}")
    return 0


def cmd_sweep(args: argparse.Namespace) -> int:
    from benchmark.harness.progress import make_display
    from benchmark.harness.results import (
        final_success,
        load_manifests,
        load_results,
        markdown_table,
    )
    from benchmark.harness.sweep import (
        SweepInterrupted,
        interrupted_summary,
        log_tail,
        parse_names,
        parse_seeds,
        plan_sweep,
        run_local,
    )
    from envs import TASKS
    from methods import METHODS

    _check_executor_options(args)
    seeds = parse_seeds(args.seeds)
    tasks = parse_names(args.tasks, TASKS.names(), "task")
    methods = parse_names(args.methods, METHODS.names(), "method")
    from benchmark.cli.fm import cli_models

    runs = plan_sweep(tasks, methods, seeds, args.profile, tuple(args.set or ()), args.results,
                      tuple(sorted(cli_models(args).items())),
                      only_supported=args.methods.strip() == "all")
    try:
        if args.executor == "ray":
            from benchmark.harness.ray_sweep import RayOptions, run_ray

            options = RayOptions(args.ray_address, args.ray_cpus, args.ray_gpus,
                                 args.ray_retries, args.ray_sync_s, args.workers)
            states = run_ray(runs, lambda slots: make_display(slots, args.plain), args.fm_mode,
                             options)
        else:
            workers = args.workers or 1
            states = run_local(runs, workers, make_display(workers, args.plain), args.fm_mode)
    except SweepInterrupted as stop:
        import shlex

        again = shlex.join(["rsbench", *sys.argv[1:]]) if sys.argv[1:2] == ["sweep"] else \
            "the same rsbench sweep command"
        print(f"\ninterrupted: every worker stopped; {interrupted_summary(stop.states)}.\n"
              f"To resume, run the same command again: {again}", file=sys.stderr)
        return 130
    failed = [s for s in states if s.state == "failed"]
    dirs = [s.planned.run_dir for s in states]
    table = final_success(load_results(dirs), load_manifests(dirs))
    print("\nfinal success per task and method (eval/success_rate at the last evaluation):")
    print(markdown_table(table))
    if failed:
        print(f"\n{len(failed)} of {len(states)} runs failed:", file=sys.stderr)
        for s in failed:
            why = s.error or f"exit {s.returncode}"
            print(f"- {s.label} ({why}), {s.planned.run_dir}/run.log:", file=sys.stderr)
            print("    " + log_tail(s.planned.run_dir).replace("\n", "\n    "), file=sys.stderr)
        return 1
    return 0


def _check_executor_options(args: argparse.Namespace) -> None:
    if args.workers is not None and args.workers < 1:
        raise RsbenchError(f"--workers must be >= 1, got {args.workers}")
    ray_given = [f"--{name.replace('_', '-')}" for name in ("ray_address", "ray_cpus", "ray_gpus")
                 if getattr(args, name) is not None]
    if args.executor == "local" and ray_given:
        raise RsbenchError(f"{', '.join(ray_given)} needs --executor ray")
    if args.executor == "ray" and args.ray_address and args.workers is not None:
        raise RsbenchError("--workers sizes the local pool or a local Ray instance; on a cluster "
                           "(--ray-address) its resources decide how many runs run at once: "
                           "leave out --workers, or set --ray-cpus per run")
    for name in ("ray_cpus", "ray_gpus", "ray_sync_s"):
        if getattr(args, name) is not None and getattr(args, name) < 0:
            raise RsbenchError(f"--{name.replace('_', '-')} must be >= 0")
    if args.ray_retries < 0:
        raise RsbenchError(f"--ray-retries must be >= 0, got {args.ray_retries}")


def cmd_results(args: argparse.Namespace) -> int:
    from benchmark.harness.results import (
        final_success,
        load_manifests,
        load_results,
        markdown_table,
    )
    from benchmark.harness.runner import DEFAULT_RESULTS

    roots = args.roots or [DEFAULT_RESULTS]
    df = load_results(roots)
    if df.empty:
        raise RsbenchError(f"no finished runs under {', '.join(map(str, roots))}")
    if args.csv:
        df.to_csv(args.csv, index=False)
        print(f"wrote {len(df)} rows to {args.csv}")
    print(markdown_table(final_success(df, load_manifests(roots))))
    return 0


def cmd_figures(args: argparse.Namespace) -> int:
    scripts = sorted((REPO_ROOT / "paper").glob("fig_*.py")) + sorted(
        (REPO_ROOT / "paper").glob("table_*.py"))
    if not scripts:
        raise RsbenchError(f"no figure scripts under {REPO_ROOT / 'paper'}")
    failed = []
    for script in scripts:
        print(f"== {script.name}", flush=True)
        cmd = [sys.executable, str(script), "--results", str(args.results), "--out", str(args.out)]
        if subprocess.run(cmd).returncode != 0:
            failed.append(script.name)
    if failed:
        raise RunError(f"figure scripts failed: {', '.join(failed)}")
    return 0


def _add_run_options(p: argparse.ArgumentParser) -> None:
    from benchmark.cli.fm import add_fm_options

    add_fm_options(p)
    p.add_argument("--profile", default="quick",
                   help="profile name (smoke, quick, paper) or path to a .toml (default: quick)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="typed config override; SECTION is run, fm, method, or a method's name; "
                        "VALUE is a TOML literal (repeatable), e.g. --set run.total_steps=500")
    p.add_argument("--results", type=Path, default=None,
                   help="results root (default: $RSBENCH_RESULTS or results/runs); runs go to "
                        "ROOT/<profile>/<task>/<method>/seed<k>/")


def build_parser() -> argparse.ArgumentParser:
    """Returns the argument parser of the ``rsbench`` command."""
    parser = argparse.ArgumentParser(
        prog="rsbench", description="Reproducible benchmark of reward-synthesis methods.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("list", help="list the registered tasks, methods and profiles")
    p.set_defaults(func=cmd_list)

    p = sub.add_parser("run", help="train and evaluate one method on one task with one seed",
                       description="Train and evaluate one run; relaunching it resumes from its "
                                   "last checkpoint, and a finished run is skipped.")
    p.add_argument("--task", required=True, help="task name (see `rsbench list`)")
    p.add_argument("--method", required=True, help="method name (see `rsbench list`)")
    p.add_argument("--seed", type=int, default=0, help="run seed, >= 0 (default: 0)")
    _add_run_options(p)
    p.add_argument("--out", type=Path, default=None,
                   help="exact run folder to write (default: under --results)")
    p.add_argument("--progress", choices=("text", "jsonl", "none"), default="text",
                   help="progress on stderr as text, as JSON lines on stdout (used by sweeps), "
                        "or none (default: text)")
    p.set_defaults(func=cmd_run)

    p = sub.add_parser("sweep", help="run tasks x methods x seeds on a local pool or on Ray",
                       description="Run every (task, method, seed); finished runs are skipped "
                                   "and unfinished ones resume. Exits 1 if any run failed.")
    p.add_argument("--tasks", required=True, help="comma list of tasks, or 'all'")
    p.add_argument("--methods", default="all", help="comma list of methods, or 'all' (default)")
    p.add_argument("--seeds", default="0-4",
                   help="seeds: a range 0-4, a list 0,2,7, or both (default: 0-4)")
    p.add_argument("--workers", type=int, default=None,
                   help="runs at a time, one process each (default: 1); with --executor ray "
                        "and no --ray-address, the size of the local Ray instance (default: "
                        "every core)")
    p.add_argument("--plain", action="store_true",
                   help="print a line per state change instead of the live table")
    p.add_argument("--executor", choices=("local", "ray"), default="local",
                   help="local: a process pool on this machine; ray: one Ray task a run, run "
                        "folders written by this process (needs rsbench[ray]; default: local)")
    p.add_argument("--ray-address", default=None, metavar="HOST:PORT",
                   help="GCS address of a running Ray cluster (its head's HOST:6379, or 'auto'); "
                        "default: start a local Ray instance on 127.0.0.1")
    p.add_argument("--ray-cpus", type=float, default=None, metavar="N",
                   help="CPUs each run requests (default: its run.torch_threads)")
    p.add_argument("--ray-gpus", type=float, default=None, metavar="N",
                   help="GPUs each run requests, fractions allowed (default: 1 if its "
                        "run.device is cuda, else 0)")
    p.add_argument("--ray-retries", type=int, default=3, metavar="N",
                   help="resubmissions of a run whose worker or node is lost; each resumes from "
                        "the run's last synced checkpoint (default: 3)")
    p.add_argument("--ray-sync-s", type=float, default=60.0, metavar="SECONDS",
                   help="send a running run's folder (checkpoint included) back at most this "
                        "often, after an evaluation; 0: after every one (default: 60)")
    _add_run_options(p)
    p.set_defaults(func=cmd_sweep)

    from benchmark.cli.fm import add_parsers
    from benchmark.cli.reward import add_parsers as add_reward_parsers
    from benchmark.cli.tasks import add_parsers as add_task_parsers
    from benchmark.harness.latency import add_parsers as add_latency_parsers
    from benchmark.harness.reproduce import add_parsers as add_reproduce_parsers

    add_parsers(sub)
    add_reward_parsers(sub)
    add_task_parsers(sub)
    add_latency_parsers(sub)
    add_reproduce_parsers(sub)
    from benchmark.studies.speed import add_parsers as add_speed_parsers
    add_speed_parsers(sub)

    p = sub.add_parser("results", help="print final success of stored runs as Markdown")
    p.add_argument("roots", nargs="*", type=Path, help="run folders or roots holding them "
                                                       "(default: results/runs)")
    p.add_argument("--csv", type=Path, default=None, help="also write the tidy table to CSV")
    p.set_defaults(func=cmd_results)

    p = sub.add_parser("figures", help="regenerate the paper's figures from stored results")
    p.add_argument("--results", type=Path, default=REPO_ROOT / "results" / "runs",
                   help="results root to read (default: results/runs of this checkout)")
    p.add_argument("--out", type=Path, default=REPO_ROOT / "paper" / "figures",
                   help="folder for the figures (default: paper/figures)")
    p.set_defaults(func=cmd_figures)
    return parser


def main(argv: list[str] | None = None) -> int:
    """Entry point of the ``rsbench`` console script."""
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except RunError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 1
    except RsbenchError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # stdout closed early (`rsbench cache stats | head`): stop quietly
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except OSError as exc:  # a path the command was given (or derived) that cannot be used
        if exc.filename is None:
            raise
        print(f"error: {path_problem(exc)}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("\ninterrupted: what was written is kept (finished runs, the last checkpoint of "
              "each unfinished one); run the same command again to resume.", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
