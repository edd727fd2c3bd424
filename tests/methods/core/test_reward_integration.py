"""The sandbox with the rest of the suite: stand-in answers, the gateway repair, the CLI."""

import subprocess
import sys
from pathlib import Path

import pytest
from conftest import contract_tasks

from benchmark.floor.fm import FMConfig, FMGateway
from benchmark.floor.fm.prompts import render
from benchmark.floor.fm.standins import compose_program
from benchmark.floor.reward_code import compile_reward
from envs import TASKS
from methods.core.reward_repair import gateway_repairer, synthesize

CORPUS = Path(__file__).resolve().parents[2] / "reward_corpus"
RSBENCH = [sys.executable, "-m", "benchmark.cli.main"]


@pytest.fixture
def gateway(tmp_path):
    return FMGateway(FMConfig(), "auto", store=tmp_path / "c", cassettes=tmp_path / "none")


@pytest.mark.parametrize("task_name", [t for t in contract_tasks() if TASKS.get(t).standin])
def test_standin_programs_of_every_version_pass_the_sandbox(task_name, gateway):
    task = TASKS.get(task_name)
    ctx = {"task": task_name, "stage": "initial", "version": 1}
    program = compile_reward(gateway.complete("coder", [], context=ctx).text, task)
    assert program.batched
    terms = [t.name for t in task.standin.dense_terms]
    for k in range(1, len(terms) + 1):  # every term the coder may add, alone and together
        for chosen in (terms[:k], terms[k - 1:k]):
            program = compile_reward(compose_program(task, chosen, k + 1), task)
            assert program.batched and program.source.count("# term:") == len(chosen)


def test_a_refused_program_is_repaired_through_the_gateway(tmp_path, gateway):
    task = TASKS.get("reach")
    broken = ("import os\n\ndef compute_reward(achieved, subgoal, goal, api):\n"
              "    # term: goal_distance -- dense progress\n"
              "    return -api.goal_distance(achieved, goal)\n")
    events = []
    result = synthesize(broken, task, gateway_repairer(gateway, task, 1), version=1,
                        save_dir=tmp_path / "rv", log_event=lambda k, **d: events.append(d))
    assert result.accepted and [a.accepted for a in result.attempts] == [False, True]
    assert result.attempts[0].category == "forbidden"
    assert "# term: goal_distance" in result.program.source
    assert sorted(p.name for p in (tmp_path / "rv").iterdir()) == [
        "attempts.jsonl", "v1_attempt0.py", "v1_attempt1.py"]
    assert [e["accepted"] for e in events if "accepted" in e] == [False, True]
    repair_prompt = render(task, "repair", code=broken, category="forbidden", error="x")
    assert "import os" in repair_prompt[-1]["content"]


def test_reward_check_cli_accepts_and_refuses(tmp_path):
    ok = subprocess.run([*RSBENCH, "reward", "check", "--task", "reach",
                         str(CORPUS / "good_per_sample_distance.py")], capture_output=True,
                        text=True)
    assert ok.returncode == 0 and "accepted: per-sample" in ok.stdout
    bad = subprocess.run([*RSBENCH, "reward", "check", "--task", "reach",
                          str(CORPUS / "bad_non_finite_log.py")], capture_output=True, text=True)
    assert bad.returncode == 1 and "refused [non_finite]" in bad.stdout


def test_reward_show_lists_versions_with_diffs(tmp_path, gateway):
    task = TASKS.get("reach")
    run = tmp_path / "run"
    first = gateway.complete("coder", [], context={"task": "reach", "stage": "initial",
                                                   "version": 1}).text
    v1 = synthesize(first, task, gateway_repairer(gateway, task, 1), version=1,
                    save_dir=run / "reward_versions")
    ctx = {"task": "reach", "stage": "refine", "version": 2, "program": v1.program.source,
           "diagnosis": "The gripper barely moved."}
    synthesize(gateway.complete("coder", [], context=ctx).text, task,
               gateway_repairer(gateway, task, 2), version=2, previous=v1.program,
               save_dir=run / "reward_versions")
    out = subprocess.run([*RSBENCH, "reward", "show", str(run)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert "v1 attempt 0: accepted" in out.stdout and "v2 attempt 0: accepted" in out.stdout
    assert "+    # term: subgoal_distance" in out.stdout


# One program per refusal category, written against any task's signature ({fn}, {args});
# they use only the array arguments, so they mean the same on every task.
_BODY = {
    "extract": "I would reward the robot for getting close to the goal.",
    "syntax": "```python\ndef {fn}({args}):\n    return ((\n```",
    "forbidden": "import os\n\ndef {fn}({args}):\n    return os.getpid() + 0.0 * {a}[:, 0]",
    "signature": "def not_the_reward({args}):\n    return 0.0 * {a}[:, 0]",
    "runtime": "def {fn}({args}):\n    return {a}[:, 10_000]",
    "non_finite": "import numpy as np\n\ndef {fn}({args}):\n    return np.log(0.0 * {a}[:, 0])",
    "shape": "def {fn}({args}):\n    return {a}[:, :1] * 0.0",
    "timeout": "def {fn}({args}):\n    while True:\n        pass",
    "memory": "import numpy as np\n\ndef {fn}({args}):\n"
              "    big = np.ones((200_000, 1_000))\n    return 0.0 * {a}[:, 0] + big[0, 0]",
    "too_slow": "def {fn}({args}):\n    total = 0.0\n    for _ in range(3_000_000):\n"
                "        total = total + 1.0\n    return 0.0 * {a}[:, 0] + 0.0 * total",
    "nondeterministic": "import numpy as np\n\ndef {fn}({args}):\n"
                        "    d = np.abs({a}[:, 0]) + 1.0\n    return d / d.max()",
}


@pytest.mark.parametrize("task_name", contract_tasks())
def test_reward_check_refuses_each_category_on_every_task(task_name, tmp_path):
    from benchmark.floor.reward_code.probe import Limits
    from benchmark.floor.reward_code.program import check_file

    task = TASKS.get(task_name)
    sig = task.reward_signature
    fields = {"fn": sig.function, "args": ", ".join(sig.args), "a": sig.args[0]}
    for category, body in _BODY.items():
        path = tmp_path / f"{category}.txt"
        path.write_text(body.format(**fields))
        # too_slow is judged on CPU time; a wall-time limit with room keeps a loaded machine
        # from turning it into a timeout. Its loop costs 30-50 ms of CPU on the 2-core dev
        # machines (Intel and AMD), about the default 50 ms budget, so the check gets a budget
        # a tenth of that: the verdict must not hang on which CPU runs the test.
        slow = category == "too_slow"
        limits = Limits(wall_time_s=10.0 if slow else 1.0, memory_mb=512,
                        time_budget_ms=5.0 if slow else Limits.time_budget_ms)
        ok, got, message = check_file(path, task, limits)
        assert (ok, got) == (False, category), f"{task_name} {category}: {got}: {message}"
        assert message
