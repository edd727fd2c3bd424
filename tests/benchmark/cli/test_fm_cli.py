"""`rsbench fm ask` and `rsbench cache ...` as a user types them."""

import os
import subprocess
import sys

import pytest
from fm_server import FakeOpenAI

import methods  # noqa: F401  (declares the prompt stages)
from benchmark.floor.fm.stages import STAGES

RSBENCH = [sys.executable, "-m", "benchmark.cli.main"]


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


# A block cut mid-expression that still parses (the probe): only finish_reason tells.
CUT = ("Here it is.\n```python\ndef compute_reward(a, s, g, api):\n"
       "    return -api.goal_distance(a, g) * 1")


@pytest.fixture
def ask(isolated_fm_cache, monkeypatch, capsys):
    """Runs ``rsbench ARGS`` in this process (no interpreter start, litellm imported once)
    against the test's own cache (``fm-cache``) and cassettes; returns (exit code, stdout,
    stderr)."""
    from benchmark.cli.main import main

    monkeypatch.setenv("OPENAI_API_KEY", "test-key")
    monkeypatch.delenv("RSBENCH_FM_CACHE", raising=False)

    def run(*args: str) -> tuple[int, str, str]:
        code = main(list(args))
        out = capsys.readouterr()
        return code, out.out, out.err

    return run


def test_a_cut_off_answer_is_shown_refused_and_asked_again_with_a_higher_limit(ask):
    server = FakeOpenAI(CUT).start()
    server.finish_reason = "length"
    args = ["fm", "ask", "--task", "reach", "--stage", "initial", "--coder-model",
            "openai/loopback", "--api-base", server.base_url]
    try:
        code, out, err = ask(*args)
        assert code == 1, err
        assert "return -api.goal_distance(a, g) * 1" in out  # shown, for a look
        assert "cut off at the length limit" in out
        assert ("error: the answer was cut off at the length limit (finish_reason=length, "
                "fm.max_tokens=1024") in err and "--max-tokens" in err
        code, out, err = ask(*args)  # the cut answer is cached, and still refused
        assert code == 1 and "cached: True" in out and "cut off" in err
        server.finish_reason = "stop"
        code, out, err = ask(*args, "--max-tokens", "4096")
        assert code == 0, err
        assert "cached: False" in out and len(server.requests) == 2
        assert server.requests[1]["max_tokens"] == 4096
    finally:
        server.stop()


def test_a_cut_off_answer_a_stage_starts_from_is_refused(ask):
    server = FakeOpenAI(CUT).start()
    server.finish_reason = "length"
    try:
        code, _, err = ask("fm", "ask", "--task", "reach", "--stage", "repair",
                           "--coder-model", "openai/loopback", "--api-base", server.base_url)
    finally:
        server.stop()
    assert code == 1 and len(server.requests) == 1  # the repair prompt itself is not asked
    assert "error: the initial program this stage starts from was cut off" in err


def test_timeout_and_retries_bound_a_hanging_server(ask):
    from benchmark.floor.fm.backends import _litellm

    _litellm()
    server = FakeOpenAI().start()
    server.delay_s = 60.0  # a broken timeout would wait it out and get an answer: exit 0
    try:
        code, _, err = ask("fm", "ask", "--task", "reach", "--stage", "initial",
                           "--coder-model", "openai/loopback", "--api-base", server.base_url,
                           "--timeout-s", "0.5", "--retries", "1")
    finally:
        server.stop()
    assert code == 2 and len(server.requests) == 2
    assert "status timeout: gave up after 2 tries: no answer within fm.timeout_s=0.5 s" in err


@pytest.mark.parametrize("option, value, message", [
    ("--retries", "-1", "--retries must be >= 0, got -1"),
    ("--timeout-s", "0", "--timeout-s must be > 0 seconds, got 0.0"),
    ("--max-tokens", "0", "--max-tokens must be >= 1, got 0")])
def test_ask_limits_out_of_range_are_refused(ask, option, value, message):
    code, _, err = ask("fm", "ask", "--task", "reach", "--stage", "initial", option, value)
    assert code == 2 and message in err


def test_a_damaged_sqlite_cache_is_named_by_every_command(env, ask, tmp_path):
    assert ask("fm", "ask", "--task", "reach", "--stage", "initial")[0] == 0
    cache = tmp_path / "fm-cache"
    db = cache / "cache.db"
    db.write_bytes(db.read_bytes()[:100] + b"garbage" * 2000)
    named = f"error: the FM cache {cache} is damaged: SQLite cannot read {db}"
    for args in (["cache", "stats"], ["fm", "ask", "--task", "reach", "--stage", "initial"]):
        code, _, err = ask(*args)
        assert code == 2 and named in err and "Move the folder aside" in err, (args, err)
    # And as a user's process ends.
    verify = _rsbench({**env, "RSBENCH_FM_CACHE": str(cache)}, "cache", "verify")
    assert verify.returncode == 2 and named in verify.stderr
    assert "Traceback" not in verify.stderr


def test_paths_that_cannot_be_used_are_named(ask, tmp_path):
    file = tmp_path / "file"
    file.write_text("")
    probes = [
        (["cache", "stats", "--cache", str(file), "--cassettes", str(tmp_path / "none")],
         f"cannot use FM cache folder {file}: a regular file stands where a folder is needed"),
        (["cache", "import", "--cache", str(tmp_path / "c"), "/missing.jsonl"],
         "cannot use cassette /missing.jsonl: it does not exist"),
        (["fm", "ask", "--task", "reach", "--stage", "repair", "--program", "/missing"],
         "cannot use program file (--program) /missing: it does not exist"),
    ]
    for args, message in probes:
        code, _, err = ask(*args)
        assert code == 2 and message in err, (args, err)


def test_ask_the_critic_about_frames_of_your_own(env, tmp_path):
    """rsbench render writes an episode's frames; fm ask --images hands them to the critic
    by the path the methods use, and a file that is not a PNG is refused (exit 2)."""
    frames = tmp_path / "frames"
    made = _rsbench({**env, "MUJOCO_GL": "egl"}, "render", "--task", "maze_wall", "--seed", "0",
                    "--policy", "random", "--frames", "3", "--out", str(frames))
    assert made.returncode == 0, made.stderr
    pngs = sorted(str(p) for p in frames.glob("frame_*.png"))
    assert len(pngs) == 3
    out = _rsbench(env, "fm", "ask", "--task", "maze_wall", "--stage", "critic", "--images",
                   *pngs)
    assert out.returncode == 0, out.stderr
    assert "3 frames attached" in out.stdout
    answer = out.stdout.split("----- answer (critic) -----")[1]
    assert "the horizontal wall" in answer and "surrogate/critic (offline stand-in)" in answer
    bad = tmp_path / "notes.txt"
    bad.write_text("not an image")
    refused = _rsbench(env, "fm", "ask", "--task", "maze_wall", "--stage", "critic",
                       "--images", str(bad))
    assert refused.returncode == 2 and "not a PNG file" in refused.stderr
    assert "Traceback" not in refused.stderr


@pytest.mark.parametrize("stage", STAGES.names())
def test_ask_asks_every_declared_stage(ask, stage):
    """fm ask knows no stage: each one's declaration builds its example request (and asks
    the stages it reads first), and the stand-in its declaration names answers."""
    code, out, err = ask("fm", "ask", "--task", "reach", "--stage", stage)
    assert code == 0, err
    role = STAGES.get(stage).role
    assert f"----- answer ({role}) -----" in out
    assert f"model: surrogate/{role} (offline stand-in); cached: False" in out
    assert ("frames attached" in out) == STAGES.get(stage).frames


def test_ask_names_the_stages_it_knows(ask):
    code, _, err = ask("fm", "ask", "--task", "reach", "--stage", "refin")
    assert code == 2 and "unknown prompt stage 'refin'; did you mean 'refine'?" in err
