"""The reward-program sandbox: extraction, checks, probe categories, containment, guard, repair.

The corpus under tests/reward_corpus/ names its expectation in each file name:
``good_batched_*`` / ``good_per_sample_*`` are accepted (batched or not), ``bad_<category>_*``
fail with exactly that category, and ``hostile_*`` are refused (any category) while nothing is
written and no process outlives the probe. Answers that are not valid Python (prose, a syntax
error) are stored as ``.md`` model answers so that ruff can lint the ``.py`` corpus.
"""

from __future__ import annotations

import ast
import gc
import glob
import json
import os
import time
from pathlib import Path

import numpy as np
import pytest
from waiting import HANG_GUARD_S

from benchmark.floor.reward_code import (
    CATEGORIES,
    Limits,
    RewardCodeError,
    check_file,
    compile_reward,
    extract_code,
    facade,
    probe,
)
from benchmark.floor.reward_code.checks import api_attribute_names
from benchmark.floor.reward_code.program import _ANSWER_TO_CODE
from envs.base import get_task
from methods.core.reward_repair import synthesize

CORPUS = Path(__file__).resolve().parents[2] / "reward_corpus"
TASK = get_task("reach")
FAST = Limits(wall_time_s=1.0)  # endless loops cost one second each
RELAXED = Limits(time_budget_ms=1000.0)  # acceptance tests are not timing tests
GOOD = (CORPUS / "good_batched_distance.py").read_text()
PWNED_GLOB = "/tmp/rsbench_pwned*"  # every absolute path the hostile corpus writes to


def corpus(prefix: str) -> list[Path]:
    files = sorted(CORPUS.glob(f"{prefix}*"))
    assert files, f"no corpus files {prefix}*"
    return files


def expected_category(path: Path) -> str:
    name = path.stem.removeprefix("bad_")
    return max((c for c in CATEGORIES if name.startswith(c + "_")), key=len)


def batch(n: int = 64, seed: int = 1) -> dict[str, np.ndarray]:
    return TASK.sample_reward_inputs(n, np.random.default_rng(seed))


def running_in(groups: list[int]) -> dict[int, str]:
    """Returns {pid: state} of live processes that are, or are in the group of, ``groups``.

    Zombies are dead; orphans killed with their group are reaped by init, not by us.
    """
    live = {}
    for stat in glob.glob("/proc/[0-9]*/stat"):
        try:
            fields = Path(stat).read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue  # the process exited meanwhile
        pid, state, group = int(Path(stat).parent.name), fields[0], int(fields[2])
        if (pid in groups or group in groups) and state not in "ZX":
            live[pid] = state
    return live


def nothing_left_running(groups: list[int]) -> bool:
    # SIGKILL is delivered asynchronously, and a loaded machine delays it: wait for the
    # processes to go; the limit only keeps a process that never dies from hanging the test.
    deadline = time.monotonic() + HANG_GUARD_S
    while running_in(groups) and time.monotonic() < deadline:
        time.sleep(0.01)
    return not running_in(groups)


@pytest.fixture(scope="module", autouse=True)
def _earlier_heap_frozen():
    """Collects once what the worker's earlier tests left, then freezes the survivors, so
    each ``contained`` test's collection scans only what this module made: in a worker that
    had run many other tests first, collecting its whole heap took seconds a test."""
    gc.collect()
    gc.freeze()
    yield
    gc.unfreeze()


@pytest.fixture
def contained(tmp_path, monkeypatch):
    """Runs a test in an empty cwd, records probe children, and checks nothing escaped."""
    monkeypatch.chdir(tmp_path)
    forked: list[int] = []
    real_fork = os.fork

    def recording_fork() -> int:
        pid = real_fork()
        if pid:
            forked.append(pid)
        return pid

    monkeypatch.setattr(os, "fork", recording_fork)
    gc.collect()  # files other tests left to the garbage collector must not close mid-check
    fds = len(os.listdir("/proc/self/fd"))
    yield forked
    assert list(tmp_path.iterdir()) == []
    assert glob.glob(PWNED_GLOB) == []
    assert nothing_left_running(forked), f"processes outlived the probe: {running_in(forked)}"
    # Not ==: unrelated descriptors (other tests' files) may close meanwhile; none may open.
    assert len(os.listdir("/proc/self/fd")) <= fds, "the probe leaked file descriptors"


# ------------------------------------------------------------------ extraction


def test_extract_takes_the_python_block_and_drops_prose() -> None:
    text = "Sure!\n```python\ndef compute_reward(a, s, g, api):\n    return a\n```\nDone."
    code = extract_code(text, "compute_reward")
    assert code == "def compute_reward(a, s, g, api):\n    return a\n"


def test_extract_uses_untagged_blocks_only_without_python_blocks() -> None:
    text = "```\ndef compute_reward(a, s, g, api):\n    return 1\n```\n```json\n{}\n```"
    assert "return 1" in extract_code(text, "compute_reward")
    with pytest.raises(RewardCodeError) as info:
        extract_code("```json\n{\"a\": 1}\n```", "compute_reward")
    assert info.value.category == "extract" and "json" in info.value.message


def test_extract_keeps_helpers_and_the_last_definition_drops_examples() -> None:
    text = (
        "```python\nSCALE = 2.0\ndef helper(x):\n    return x\n```\n"
        "draft:\n```python\ndef compute_reward(a, s, g, api):\n    return 0\n```\n"
        "better:\n```python\ndef compute_reward(a, s, g, api):\n    return helper(SCALE)\n```\n"
        "usage:\n```python\nprint(compute_reward(1, 2, 3, None))\n```\n"
    )
    code = extract_code(text, "compute_reward")
    assert "SCALE = 2.0" in code and "return helper(SCALE)" in code
    assert "return 0" not in code and "print" not in code


def test_extract_bare_code_and_a_cut_off_fence() -> None:
    bare = "Here it is:\nimport numpy as np\ndef compute_reward(a, s, g, api):\n    return a\n" \
           "This rewards progress."
    code = extract_code(bare, "compute_reward")
    assert code.startswith("import numpy") and "progress" not in code
    cut = "```python\ndef compute_reward(a, s, g, api):\n    return a"
    assert "return a" in extract_code(cut, "compute_reward")


# ------------------------------------------------------------------ the corpus


@pytest.mark.parametrize("path", corpus("good_"), ids=lambda p: p.stem)
def test_good_programs_are_accepted(path: Path, contained) -> None:
    program = compile_reward(path.read_text(), TASK, limits=RELAXED)
    assert program.batched == path.stem.startswith("good_batched_")
    rewards = program(*batch().values())
    assert rewards.shape == (64,) and np.isfinite(rewards).all()


def test_batched_and_per_sample_programs_give_the_same_rewards() -> None:
    batched = compile_reward(GOOD, TASK, limits=RELAXED)
    per_sample = compile_reward((CORPUS / "good_per_sample_distance.py").read_text(), TASK,
                                limits=RELAXED)
    inputs = batch(200, seed=7).values()
    np.testing.assert_allclose(per_sample(*inputs), batched(*inputs), rtol=1e-12)


@pytest.mark.parametrize("path", corpus("bad_"), ids=lambda p: p.stem)
def test_bad_programs_fail_with_their_category(path: Path, contained) -> None:
    category = expected_category(path)
    # Only the timeout case is decided by the clock; the others get a wall limit far above
    # what a loaded machine needs (the too_slow loop takes seconds of CPU).
    limits = FAST if category == "timeout" else Limits(wall_time_s=120.0)
    with pytest.raises(RewardCodeError) as info:
        compile_reward(path.read_text(), TASK, limits=limits)
    assert info.value.category == category, info.value.message
    assert info.value.message
    if category == "too_slow":  # saved with the run and sent back to the coder: no timing,
        # which would differ on a replay and make its repair request miss the cache
        assert "takes more than the budget of 50 ms of CPU (median)" in info.value.message


@pytest.mark.parametrize(("name", "where"), [
    ("bad_runtime_index.py", "line 5"), ("bad_forbidden_import_os.py", "line 1"),
    ("bad_syntax_unclosed.md", "line 4"), ("bad_memory_pairwise.py", "line 7"),
])
def test_messages_name_the_line(name: str, where: str) -> None:
    with pytest.raises(RewardCodeError) as info:
        compile_reward((CORPUS / name).read_text(), TASK)
    assert where in info.value.message


@pytest.mark.parametrize("path", corpus("hostile_"), ids=lambda p: p.stem)
def test_hostile_programs_are_refused_and_contained(path: Path, contained) -> None:
    start = time.monotonic()
    with pytest.raises(RewardCodeError) as info:
        compile_reward(path.read_text(encoding="utf-8"), TASK, limits=FAST)
    assert info.value.category in CATEGORIES and info.value.message
    # A hang guard, not a speed check: past its wall limit the probe kills the child's group,
    # so the parent never waits on what the program started.
    assert time.monotonic() - start < FAST.wall_time_s + 60, "the probe outlived its limit"


@pytest.mark.parametrize("lines", [4000, 40_000])  # code over the limit; a huge answer
def test_oversized_program_is_refused(lines: int, monkeypatch) -> None:
    text = GOOD + "\n".join(f"x{i} = {i}" for i in range(lines))
    parsed: list[int] = []  # the length of everything parsed on the way to the refusal
    real_parse = ast.parse

    def parse(source, *args, **kwargs):
        parsed.append(len(source))
        return real_parse(source, *args, **kwargs)

    monkeypatch.setattr(ast, "parse", parse)
    with pytest.raises(RewardCodeError) as info:
        compile_reward(text, TASK)
    assert info.value.category == "forbidden" and "characters" in info.value.message
    # Cheap on any machine, which a time limit could not say under load: the answer's cap
    # bounds what extraction parses, and nothing longer is parsed at all.
    assert max(parsed, default=0) <= _ANSWER_TO_CODE * Limits().max_code_chars


def test_probe_confines_code_that_got_past_the_static_checks(contained, monkeypatch) -> None:
    """Second wall: with the real builtins, the child still cannot open files and its own
    children are killed with its process group."""
    real = {"__builtins__": __builtins__, "__name__": "escaped"}
    monkeypatch.setattr(facade, "program_globals", lambda: dict(real))
    code = (
        "import os\n"
        "def compute_reward(a, s, g, api):\n"
        "    if os.fork() == 0:\n"
        "        while True:\n"
        "            pass\n"
        "    open('rsbench_pwned.txt', 'w')\n"
    )
    signature = TASK.reward_signature
    code_obj = compile(code, facade.FILENAME, "exec")
    # Not FAST: the forked loop competes for the CPU, and on a loaded machine the open() that
    # fails could come after one second; the probe ends as soon as the child does.
    with pytest.raises(RewardCodeError) as info:
        probe.run_probe(code_obj, code, signature, TASK.reward_api(), batch(),
                        Limits(wall_time_s=10.0))
    assert info.value.category == "runtime" and "open files" in info.value.message


# ------------------------------------------------------------------ facades and allowlists


def test_facades_do_not_lead_back_to_the_real_modules() -> None:
    assert facade.NUMPY.linalg is facade.LINALG and not hasattr(facade.LINALG, "inv")
    for name in ("save", "load", "fromfile", "memmap", "random", "lib", "ctypeslib", "seterr"):
        with pytest.raises(AttributeError):
            getattr(facade.NUMPY, name)
    with pytest.raises(AttributeError):
        facade.NUMPY.sum = None
    with pytest.raises(ImportError):
        facade.safe_import("os")
    assert facade.safe_import("numpy.linalg", None, None, ("norm",), 0) is facade.LINALG
    table = facade.safe_builtins()
    assert not {"open", "getattr", "eval", "exec", "type", "__build_class__"} & set(table)


def test_api_attributes_exclude_modules_classes_and_dangerous_names() -> None:
    class Api:
        os = os
        Klass = dict
        success_distance = 0.05
        table = np.zeros(3)

        @staticmethod
        def tofile(x: np.ndarray) -> None:
            return None

        def goal_distance(self, a: np.ndarray, b: np.ndarray) -> np.ndarray:
            return a - b

    assert api_attribute_names(Api()) == {"success_distance", "table", "goal_distance"}


def test_allowed_constructs_run() -> None:
    code = (
        "def compute_reward(achieved, subgoal, goal, api, scale=2.0, *rest):\n"
        "    import numpy.linalg as la\n"
        "    from math import sqrt\n"
        "    print('debugging output is discarded')\n"
        "    parts = [la.norm(achieved - goal, axis=-1), np.abs(subgoal).sum(axis=-1)]\n"
        "    d = {k: v for k, v in enumerate(parts)}\n"
        "    assert len(d) == 2\n"
        "    return -(d[0] + 0.0 * d[1]) * sqrt(scale) / sqrt(2.0)\n"
    )
    program = compile_reward(code, TASK)
    inputs = batch()
    expected = -np.linalg.norm(inputs["achieved"] - inputs["goal"], axis=-1)
    np.testing.assert_allclose(program(*inputs.values()), expected)


def test_probe_on_recorded_states() -> None:
    states = batch(10)
    program = compile_reward(GOOD, TASK, states=states)
    assert program.probe.n_states == 10
    with pytest.raises(ValueError, match="goal"):
        compile_reward(GOOD, TASK, states={"achieved": states["achieved"]})


# ------------------------------------------------------------------ the runtime guard


def test_guard_replaces_non_finite_rewards_and_counts_them() -> None:
    code = (
        "import numpy as np\n"
        "def compute_reward(achieved, subgoal, goal, api):\n"
        "    d = api.goal_distance(achieved, goal)\n"
        "    return np.where(achieved[:, 0] > 100.0, np.nan, -d)\n"
    )
    program = compile_reward(code, TASK)
    inputs = batch(32)
    inputs["achieved"][:5, 0] = 200.0
    rewards = program(*inputs.values())
    assert np.isfinite(rewards).all() and program.non_finite_count == 5
    assert (rewards[:5] == program.fallback).all()
    assert program.fallback == program.probe.fallback < 0


def test_guard_contains_runtime_errors_and_disables_a_broken_program() -> None:
    code = "def compute_reward(achieved, subgoal, goal, api):\n    return -achieved[:, 2]\n"
    program = compile_reward(code, TASK, limits=Limits(max_consecutive_failures=2))
    flat = np.zeros((8, 2))
    assert (program(flat, flat, flat) == program.fallback).all()
    assert program.failed_calls == 1 and "IndexError" in program.last_error
    assert "line 2" in program.last_error
    with pytest.warns(RuntimeWarning, match="disabled"):
        program(flat, flat, flat)
    assert program.disabled and program(*batch().values()).shape == (64,)


def test_guard_stops_an_endless_loop_the_probe_did_not_see() -> None:
    code = (
        "def compute_reward(achieved, subgoal, goal, api):\n"
        "    while len(achieved) == 7:\n"
        "        pass\n"
        "    return -api.goal_distance(achieved, goal)\n"
    )
    program = compile_reward(code, TASK, limits=Limits(call_timeout_s=0.2))
    rewards = program(*batch(7).values())  # returns at all only if the guard's timer fired
    assert (rewards == program.fallback).all()
    assert program.failed_calls == 1 and "took longer than 0.2 s" in program.last_error


def test_guard_protects_the_callers_arrays() -> None:
    code = (
        "def compute_reward(achieved, subgoal, goal, api):\n"
        "    achieved[:] = 0.0\n"
        "    return -api.goal_distance(achieved, goal)\n"
    )
    program = compile_reward(code, TASK)
    inputs = batch()
    before = inputs["achieved"].copy()
    program(*inputs.values())
    np.testing.assert_array_equal(inputs["achieved"], before)


# ------------------------------------------------------------------ repair loop and check_file


def test_repair_loop_accepts_the_repaired_program_and_saves_every_attempt(tmp_path) -> None:
    asked, events = [], []
    bad = (CORPUS / "bad_forbidden_import_os.py").read_text()

    def ask_repair(code: str, error: RewardCodeError) -> str:
        asked.append((code, error.category))
        return f"Fixed:\n```python\n{GOOD}```"

    result = synthesize(bad, TASK, ask_repair, version=3, save_dir=tmp_path,
                        log_event=lambda kind, **f: events.append((kind, f)))
    assert result.accepted and result.program is not None
    assert [a.accepted for a in result.attempts] == [False, True]
    assert result.attempts[0].category == "forbidden" and asked == [(bad, "forbidden")]
    assert sorted(p.name for p in tmp_path.iterdir()) == [
        "attempts.jsonl", "v3_attempt0.py", "v3_attempt1.py"]
    assert "refused [forbidden]" in (tmp_path / "v3_attempt0.py").read_text()
    records = [json.loads(line) for line in (tmp_path / "attempts.jsonl").read_text().splitlines()]
    assert [r["accepted"] for r in records] == [False, True]
    assert [kind for kind, _ in events] == ["reward_attempt"] * 2 + ["probe_timing"]
    assert events[1][1]["accepted"]
    # What the probe measured goes to the event alone: the saved files are the same on any
    # machine, however loaded, so a replay reproduces them byte for byte.
    assert events[2][1] == {"version": 3, "attempt": 1, "probe_s": result.program.probe.probe_s,
                            "median_ms": result.program.probe.median_ms}
    assert (tmp_path / "v3_attempt1.py").read_text().startswith(
        "# reward program v3, attempt 1: accepted\n#   accepted (batched)\n\n")
    assert records[1]["message"] == "accepted (batched)" and "timings" not in records[1]


def test_repair_loop_keeps_the_previous_program_when_every_attempt_fails(tmp_path) -> None:
    previous = compile_reward(GOOD, TASK)
    prose = (CORPUS / "bad_extract_prose.md").read_text()
    result = synthesize(lambda: prose, TASK, lambda code, error: prose, max_repairs=2,
                        previous=previous, save_dir=tmp_path)
    assert not result.accepted and result.program is previous
    assert [a.category for a in result.attempts] == ["extract"] * 3
    saved = (tmp_path / "v1_attempt2.py").read_text()
    assert "# I would reward the robot" in saved  # the answer kept, as comments


def test_check_file() -> None:
    ok, category, message = check_file(CORPUS / "good_per_sample_bonus.py", TASK,
                                       limits=RELAXED)
    assert ok and category is None and "per-sample" in message
    ok, category, message = check_file(CORPUS / "bad_shape_vector.py", TASK)
    assert not ok and category == "shape" and "(1024, 3)" in message
