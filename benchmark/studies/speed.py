"""Training throughput: environment steps per second, updates included, on one core.

``rsbench speed`` trains each method as a quick run would (the profile's resolved config:
networks, batch, update ratio) and times a fixed number of environment steps taken *after*
warm-up: the method's random-action episodes (``warmup_episodes``) and ``--warmup`` more
episodes of learning are played first and not timed, so the rate is that of a learner that
updates. Beside each method, on the same task and core:

- ``env-only``: the task's scripted demo policy stepping the same env, the ceiling;
- ``sb3``: stable-baselines3 SAC + HerReplayBuffer with the networks, batch, update ratio
  and relabelling of the suite's ``sac`` on that task (the ``compare`` extra).

A method whose policy model chooses every action (FM role ``policy``, e.g. ``cap``) learns
nothing, so its rate is that of acting: the offline stand-in answers every step through the
FM gateway. Every measurement runs in a fresh process pinned to one CPU with one torch
thread, one after the other; FM answers go to a temporary cache, so nothing is written to
the checkout's ``.rsbench`` or ``results``. The ratio of a row is its rate over the task's
env-only rate.

What imports NumPy or torch is imported in the function that uses it: a measuring process is
spawned fresh and imports this module before it pins itself to one core and one thread
(``_child``), and NumPy's BLAS starts its threads as it loads.
"""

from __future__ import annotations

import argparse
import importlib.util
import itertools
import json
import multiprocessing
import os
import pickle
import socket
import sys
import tempfile
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.floor.errors import ConfigError, FolderError, RsbenchError, RunError, path_problem
from benchmark.floor.runlog import RunLog
from benchmark.harness import provenance
from benchmark.harness.run_folder import atomic_write, check_folder_path

ENV_ONLY = "env-only"
"""The row of the scripted demo policy stepping the env (no learning)."""
SB3 = "sb3"
"""The row of stable-baselines3 SAC + HER at the suite ``sac``'s settings."""
ACTING_ROLE = "policy"
"""The FM role that answers actions: a method using it is timed acting (it learns nothing)."""
DEFAULT_TASKS = "maze,pick_place,kitchen"
DEFAULT_METHODS = "sac,hier,vgrs,raps,dac,cap"
DEFAULT_STEPS = 3_000
DEFAULT_OUT = Path(__file__).resolve().parents[2] / "results" / "local" / "speed"
"""Where the JSON goes by default (git ignores results/local/)."""
NOT_INSTALLED = "stable_baselines3 is not installed (pip install 'rsbench[compare]')"


@dataclass(frozen=True)
class Job:
    """One measurement: what steps the env, on which task, for how many timed steps."""

    task: str
    subject: str
    """ENV_ONLY, SB3 or a method name."""
    steps: int
    """Timed environment steps (at least; learners play whole episodes)."""
    warmup_episodes: int
    """Untimed episodes after the learner's own random-action warm-up."""
    config: Any = None
    """The ResolvedConfig of the method (of ``sac`` for SB3); None for ENV_ONLY."""
    seed: int = 0


@dataclass
class Row:
    """The outcome of one measurement (rate None when it did not run)."""

    task: str
    subject: str
    steps: int = 0
    seconds: float = 0.0
    warmup_steps: int = 0
    note: str = ""
    failed: bool = False
    ratio: float | None = None
    """Rate over the task's env-only rate."""

    @property
    def rate(self) -> float | None:
        return self.steps / self.seconds if self.steps and self.seconds > 0 else None


# ---- the measurements (run in the child process) -----------------------------------------


def _play(env: Any, choose: Any, reset: Any, seeds: Any, steps: int) -> int:
    """Steps ``env`` with ``choose(obs)`` until ``steps`` steps are taken, resetting (and
    calling ``reset()``) at each episode start; returns the steps taken."""
    taken, obs, done = 0, None, True
    while taken < steps:
        if done:
            obs, _ = env.reset(seed=next(seeds))
            reset()
        obs, _, terminated, truncated, _ = env.step(choose(obs))
        done = terminated or truncated
        taken += 1
    return taken


def _timed_play(task: Any, choose: Any, reset: Any, job: Job, seed_of: Any) -> dict[str, Any]:
    """Plays ``job.warmup_episodes`` episodes untimed, then times ``job.steps`` steps."""
    env = task.make_env()
    seeds = (seed_of(i) for i in itertools.count())
    try:
        warm = _play(env, choose, reset, seeds, job.warmup_episodes * task.episode_steps)
        start = time.perf_counter()
        taken = _play(env, choose, reset, seeds, job.steps)
        return {"steps": taken, "seconds": time.perf_counter() - start, "warmup_steps": warm}
    finally:
        env.close()


def _measure_method(task: Any, job: Job) -> dict[str, Any]:
    """Builds the method as the runner does (RunContext, RunLog, FM gateway) in a temporary
    folder, warms it up, then times ``learn`` (or acting, for a policy-model method)."""
    from benchmark.floor.context import RunContext
    from benchmark.floor.fm.gateway import FMGateway
    from benchmark.harness.config import is_learner
    from methods import get_method

    cfg = job.config
    method_cls = get_method(job.subject)
    with tempfile.TemporaryDirectory(prefix="rsbench-speed-") as tmp:
        folder = Path(tmp)
        log = RunLog(folder / "run")
        log.open(None)

        def gateway(on_call: Any) -> FMGateway:
            # An empty store and no cassettes: every answer is the stand-in's, made here.
            return FMGateway(cfg.fm, "auto", store=folder / "fm-cache",
                             cassettes=folder / "no-cassettes", on_call=on_call)

        ctx = RunContext(job.seed, folder / "run", log, cfg.run.device, fm_factory=gateway)
        try:
            method = method_cls(task, cfg.method, ctx)
            if ACTING_ROLE in method_cls.fm_roles:
                return _timed_play(task, method.act, method.reset_episode, job, ctx.episode_seed)
            own = cfg.method.agent.warmup_episodes if is_learner(cfg.method) else 0
            method.learn((own + job.warmup_episodes) * task.episode_steps)
            warm = ctx.env_steps
            start = time.perf_counter()
            method.learn(job.steps)
            return {"steps": ctx.env_steps - warm, "seconds": time.perf_counter() - start,
                    "warmup_steps": warm}
        finally:
            log.close()


def sb3_gradient_steps(agent: Any, episode_steps: int) -> float:
    """SB3's gradient steps after each episode for the suite's ``update_ratio`` per env step
    (both learners update after each episode; the tasks' episodes run to their time limit)."""
    return float(agent.update_ratio * episode_steps)


def sb3_refusal(agent: Any, episode_steps: int) -> str | None:
    """Returns why SB3 SAC + HER cannot be set as ``agent`` (AgentConfig fields) on a task of
    ``episode_steps``-step episodes, or None."""
    steps = sb3_gradient_steps(agent, episode_steps)
    if steps < 1 or steps != round(steps):
        return (f"update_ratio {agent.update_ratio} has no SB3 equal ({steps:g} gradient steps "
                f"per {episode_steps}-step episode; SB3 takes a whole number after each "
                "episode)")
    if not 0.0 <= agent.future_p < 1.0:
        return f"future_p {agent.future_p} has no SB3 equal (it relabels n/(n+1) of a batch)"
    return None


def sb3_sac_her(task: Any, agent: Any, seed: int, buffer_size: int, device: str = "cpu") -> Any:
    """Returns stable-baselines3 SAC + HerReplayBuffer on ``task``'s env, set as the suite's
    flat learner is by ``agent`` (its AgentConfig fields): networks, activation, lr, batch,
    gamma, Polyak rate, fixed temperature, HER "future" relabelling, random-action warm-up
    episodes, and gradient steps after each episode: ``update_ratio`` per step taken.
    The suite's observation normalisation and target clipping have no counterpart.

    Raises:
        ConfigError: a setting SB3 cannot take (``sb3_refusal``).
        ModuleNotFoundError: stable_baselines3 is not installed.
    """
    import torch
    from stable_baselines3 import SAC, HerReplayBuffer

    why_not = sb3_refusal(agent, task.episode_steps)
    if why_not is not None:
        raise ConfigError(why_not)
    # -1: one per step collected, which update ratio 1 has always used.
    gradient_steps = (-1 if agent.update_ratio == 1.0
                      else round(sb3_gradient_steps(agent, task.episode_steps)))
    # SB3's HER relabels n_sampled_goal/(n_sampled_goal+1) of a batch: 0.8 <-> 4 goals.
    goals = round(agent.future_p / (1.0 - agent.future_p))
    activation = {"relu": torch.nn.ReLU, "tanh": torch.nn.Tanh, "elu": torch.nn.ELU}
    return SAC("MultiInputPolicy", task.make_env(), replay_buffer_class=HerReplayBuffer,
               replay_buffer_kwargs={"n_sampled_goal": goals,
                                     "goal_selection_strategy": "future"},
               learning_rate=agent.lr, buffer_size=buffer_size,
               learning_starts=agent.warmup_episodes * task.episode_steps,
               batch_size=agent.batch_size, tau=agent.tau, gamma=agent.gamma,
               train_freq=(1, "episode"), gradient_steps=gradient_steps, ent_coef=agent.alpha,
               seed=seed, device=device,
               policy_kwargs={"net_arch": [agent.hidden] * agent.layers,
                              "activation_fn": activation[agent.activation]})


def _measure_sb3(task: Any, job: Job) -> dict[str, Any]:
    agent = job.config.method.agent
    warm = (agent.warmup_episodes + job.warmup_episodes) * task.episode_steps
    model = sb3_sac_her(task, agent, job.seed, warm + job.steps + 2 * task.episode_steps)
    model.learn(total_timesteps=warm)
    warm = model.num_timesteps
    start = time.perf_counter()
    model.learn(total_timesteps=job.steps, reset_num_timesteps=False)
    return {"steps": model.num_timesteps - warm, "seconds": time.perf_counter() - start,
            "warmup_steps": warm}


def measure(job: Job) -> dict[str, Any]:
    """Runs one measurement in this process; returns steps, seconds and warm-up steps."""
    from benchmark.harness.runner import seed_everything  # what a run does, exactly
    from envs import get_task

    task = get_task(job.task)
    seed_everything(job.seed, 1, "cpu")
    if job.subject == ENV_ONLY:
        return _timed_play(task, task.demo_policy, lambda: None, job, lambda i: i)
    if job.subject == SB3:
        return _measure_sb3(task, job)
    return _measure_method(task, job)


def _child(job: bytes, core: int, conn: Any) -> None:
    """The body of a measuring process: pin, limit threads, measure, send the result.

    The job comes pickled: unpickling its config imports torch and NumPy, which must see
    one CPU and one thread from the start (their thread pools are sized as they load).
    """
    for name in ("OMP_NUM_THREADS", "MKL_NUM_THREADS", "OPENBLAS_NUM_THREADS"):
        os.environ[name] = "1"
    try:
        os.sched_setaffinity(0, {core})
        from benchmark.harness.latency import pin_to_one_core

        pin_to_one_core()
        conn.send(measure(pickle.loads(job)))
    except KeyboardInterrupt:
        pass  # the parent, in the same process group, reports the interruption
    except ModuleNotFoundError as exc:
        conn.send({"missing": exc.name or str(exc)})
    except Exception as exc:  # reported as the row's note; the other rows go on
        conn.send({"error": f"{type(exc).__name__}: {exc}"})
    finally:
        conn.close()


def run_in_child(job: Job, core: int) -> dict[str, Any]:
    """Runs ``measure(job)`` in a fresh process pinned to ``core`` and returns its result."""
    mp = multiprocessing.get_context("spawn")  # fresh: no thread pools inherited
    recv, send = mp.Pipe(duplex=False)
    proc = mp.Process(target=_child, args=(pickle.dumps(job), core, send), daemon=True)
    proc.start()
    send.close()
    try:
        return recv.recv()
    except EOFError:
        proc.join()
        return {"error": f"the measuring process died (exit code {proc.exitcode})"}
    finally:
        recv.close()
        proc.join(10)
        if proc.is_alive():  # interrupted and not stopping: it is ours, and it goes
            proc.kill()
            proc.join()


# ---- the command ----------------------------------------------------------------------


def plan_jobs(tasks: list[str], methods: list[str], profile_name: str, steps: int,
              warmup: int, sb3: bool, overrides: tuple[str, ...] = ()) -> list[Job | Row]:
    """Returns, per task, the env-only job, one per method, then SB3's; a (task, method)
    pair the method does not run on, or SB3 where it is missing or cannot be set alike,
    becomes a Row saying why. ``overrides`` are ``--set`` strings, resolved as a run's."""
    from benchmark.floor.fm.config import FMConfig
    from benchmark.floor.fm.request import ROLES
    from benchmark.harness.config import load_profile, resolve
    from envs import get_task
    from methods import get_method

    profile = load_profile(profile_name)
    standins = {role: FMConfig().model_for(role) for role in ROLES}  # never a live model
    out: list[Job | Row] = []
    for task in tasks:
        out.append(Job(task, ENV_ONLY, steps, warmup))
        for name in [*methods, *([SB3] if sb3 else [])]:
            method = "sac" if name == SB3 else name
            why_not = get_method(method).supports(get_task(task))
            if why_not is not None:
                out.append(Row(task, name, note=f"not run: {why_not}"))
                continue
            config = resolve(profile, task, method, overrides, standins)
            why_not = (sb3_refusal(config.method.agent, get_task(task).episode_steps) if name == SB3
                       else None)
            if why_not is not None:
                out.append(Row(task, name, note=f"not run: {why_not}"))
            elif name == SB3 and importlib.util.find_spec("stable_baselines3") is None:
                out.append(Row(task, name, note=NOT_INSTALLED))
            else:
                out.append(Job(task, name, steps, warmup, config))
    return out


def _row(job: Job, result: dict[str, Any]) -> Row:
    row = Row(job.task, job.subject, int(result.get("steps", 0)),
              float(result.get("seconds", 0.0)), int(result.get("warmup_steps", 0)))
    if "missing" in result:
        row.note = NOT_INSTALLED if result["missing"].startswith("stable_baselines3") else \
            f"needs {result['missing']}, which is not installed"
        row.failed = job.subject != SB3
    elif "error" in result:
        row.note, row.failed = result["error"], True
    return row


def _line(row: Row) -> str:
    head = f"{row.task:<12} {row.subject:<9}"
    if row.rate is None:
        return f"{head} {row.note}"
    return (f"{head} {row.rate:8.1f} env steps/s  ({row.steps} steps in {row.seconds:.1f} s, "
            f"after {row.warmup_steps} warm-up steps)")


def sac_over_sb3(rows: list[Row]) -> dict[str, float]:
    """Returns task -> suite sac rate / SB3 rate, where both were measured."""
    rates = {(r.task, r.subject): r.rate for r in rows}
    out = {}
    for task in dict.fromkeys(r.task for r in rows):
        ours, theirs = rates.get((task, "sac")), rates.get((task, SB3))
        if ours and theirs:
            out[task] = ours / theirs
    return out


def table(rows: list[Row]) -> str:
    """Returns the rates and ratios as an aligned text table."""
    lines = [f"{'task':<12} {'measured':<9} {'env steps/s':>11} {'/ env-only':>10}  note",
             f"{'-' * 12} {'-' * 9} {'-' * 11} {'-' * 10}  ----"]
    for r in rows:
        rate = f"{r.rate:11.1f}" if r.rate is not None else f"{'-':>11}"
        ratio = f"{r.ratio:10.3f}" if r.ratio is not None else f"{'-':>10}"
        lines.append(f"{r.task:<12} {r.subject:<9} {rate} {ratio}  {r.note}".rstrip())
    versus = sac_over_sb3(rows)
    if versus:
        lines.append("suite sac / SB3 SAC+HER: "
                     + ", ".join(f"{task} {x:.2f}x" for task, x in versus.items()))
    return "\n".join(lines)


def _with_ratios(rows: list[Row]) -> None:
    env = {r.task: r.rate for r in rows if r.subject == ENV_ONLY}
    for r in rows:
        base = env.get(r.task)
        r.ratio = r.rate / base if r.rate is not None and base else None


def _write_json(path: Path, args: argparse.Namespace, rows: list[Row], core: int,
                started: str, load: dict[str, float]) -> None:
    data = {
        "started": started, "load_average_1min": load,
        "profile": args.profile, "overrides": list(args.set or ()),
        "tasks": list(dict.fromkeys(r.task for r in rows)),
        "steps": args.steps, "warmup_episodes": args.warmup,
        "core": core, "torch_threads": 1,
        "rows": [{"task": r.task, "measured": r.subject, "steps": r.steps,
                  "seconds": r.seconds, "warmup_steps": r.warmup_steps,
                  "steps_per_s": r.rate, "ratio_to_env_only": r.ratio, "note": r.note,
                  "failed": r.failed} for r in rows],
        "sac_over_sb3": sac_over_sb3(rows),
        "machine": provenance.machine(), "versions": provenance.package_versions(),
        "git": provenance.git_commit(),
    }
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        atomic_write(path, (json.dumps(data, indent=2) + "\n").encode())
    except OSError as exc:
        raise path_problem(exc, "the --out file") from None


def _check(args: argparse.Namespace) -> int:
    """Checks the numeric options; returns the core to pin to."""
    if args.steps < 1:
        raise RsbenchError(f"--steps must be >= 1, got {args.steps}")
    if args.warmup < 0:
        raise RsbenchError(f"--warmup must be >= 0, got {args.warmup}")
    allowed = sorted(os.sched_getaffinity(0))
    core = min(allowed) if args.core is None else args.core
    if core not in allowed:
        raise RsbenchError(f"--core {core} is not a CPU this process may run on "
                           f"(allowed: {', '.join(map(str, allowed))})")
    return core


def _check_out(out: Path) -> None:
    """Refuses an --out that could not be written, before minutes of measuring."""
    if out.is_dir():
        raise FolderError(f"cannot write --out {out}: it is a folder; give a .json file path")
    check_folder_path(out.parent, "the folder of --out")
    existing = next(p for p in (out.parent, *out.parent.parents) if p.exists())
    if not os.access(existing, os.W_OK):
        raise FolderError(f"cannot write --out {out}: {existing} is not writable by this user; "
                          "choose a location this user can write")


def cmd_speed(args: argparse.Namespace) -> int:
    from benchmark.harness.sweep import parse_names
    from envs import TASKS
    from methods import METHODS

    core = _check(args)
    tasks = parse_names(args.tasks, TASKS.names(), "task")
    methods = parse_names(args.methods, METHODS.names(), "method")
    out = args.out or DEFAULT_OUT / f"{socket.gethostname()}-{time.strftime('%Y%m%d-%H%M%S')}.json"
    _check_out(out)
    overrides = tuple(args.set or ())
    plan = plan_jobs(tasks, methods, args.profile, args.steps, args.warmup, not args.no_sb3,
                     overrides)
    started, load_start = time.strftime("%Y-%m-%dT%H:%M:%S%z"), os.getloadavg()[0]
    jobs = sum(isinstance(j, Job) for j in plan)
    print(f"{jobs} measurements of {args.steps} steps each "
          f"after warm-up, one after the other on CPU {core}, 1 torch thread "
          f"(profile {args.profile}{''.join(f', --set {o}' for o in overrides)})", flush=True)
    rows: list[Row] = []
    try:
        for job in plan:
            row = job if isinstance(job, Row) else _row(job, run_in_child(job, core))
            rows.append(row)
            print(_line(row), flush=True)
    except KeyboardInterrupt:
        measured = sum(r.rate is not None or r.failed for r in rows)
        print(f"\ninterrupted after {measured} of {jobs} measurements; nothing written",
              file=sys.stderr)
        return 130
    _with_ratios(rows)
    print()
    print(table(rows))
    load = {"start": load_start, "end": os.getloadavg()[0]}
    # Other processes on the machine take turns on the pinned core too: say how busy it was.
    print(f"\nload average {load['start']:.2f} at the start, {load['end']:.2f} at the end, "
          f"on {os.cpu_count()} CPUs")
    _write_json(out, args, rows, core, started, load)
    print(f"wrote {out}")
    failed = [r for r in rows if r.failed]
    if failed:
        raise RunError(f"{len(failed)} measurement(s) failed: "
                       + "; ".join(f"{r.task} {r.subject}: {r.note}" for r in failed))
    return 0


def add_parsers(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "speed", help="env steps/s of each method family, updates included, on one core",
        description=__doc__.split("\n\n")[0] + f" With the defaults ({DEFAULT_STEPS} timed "
        "steps, 3 tasks, 6 methods, env-only and SB3) it takes about 15 minutes on one idle "
        "core; the time grows with --steps.")
    p.add_argument("--tasks", default=DEFAULT_TASKS,
                   help=f"comma list of tasks, or 'all' (default: {DEFAULT_TASKS})")
    p.add_argument("--methods", default=DEFAULT_METHODS,
                   help=f"comma list of methods, or 'all' (default: {DEFAULT_METHODS})")
    p.add_argument("--steps", type=int, default=DEFAULT_STEPS,
                   help=f"timed env steps per measurement (default: {DEFAULT_STEPS})")
    p.add_argument("--warmup", type=int, default=1, metavar="EPISODES",
                   help="untimed episodes before the timed steps, played after a learner's "
                        "random-action warm-up episodes (SB3's included; default: 1)")
    p.add_argument("--core", type=int, default=None,
                   help="CPU to pin every measurement to (default: the lowest allowed)")
    p.add_argument("--profile", default="quick",
                   help="profile whose resolved configs are timed (default: quick)")
    p.add_argument("--set", action="append", metavar="SECTION.KEY=VALUE",
                   help="a config override, as for rsbench run (repeatable); a method's name "
                        "as the section sets it for that method only, e.g. "
                        "hier.two_level.high_update_ratio=0.1")
    p.add_argument("--no-sb3", action="store_true",
                   help="leave out the stable-baselines3 rows")
    p.add_argument("--out", type=Path, default=None,
                   help="JSON file to write (default: results/local/speed/<host>-<time>.json, "
                        "which git ignores)")
    p.set_defaults(func=cmd_speed)
