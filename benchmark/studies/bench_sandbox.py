"""Measures what the sandbox costs: ``python -m benchmark.studies.bench_sandbox``.

Prints, measured side by side in one run on this machine:

- the median time to compile and probe one program (fork, checks, timing, reap);
- the median cost of one guarded call on a training batch of 1024 (batched and per-sample
  programs), and of the same call without the guard (no timer, no NaN scan; inputs are
  still copied);
- for scale, one forward + backward pass of a 3x256 tanh MLP at batch 1024 (torch, CPU).
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from functools import partial

import numpy as np

from benchmark.floor.reward_code.facade import FILENAME, evaluate, load_function
from benchmark.floor.reward_code.program import compile_reward

BATCHED = """
import numpy as np

def compute_reward(achieved, subgoal, goal, api):
    d = api.goal_distance(api.gripper_position(achieved), goal)
    return -d + np.where(d < api.success_distance, 1.0, 0.0)
"""

PER_SAMPLE = """
import math

def compute_reward(achieved, subgoal, goal, api):
    d = math.sqrt(sum((a - g) ** 2 for a, g in zip(achieved[:3], goal)))
    return 1.0 - d if d < api.success_distance else -d
"""


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    fn()  # warm-up
    times = []
    for _ in range(repeats):
        start = time.perf_counter()
        fn()
        times.append((time.perf_counter() - start) * 1e3)
    return statistics.median(times)


def _mlp_ms(batch: int, repeats: int) -> tuple[float, int]:
    import torch

    torch.manual_seed(0)
    net = torch.nn.Sequential(
        torch.nn.Linear(9, 256), torch.nn.Tanh(), torch.nn.Linear(256, 256), torch.nn.Tanh(),
        torch.nn.Linear(256, 256), torch.nn.Tanh(), torch.nn.Linear(256, 1),
    )
    x = torch.randn(batch, 9)

    def step() -> None:
        net.zero_grad()
        net(x).pow(2).mean().backward()

    return _median_ms(step, repeats), torch.get_num_threads()


def main(argv: list[str] | None = None) -> None:
    """Runs the measurements and prints one line per number."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=30, help="timed repetitions per number")
    parser.add_argument("--batch", type=int, default=1024, help="training batch size")
    args = parser.parse_args(argv)

    from envs.base import get_task

    task = get_task("reach")
    assert task.sample_reward_inputs is not None  # reach draws its own probe inputs
    inputs = task.sample_reward_inputs(args.batch, np.random.default_rng(1))
    arrays = [inputs[name] for name in task.reward_signature.array_args]
    print(f"reward-program sandbox costs (task reach, batch {args.batch}, "
          f"median of {args.repeats})")
    api = task.reward_api()
    for label, text in (("batched", BATCHED), ("per-sample", PER_SAMPLE)):
        probe_ms = _median_ms(partial(compile_reward, text, task), args.repeats)
        program = compile_reward(text, task)
        guarded = _median_ms(partial(program, *arrays), args.repeats)
        # The bare call: the same function, loaded the same way, without the guard.
        fn = load_function(compile(text, FILENAME, "exec"), task.reward_signature)
        bare = _median_ms(partial(evaluate, fn, arrays, api, program.batched), args.repeats)
        print(f"  {label:10s} compile + probe: {probe_ms:8.2f} ms   guarded call: "
              f"{guarded:7.3f} ms   bare call: {bare:7.3f} ms")
    mlp, threads = _mlp_ms(args.batch, args.repeats)
    print(f"  3x256 MLP forward+backward (torch CPU, {threads} threads): {mlp:7.3f} ms")


if __name__ == "__main__":
    main()
