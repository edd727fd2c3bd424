"""The arguments of every ``rsbench`` subcommand, and nothing else.

Building the parser imports no command: names of tasks, methods and prompt stages are
checked by the commands themselves (with "did you mean" errors), so that ``rsbench --help``
and every ``--help`` start without torch. ``benchmark.cli.main.COMMANDS`` says which
function runs each subcommand.
"""

from __future__ import annotations

import argparse
import os
from pathlib import Path

from benchmark.cli.report import add_parser as add_report
from benchmark.cli.tensorboard import add_parser as add_tensorboard
from benchmark.floor.fm.config import MODES, PAPER_MODELS, FMConfig
from benchmark.floor.fm.request import ROLES
from benchmark.studies.speed import add_parsers as add_speed_parsers

REPO_ROOT = Path(__file__).resolve().parents[2]

POLICIES = ("demo", "random")
"""Who plays the episode ``rsbench render --frames`` draws: the task's scripted demonstration
or uniform random actions seeded by the episode's seed."""

Subparsers = argparse._SubParsersAction
"""What ``ArgumentParser.add_subparsers`` returns."""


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
    """Returns the role -> model choices given with ``add_fm_options``'s options."""
    chosen = dict(PAPER_MODELS) if getattr(args, "paper_models", False) else {}
    for role in ROLES:
        if getattr(args, f"{role}_model", None):
            chosen[role] = getattr(args, f"{role}_model")
    return chosen


def _add_run_options(p: argparse.ArgumentParser) -> None:
    add_fm_options(p)
    p.add_argument("--profile", default="quick",
                   help="profile name (smoke, quick, paper) or path to a .toml (default: quick)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="typed config override; SECTION is run, fm, method, or a method's name; "
                        "VALUE is a TOML literal (repeatable), e.g. --set run.total_steps=500")
    p.add_argument("--results", type=Path, default=None,
                   help="results root (default: $RSBENCH_RESULTS or results/runs); runs go to "
                        "ROOT/<profile>/<task>/<method>/seed<k>/")


def add_list(sub: Subparsers) -> None:
    p = sub.add_parser("list", help="list the registered tasks, methods and profiles")
    p.add_argument("--config", default=None, metavar="METHOD",
                   help="instead, print the fully resolved config of METHOD, part by part, "
                        "each field with its value and docstring")
    p.add_argument("--profile", default=None,
                   help="with --config: the profile it is resolved under (default: quick)")
    p.add_argument("--task", default=None,
                   help="with --config: the task it is resolved for (default: maze)")


def add_run(sub: Subparsers) -> None:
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


def add_sweep(sub: Subparsers) -> None:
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


def add_fm(sub: Subparsers) -> None:
    fm = sub.add_parser("fm", help="talk to the foundation-model gateway")
    fm_sub = fm.add_subparsers(dest="fm_command", required=True, metavar="COMMAND")
    ask = fm_sub.add_parser("ask", help="render one stage's prompt, ask its model, print both")
    ask.add_argument("--task", required=True, help="task whose prompts are used")
    ask.add_argument("--stage", required=True,
                     help="prompt stage, declared by the method that asks it (an unknown name "
                          "lists them all)")
    ask.add_argument("--program", default=None,
                     help="file with the current program, for a stage whose prompt shows one "
                          "(default: the coder's answer to the stage that writes version 1)")
    ask.add_argument("--diagnosis", default=None,
                     help="the critic's diagnosis, for a stage that answers one (default: the "
                          "critic's answer)")
    ask.add_argument("--version", type=int, default=1, help="current program version")
    ask.add_argument("--frames", type=int, default=4, help="frames of the sample failed episode")
    ask.add_argument("--images", nargs="+", default=None, metavar="PNG",
                     help="these PNG frames (in time order) instead of a sample failed "
                          "episode's, for a stage shown frames or answering a critic's "
                          "diagnosis of them (rsbench render writes such frames)")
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


def add_cache(sub: Subparsers) -> None:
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


def add_reward(sub: Subparsers) -> None:
    reward = sub.add_parser("reward", help="check reward programs and show a run's versions")
    rsub = reward.add_subparsers(dest="reward_command", required=True, metavar="COMMAND")
    p = rsub.add_parser("check", help="compile and probe one reward program file",
                        description="Exit 0 if the program is accepted; otherwise print the "
                                    "refusal's category and message and exit 1.")
    p.add_argument("--task", required=True, help="task whose reward signature and API apply")
    p.add_argument("file", help="a .py program or a saved model answer")
    p = rsub.add_parser("show", help="list a run's reward versions with their diffs")
    p.add_argument("run_dir", help="run folder (holding reward_versions/)")


def add_tasks(sub: Subparsers) -> None:
    """Adds ``demo`` and ``render``."""
    p = sub.add_parser("demo", help="run a task's scripted demonstration and print its "
                                    "success rate")
    p.add_argument("--task", required=True, help="task name (see `rsbench list`)")
    p.add_argument("--episodes", type=int, default=50,
                   help="evaluation episodes, played on the task's fixed eval seeds "
                        "(default: 50)")

    p = sub.add_parser("render", help="write a PNG of a task's initial scene, or N evenly "
                                      "spaced frames of one episode (--frames)")
    p.add_argument("--task", required=True, help="task name (see `rsbench list`)")
    p.add_argument("--seed", type=int, default=0, help="env seed of the reset (default: 0)")
    p.add_argument("--out", required=True, metavar="FILE.png|DIR",
                   help="output PNG file; with --frames, the folder for frame_00.png ...")
    p.add_argument("--frames", type=int, default=None, metavar="N",
                   help="play one episode and write N evenly spaced frames of it, first and "
                        "last state included")
    p.add_argument("--policy", choices=POLICIES, default=None,
                   help="who plays the episode for --frames: the task's scripted "
                        "demonstration or uniform random actions (default: demo)")
    p.add_argument("--size", type=int, default=256,
                   help="frame width and height in pixels (default: 256)")
    p.add_argument("--repeat", type=int, default=1,
                   help="render the frame this many times and print the median render time "
                        "(the first render, which sets up the GL context, is not timed)")


def add_latency(sub: Subparsers) -> None:
    p = sub.add_parser("latency", help="time deployed policies at batch 1 on one core",
                       description="Deployment latency: how fast a trained policy controls, "
                                   "measured here, not quoted.")
    p.add_argument("--run", nargs="+", required=True, metavar="DIR",
                   help="run folders, or folders to search for runs with a checkpoint "
                        "(or a model in the loop)")
    p.add_argument("--calls", type=int, default=20_000, help="timed calls per form")
    p.add_argument("--episodes", type=int, default=5,
                   help="evaluation episodes whose observations are timed")


def add_reproduce(sub: Subparsers) -> None:
    p = sub.add_parser("reproduce", help="re-run a task's stored runs from the cassettes and "
                                         "compare them (training, evaluations, reward "
                                         "programs, FM requests)",
                       description="`rsbench reproduce`: re-run stored runs from the committed "
                                   "cassettes and compare.")
    p.add_argument("--task", required=True, help="task whose stored runs are re-run")
    p.add_argument("--results", type=Path, default=Path("results/runs"),
                   help="results root holding the stored runs (default: results/runs)")
    p.add_argument("--methods", default=None,
                   help="comma list: only these methods' runs (default: all of the task's)")
    p.add_argument("--seeds", default=None,
                   help="only these seeds, as a range 0-2 or a list 0,2 (default: all)")
    p.add_argument("--profile", default=None,
                   help="only runs of this profile (default: every profile's)")
    p.add_argument("--workers", type=int, default=2, help="runs at a time (default: 2)")
    p.add_argument("--work", default=None,
                   help="folder for the replays, kept (default: a new temporary folder, removed "
                        "at the end unless a run differs or --keep is given)")
    p.add_argument("--keep", action="store_true",
                   help="keep the temporary folder of the replays and print its path")
    p.add_argument("--cassettes", type=Path, default=None,
                   help="cassette folder (default: results/cassettes)")


def add_results(sub: Subparsers) -> None:
    """Adds ``results`` and ``figures``."""
    p = sub.add_parser("results", help="print final success of stored runs as Markdown")
    p.add_argument("roots", nargs="*", type=Path, help="run folders or roots holding them "
                                                       "(default: results/runs)")
    p.add_argument("--csv", type=Path, default=None, help="also write the tidy table to CSV")

    p = sub.add_parser("figures", help="regenerate the paper's figures from stored results")
    p.add_argument("--results", type=Path, default=None,
                   help="results root every script reads (default: each script's own in this "
                        "checkout: results/runs, and results/studies/compare_sb3 for fig_sb3)")
    p.add_argument("--out", type=Path, default=REPO_ROOT / "paper" / "figures",
                   help="folder for the figures (default: paper/figures)")
    p.add_argument("--jobs", type=int, default=len(os.sched_getaffinity(0)),
                   help="scripts drawing at once (default: the cores this process may use)")


def build_parser() -> argparse.ArgumentParser:
    """Returns the argument parser of the ``rsbench`` command."""
    parser = argparse.ArgumentParser(
        prog="rsbench", description="Reproducible benchmark of reward-synthesis methods.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")
    # In the order `rsbench --help` lists them.
    for add in (add_list, add_run, add_sweep, add_fm, add_cache, add_reward, add_tasks,
                add_latency, add_reproduce, add_speed_parsers, add_results, add_report,
                add_tensorboard):
        add(sub)
    return parser
