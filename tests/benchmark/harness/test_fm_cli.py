"""`rsbench fm ask` and `rsbench cache ...` as a user types them."""

import os
import subprocess
import sys

import pytest
from fm_server import FakeOpenAI

RSBENCH = [sys.executable, "-m", "benchmark.harness.cli"]


@pytest.fixture
def env(tmp_path):
    return {**os.environ, "RSBENCH_FM_CACHE": str(tmp_path / "cache"),
            "RSBENCH_CASSETTES": str(tmp_path / "cassettes"), "OPENAI_API_KEY": "test-key"}


def _rsbench(env, *args):
    return subprocess.run([*RSBENCH, *args], capture_output=True, text=True, env=env, timeout=300)


def test_ask_with_standins_then_replay(env):
    first = _rsbench(env, "fm", "ask", "--task", "reach", "--stage", "initial")
    assert first.returncode == 0, first.stderr
    assert "Instruction: Move the gripper to the goal position." in first.stdout
    assert "model: surrogate/coder (offline stand-in); cached: False" in first.stdout
    again = _rsbench(env, "fm", "ask", "--task", "reach", "--stage", "initial",
                     "--fm-mode", "replay")
    assert again.returncode == 0, again.stderr
    assert "cached: True" in again.stdout
    answer = lambda out: out.split("----- answer")[1].split("----- model")[0]  # noqa: E731
    assert answer(first.stdout) == answer(again.stdout)


def test_ask_shows_the_l2r_stages_as_the_method_asks_them(env):
    out = _rsbench(env, "fm", "ask", "--task", "reach", "--stage", "l2r_params")
    assert out.returncode == 0, out.stderr
    assert '"success_distance"' in out.stdout.split("----- answer")[1]


def test_ask_live_model_records_then_replays_with_the_server_gone(env, tmp_path):
    server = FakeOpenAI("Live answer.\n```python\ndef compute_reward(a, s, g, api):\n"
                        "    return -api.goal_distance(a, g)\n```").start()
    args = ["fm", "ask", "--task", "reach", "--stage", "initial", "--coder-model",
            "openai/loopback", "--api-base", server.base_url]
    try:
        live = _rsbench(env, *args)
    finally:
        server.stop()
    assert live.returncode == 0, live.stderr
    assert "model: served-loopback; cached: False" in live.stdout
    assert len(server.requests) == 1
    replay = _rsbench(env, *args, "--fm-mode", "replay")
    assert replay.returncode == 0, replay.stderr
    assert "Live answer." in replay.stdout and "cached: True" in replay.stdout

    stats = _rsbench(env, "cache", "stats")
    assert '"hits": 1' in stats.stdout and '"openai/loopback": 1' in stats.stdout
    cassette = tmp_path / "out.jsonl"
    assert _rsbench(env, "cache", "export", "--task", "reach", str(cassette)).returncode == 0
    assert len(cassette.read_text().splitlines()) == 1
    assert _rsbench(env, "cache", "verify").returncode == 0


def test_replay_miss_is_a_clear_error(env):
    miss = _rsbench(env, "fm", "ask", "--task", "reach", "--stage", "initial",
                    "--fm-mode", "replay")
    assert miss.returncode == 2
    assert "replay miss" in miss.stderr and "empty" in miss.stderr
