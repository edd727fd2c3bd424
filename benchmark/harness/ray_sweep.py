"""Sweeps on Ray (DESIGN.md section 6): one Ray task a run, its run folder returned to the driver.

Workers need no shared filesystem. The driver sends each task the run folder as it stands (a
resumed run's checkpoint included); the task unpacks it into a temporary folder on its worker
and runs there the same child ``rsbench run`` process the local pool runs, so a run executes
exactly as it does locally. The task is a Ray generator: it streams back the files that
changed since its last sync, after an evaluation at most every ``sync_s`` seconds and once
at the end. Only the driver writes run folders: logs first, then the checkpoint, the manifest
last, each atomically, so a folder is always one that a local resume accepts.

Worker or node death: Ray's own retry (``max_retries``) would rerun a task from the folder it
was first sent, so tasks run with ``max_retries=0`` and the driver resubmits a lost run with
its folder as last synced: the run resumes from that checkpoint. Runs are deterministic and
resume exactly (runner.py), so a retried run writes the files an unbroken one writes, and as
one task at a time holds a run (the driver keeps its folder lock), each run appears once.
Finished runs are skipped before anything is submitted, as by the local pool. What a task
does on its worker, and how folders travel, is benchmark/harness/ray_worker.py.
"""

from __future__ import annotations

import logging
import math
import os
import signal
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.floor.errors import RsbenchError, RunError
from benchmark.harness.ray_worker import RunTask, read_folder, run_task, write_folder
from benchmark.harness.run_folder import RUN_LOG, FolderLock
from benchmark.harness.runner import PlannedRun
from benchmark.harness.sweep import RunState, SweepInterrupted, initial_states

LOOPBACK_HOSTS = ("localhost", "::1")


@dataclass(frozen=True)
class RayOptions:
    """How a sweep runs on Ray (the ``--ray-*`` options of ``rsbench sweep``)."""

    address: str | None = None
    """GCS address HOST:PORT of a running cluster (or "auto"); None starts a local instance."""
    cpus: float | None = None
    """CPUs each run requests; None: its ``run.torch_threads``."""
    gpus: float | None = None
    """GPUs each run requests; None: 1 when its ``run.device`` is CUDA, else 0."""
    retries: int = 3
    """Resubmissions of a run whose worker or node was lost (each resumes from its last sync)."""
    sync_s: float = 60.0
    """Least seconds between two mid-run syncs of a run folder to the driver; 0: after every
    evaluation. A lost run resumes from its last sync; each sync sends its checkpoint."""
    workers: int | None = None
    """Runs at a time on a local instance (its CPUs: workers x CPUs a run); None: every core."""


def _note(run_dir: Path, text: str) -> None:
    """Adds a line to the run's run.log (where a failed run's report looks) and to stderr."""
    print(f"ray: {text}", file=sys.stderr, flush=True)
    with open(run_dir / RUN_LOG, "a", encoding="utf-8") as log:
        log.write(f"[ray executor] {text}\n")


def task_env() -> dict[str, str]:
    """Returns the variables a run needs from the driver, the FM cache made absolute.

    A folder cache is resolved against the driver's directory (so a local Ray instance shares
    the local pool's cache); on a cluster give ``RSBENCH_FM_CACHE=redis://...`` instead.
    """
    from benchmark.floor.fm import store
    from benchmark.floor.fm.redis_store import is_store_url

    env = {k: v for k, v in os.environ.items()
           if k.startswith("RSBENCH_") and k not in ("RSBENCH_PARENT_PID", "RSBENCH_RESULTS")}
    if "MUJOCO_GL" in os.environ:
        env["MUJOCO_GL"] = os.environ["MUJOCO_GL"]
    cache = env.get(store.CACHE_ENV)
    if not is_store_url(cache):
        env[store.CACHE_ENV] = str(Path(cache or store.DEFAULT_CACHE).resolve())
    if "RSBENCH_CASSETTES" in env:
        env["RSBENCH_CASSETTES"] = str(Path(env["RSBENCH_CASSETTES"]).resolve())
    return env


def _is_loopback(address: str) -> bool:
    """Returns whether HOST:PORT (or [V6]:PORT, or a bare host) names this machine's loopback."""
    if address.startswith("["):
        host = address[1:].split("]", 1)[0]
    else:
        host = address.rsplit(":", 1)[0] if address.count(":") == 1 else address
    return host in LOOPBACK_HOSTS or host.startswith("127.")


def connect(options: RayOptions, cpus_per_run: float) -> Any:
    """Starts a local Ray instance or joins a cluster; returns the ``ray`` module.

    Set before ray is imported (ray_constants reads them then): usage statistics stay off,
    and a local instance or a loopback address keeps to 127.0.0.1 (otherwise Ray swaps
    loopback addresses for the machine's outward one,
    ray._private.services.resolve_ip_for_localhost). ``ray`` is imported here only, so the
    package runs without it.
    """
    os.environ.setdefault("RAY_USAGE_STATS_ENABLED", "0")
    on_this_machine = options.address is None or _is_loopback(options.address)
    if on_this_machine:
        os.environ.setdefault("RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER", "0")
    if options.address is None or (on_this_machine and _has_auth_token()):
        # A local instance gets token auth (Ray's default, said explicitly to spare its
        # warning). `ray start` on this machine enables it too, but a driver given an explicit
        # address never looks for the token, so that a token never leaves for an address the
        # user typed; for a loopback address it stays on this machine. For a remote cluster
        # the user sets RAY_AUTH_MODE=token and its token (docs/scaling.md).
        os.environ.setdefault("RAY_AUTH_MODE", "token")
    try:
        import ray
    except ImportError:
        raise RsbenchError("--executor ray needs Ray: pip install 'rsbench[ray]' "
                           "(or `make setup-ray`)") from None
    quiet: dict[str, Any] = {"log_to_driver": False, "logging_level": logging.WARNING}
    try:
        if options.address is None:
            cpus = math.ceil(options.workers * cpus_per_run) if options.workers else None
            # "local": a new instance even where `ray start` left one running here.
            ray.init(address="local", num_cpus=cpus, include_dashboard=False, **quiet)
        else:
            ray.init(address=options.address, **quiet)
    except (ConnectionError, RuntimeError, ValueError) as exc:
        if options.address is None:
            raise RsbenchError(f"cannot start a local Ray instance: {exc}") from None
        raise RsbenchError(
            f"cannot connect to the Ray cluster at {options.address}: {exc}. Start one with "
            "`ray start --head` (its address is HEAD_IP:6379), or leave out --ray-address to "
            "start a local instance") from None
    return ray


def _has_auth_token() -> bool:
    path = os.environ.get("RAY_AUTH_TOKEN_PATH") or Path.home() / ".ray" / "auth_token"
    return bool(os.environ.get("RAY_AUTH_TOKEN")) or Path(path).is_file()


@dataclass
class _Flight:
    """A run submitted to Ray: its state, its folder lock, its generator and its tries."""

    state: RunState
    lock: FolderLock
    gen: Any = None
    tries: int = 0
    synced_step: int | None = None
    done: bool = False


def _resources(planned: PlannedRun, options: RayOptions) -> tuple[float, float]:
    run_cfg = planned.config.run
    cpus = options.cpus if options.cpus is not None else float(run_cfg.torch_threads)
    gpus = options.gpus if options.gpus is not None else (
        1.0 if run_cfg.device.startswith("cuda") else 0.0)
    return cpus, gpus


class RayDriver:
    """Submits the runs, follows their streams, writes their folders, retries lost ones."""

    def __init__(self, ray: Any, fm_mode: str | None, options: RayOptions) -> None:
        self.ray, self.fm_mode, self.options = ray, fm_mode, options
        self.remote = ray.remote(run_task)
        self.env = task_env()
        self.flights: dict[Any, _Flight] = {}

    def slots(self, runs: list[PlannedRun]) -> int:
        """Returns how many runs fit on the cluster at once (its CPUs over a run's request)."""
        cpus = self.ray.cluster_resources().get("CPU", 1.0)
        per_run = min((_resources(r, self.options)[0] for r in runs), default=1.0)
        return max(1, int(cpus // max(per_run, 1e-9)))

    def submit(self, flight: _Flight) -> None:
        """Sends the run with its folder as it stands now."""
        planned = flight.state.planned
        cpus, gpus = _resources(planned, self.options)
        task = RunTask(planned, planned.profile.path.read_text(encoding="utf-8"),
                       read_folder(planned.run_dir), self.fm_mode, self.env, self.options.sync_s)
        flight.gen = self.remote.options(num_cpus=cpus, num_gpus=gpus, max_retries=0,
                                         name=f"rsbench {flight.state.label}").remote(task)
        flight.tries += 1
        self.flights[flight.gen] = flight

    def poll(self, timeout_s: float = 0.2) -> None:
        """Handles every message that arrives within ``timeout_s``."""
        if not self.flights:
            return
        ready, _ = self.ray.wait(list(self.flights), num_returns=len(self.flights),
                                 timeout=timeout_s)
        for gen in ready:
            flight = self.flights[gen]
            while not flight.done and gen in self.flights:
                self._next(flight)
                if not self.ray.wait([gen], timeout=0)[0]:
                    break

    def _next(self, flight: _Flight) -> None:
        ray = self.ray
        try:
            msg = ray.get(next(flight.gen))
        except StopIteration:
            self._lost(flight, "its task ended without reporting an exit")
        except ray.exceptions.RayTaskError as exc:  # the task's own code raised: not retried
            self._finish(flight, None, f"task error: {str(exc).strip().splitlines()[-1]}")
        except ray.exceptions.RayError as exc:  # worker, node or object lost: retried
            self._lost(flight, f"{type(exc).__name__}: {str(exc).strip().splitlines()[0]}")
        else:
            try:
                self._handle(flight, msg)
            except RunError as exc:
                self.ray.cancel(flight.gen, force=True)
                self._finish(flight, None, str(exc))

    def _handle(self, flight: _Flight, msg: dict[str, Any]) -> None:
        state = flight.state
        if msg.get("files"):
            write_folder(state.planned.run_dir, msg["files"], state.planned)
            flight.synced_step = msg.get("step", flight.synced_step)
        if msg["kind"] == "started":
            state.started_now()
        elif msg["kind"] == "progress":
            state.report(msg["state"], msg["step"], msg["total"])
        elif msg["kind"] == "exit":
            code = msg["returncode"]
            self._finish(flight, code, None if code == 0 else f"exit {code}")

    def _lost(self, flight: _Flight, why: str) -> None:
        state = flight.state
        del self.flights[flight.gen]
        if flight.tries > self.options.retries:
            self._finish(flight, None, f"worker lost {flight.tries} times, last: {why}")
            return
        where = (f"its checkpoint at step {flight.synced_step}" if flight.synced_step is not None
                 else "its folder as it was sent")
        _note(state.planned.run_dir, f"{state.label}: worker lost ({why}); resubmitted from "
                                     f"{where}, try {flight.tries + 1} of "
                                     f"{self.options.retries + 1}")
        state.state, state.first_step = "pending", None
        self.submit(flight)

    def _finish(self, flight: _Flight, returncode: int | None, error: str | None) -> None:
        state = flight.state
        state.returncode = returncode
        if error is None:
            state.state = "skipped" if state.state == "skipped" else "finished"
            state.step = state.total
        else:
            state.state, state.error = "failed", error
            if returncode is None:
                _note(state.planned.run_dir, f"{state.label} failed: {error}")
        flight.done = True
        self.flights.pop(flight.gen, None)
        flight.lock.__exit__(None, None, None)

    def cancel_all(self) -> list[RunState]:
        """Stops every run still in flight (the sweep was interrupted) and frees its folder.

        Returns their states. A cancelled task's worker is killed, and its child run with it
        (cli._die_with_parent); the run folder keeps what was last synced.
        """
        stopped = []
        for flight in list(self.flights.values()):
            self.ray.cancel(flight.gen, force=True)
            flight.done = True
            flight.lock.__exit__(None, None, None)
            stopped.append(flight.state)
        self.flights.clear()
        return stopped


def run_ray(runs: list[PlannedRun], make_display: Callable[[int], Any], fm_mode: str | None,
            options: RayOptions) -> list[RunState]:
    """Runs the planned runs as Ray tasks; returns their final states (as ``run_local``).

    Raises:
        SweepInterrupted: on Ctrl-C, once every task in flight is cancelled.
    """
    states = initial_states(runs)
    pending = [s for s in states if s.state == "pending"]
    if not pending:  # nothing to run: no cluster needed
        display = make_display(1)
        display.start(states)
        display.stop(states)
        return states
    cpus_per_run = max(_resources(s.planned, options)[0] for s in pending)
    ray = connect(options, cpus_per_run)
    # SIGTERM becomes SystemExit, so the cleanup below runs: in-flight tasks are cancelled
    # and a local instance stops with the sweep (the local pool's children die with it too).
    previous = signal.signal(signal.SIGTERM, _exit_on_sigterm)
    try:
        _check_fits(ray, pending, options)
        driver = RayDriver(ray, fm_mode, options)
        _warn_unshared_cache(driver.env, pending, options)
        display = make_display(driver.slots([s.planned for s in pending]))
        _drive(driver, states, pending, display)
    except KeyboardInterrupt:  # before the first submission: nothing to stop
        raise SweepInterrupted(states) from None
    finally:
        signal.signal(signal.SIGTERM, previous)
        ray.shutdown()
    return states


def _exit_on_sigterm(signum: int, frame: object) -> None:
    raise SystemExit(128 + signum)


def _drive(driver: RayDriver, states: list[RunState], pending: list[RunState], display) -> None:
    # At most two runs a slot in flight: Ray keeps the slots busy, while the driver holds
    # fewer folder locks and the object store fewer resume folders.
    window = 2 * driver.slots([s.planned for s in pending])
    interrupted = False
    try:
        display.start(states)
        while pending or driver.flights:
            while pending and len(driver.flights) < window:
                state = pending.pop(0)
                lock = FolderLock(state.planned.run_dir)
                try:
                    state.planned.run_dir.mkdir(parents=True, exist_ok=True)
                    lock.__enter__()
                except RunError as exc:
                    state.state, state.error = "failed", str(exc)
                    continue
                driver.submit(_Flight(state, lock))
            driver.poll()
            display.update(states)
    except KeyboardInterrupt:
        interrupted = True
    finally:
        for state in driver.cancel_all():
            # "pending": submitted but not started on a worker yet.
            state.state = "interrupted" if state.state == "running" else state.state
        display.stop(states)
    if interrupted:
        raise SweepInterrupted(states)


def _check_fits(ray: Any, runs: list[RunState], options: RayOptions) -> None:
    """Raises when a run asks more than any live node has (Ray would queue it forever)."""
    nodes = [n.get("Resources", {}) for n in ray.nodes() if n.get("Alive")]
    for kind, index in (("CPU", 0), ("GPU", 1)):
        need = max(_resources(s.planned, options)[index] for s in runs)
        have = max((n.get(kind, 0.0) for n in nodes), default=0.0)
        if need > have:
            raise RsbenchError(
                f"each run asks for {need:g} {kind}s but the largest node of the Ray cluster "
                f"has {have:g}; lower --ray-{kind.lower()}s (or run.device / run.torch_threads)"
                ", or add a node that large")


def _warn_unshared_cache(env: dict[str, str], runs: list[RunState], options: RayOptions) -> None:
    from benchmark.floor.fm.redis_store import is_store_url

    uses_fm = any(s.planned.config.fm_roles for s in runs)
    if options.address and uses_fm and not is_store_url(env.get("RSBENCH_FM_CACHE")):
        print(f"note: the FM cache is the folder {env.get('RSBENCH_FM_CACHE')} on each worker; "
              "set RSBENCH_FM_CACHE=redis://HOST:PORT/DB so workers share answers",
              file=sys.stderr)
