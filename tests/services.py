"""Real services on 127.0.0.1 for the tests: a redis-server and a Ray head, started and stopped
by the tests themselves (each stopped through the one process the test started)."""

from __future__ import annotations

import os
import secrets
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path


def require(available: bool, what: str) -> None:
    """Skips the calling test module when ``what`` is missing, except in CI (``CI=true``),
    where .ci/run installs it and a skip would hide a missing install step."""
    import pytest

    if available:
        return
    if os.environ.get("CI"):
        pytest.fail(f"{what} is missing in CI; .ci/run should have installed it",
                    pytrace=False)
    pytest.skip(f"{what} is missing", allow_module_level=True)


def free_port() -> int:
    """Returns a TCP port on 127.0.0.1 that nothing listens on now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _stop(proc: subprocess.Popen, grace_s: float) -> None:
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(grace_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


@contextmanager
def redis_server() -> Iterator[str]:
    """Runs redis-server on a free loopback port, in memory only; yields redis://127.0.0.1:PORT."""
    binary = shutil.which("redis-server")
    assert binary, "redis-server is not installed (Debian package redis-server)"
    port = free_port()
    proc = subprocess.Popen([binary, "--bind", "127.0.0.1", "--port", str(port), "--save", "",
                             "--appendonly", "no", "--protected-mode", "yes"],
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 20
        while True:
            try:
                with socket.create_connection(("127.0.0.1", port), timeout=0.5) as s:
                    s.sendall(b"PING\r\n")
                    if s.recv(16).startswith(b"+PONG"):
                        break
            except OSError:
                pass
            assert proc.poll() is None and time.monotonic() < deadline, "redis-server did not start"
            time.sleep(0.05)
        yield f"redis://127.0.0.1:{port}"
    finally:
        _stop(proc, 10)


_RAY_TOKEN: list[Path] = []


def ray_token_path() -> Path:
    """Returns the auth token file of the tests' Ray processes, made once per test session in
    a temporary folder. `ray start` enables Ray's token authentication (Ray >= 2.52) and
    refuses to start without a token; the tests never read or write the user's ~/.ray."""
    if not _RAY_TOKEN:
        folder = Path(tempfile.mkdtemp(prefix="rsbench-ray-token-"))
        path = folder / "auth_token"
        path.write_text(secrets.token_hex(32))
        path.chmod(0o600)
        _RAY_TOKEN.append(path)
    return _RAY_TOKEN[0]


def ray_env() -> dict[str, str]:
    """Returns the environment for Ray processes of the tests: loopback only, no usage stats,
    token authentication with the tests' own token."""
    return {**os.environ, "RAY_USAGE_STATS_ENABLED": "0",
            # Without it Ray swaps 127.0.0.1 for the machine's outward address.
            "RAY_ENABLE_WINDOWS_OR_OSX_CLUSTER": "0",
            "RAY_AUTH_MODE": "token", "RAY_AUTH_TOKEN_PATH": str(ray_token_path())}


@contextmanager
def ray_head(num_cpus: int = 2) -> Iterator[str]:
    """Runs ``ray start --head --block`` on 127.0.0.1; yields its address 127.0.0.1:PORT.

    Stopped by SIGTERM to that one process, which stops every Ray process it started (no
    ``ray stop``, which would stop every Ray instance of this user on the machine).
    """
    ray_cli = Path(sys.executable).with_name("ray")
    binary = str(ray_cli) if ray_cli.exists() else shutil.which("ray")
    assert binary, "the ray command is not installed (pip install 'rsbench[ray]')"
    port = free_port()
    proc = subprocess.Popen(
        [binary, "start", "--head", "--block", "--node-ip-address=127.0.0.1", f"--port={port}",
         f"--num-cpus={num_cpus}", "--num-gpus=0", "--include-dashboard=false",
         "--disable-usage-stats"],
        env=ray_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
        start_new_session=True)
    started = threading.Event()
    lines: list[str] = []

    def read() -> None:
        assert proc.stdout is not None
        for line in proc.stdout:
            lines.append(line)
            if "Ray runtime started" in line:
                started.set()

    threading.Thread(target=read, daemon=True).start()
    try:
        assert started.wait(90), "ray head did not start:\n" + "".join(lines[-30:])
        yield f"127.0.0.1:{port}"
    finally:
        if proc.poll() is None:
            proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(60)
        except subprocess.TimeoutExpired:
            os.killpg(proc.pid, signal.SIGKILL)  # the group this test's head leads, only
            proc.wait(10)
        # `ray start` notes its address here for a later bare ray.init(); `ray stop` would
        # remove the note, so remove it too rather than leave one naming a stopped head.
        note = Path(tempfile.gettempdir()) / "ray" / "ray_current_cluster"
        if note.exists() and note.read_text().strip() == f"127.0.0.1:{port}":
            note.unlink()
