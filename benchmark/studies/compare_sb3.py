"""The suite's ``sac`` against stable-baselines3 SAC + HerReplayBuffer, side by side.

Same environment, network sizes (3x256 ReLU), batch (256), update ratio (one gradient step
per environment step, taken after each episode), discount, Polyak rate, fixed entropy
temperature, HER "future" with 4 sampled goals (= relabelling probability 0.8), and the same
number of environment steps; SB3's side is built by ``benchmark.studies.speed.sb3_sac_her``,
which ``rsbench speed`` times too.
Prints, per task, success after the budget (fixed eval seeds, deterministic policy) and
environment steps per second including updates, with the ratios suite/SB3.

Usage: python -m benchmark.studies.compare_sb3 [--steps 5000] [--tasks FetchReach-v4,FetchPush-v4]
Needs the optional extra: pip install 'rsbench[compare]' (stable-baselines3).
"""

from __future__ import annotations

import argparse
import json
import tempfile
import time
from pathlib import Path
from typing import Any

import torch

SHARED: dict[str, Any] = {"hidden": 256, "layers": 3, "batch": 256, "lr": 1e-3, "gamma": 0.98,
                          "tau": 0.05, "alpha": 0.05}


def _task(env_id: str):
    """A TaskSpec for a Gymnasium-Robotics Fetch env (not registered as a suite task)."""
    import gymnasium as gym

    from envs.base import SubgoalSpace, TaskSpec
    from envs.reach import ReachRewardAPI, reach_demo

    steps = int(gym.spec(env_id).max_episode_steps or 50)
    return TaskSpec(name=env_id, summary=env_id, instruction="", env_id=env_id,
                    episode_steps=steps, success_threshold=0.05,
                    subgoal_space=SubgoalSpace((0, 1, 2), (0, 0, 0), (1, 1, 1)),
                    reward_api=ReachRewardAPI, demo_policy=reach_demo)


def _config(task: Any, steps: int) -> Any:
    """The SACConfig both learners are set from (SHARED, one update per step, HER k=4)."""
    from methods.core.sac import AgentConfig
    from methods.sac import SACConfig

    return SACConfig(agent=AgentConfig(
        hidden=SHARED["hidden"], layers=SHARED["layers"], batch_size=SHARED["batch"],
        lr=SHARED["lr"], gamma=SHARED["gamma"], tau=SHARED["tau"], alpha=SHARED["alpha"],
        update_ratio=1.0, buffer_episodes=max(steps // task.episode_steps + 1, 10)))


def run_suite(env_id: str, steps: int, seed: int, episodes: int) -> dict[str, float]:
    """Trains the suite's sac for ``steps`` steps; returns success and steps/s."""
    from benchmark.floor.context import RunContext
    from benchmark.floor.runlog import RunLog
    from benchmark.harness.evaluation import evaluate
    from methods.sac import SAC

    torch.manual_seed(seed)
    task = _task(env_id)
    cfg = _config(task, steps)
    with tempfile.TemporaryDirectory() as tmp:
        log = RunLog(Path(tmp))
        log.open(None)
        ctx = RunContext(seed, Path(tmp), log)
        agent = SAC(task, cfg, ctx)
        start = time.perf_counter()
        agent.learn(steps)
        wall = time.perf_counter() - start
        result = evaluate(task, agent.act, episodes)
        log.close()
    return {"success": result.success_rate, "steps_per_s": ctx.env_steps / wall,
            "steps": ctx.env_steps}


def run_sb3(env_id: str, steps: int, seed: int, episodes: int) -> dict[str, float]:
    """Trains stable-baselines3 SAC with HER for ``steps`` steps; returns success, steps/s."""
    from benchmark.harness.evaluation import evaluate
    from benchmark.studies.speed import sb3_sac_her

    task = _task(env_id)
    model = sb3_sac_her(task, _config(task, steps), seed, max(steps, 1000))
    start = time.perf_counter()
    model.learn(total_timesteps=steps)
    wall = time.perf_counter() - start
    result = evaluate(task, lambda obs: model.predict(obs, deterministic=True)[0], episodes)
    return {"success": result.success_rate, "steps_per_s": model.num_timesteps / wall,
            "steps": model.num_timesteps}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--steps", type=int, default=5000, help="environment steps per run")
    parser.add_argument("--tasks", default="FetchReach-v4,FetchPush-v4",
                        help="comma list of Gymnasium-Robotics env ids")
    parser.add_argument("--seed", type=int, default=0, help="seed of both runs")
    parser.add_argument("--episodes", type=int, default=20, help="evaluation episodes")
    parser.add_argument("--threads", type=int, default=1, help="torch threads for both")
    parser.add_argument("--json", type=Path, default=None, help="also write the rows here")
    args = parser.parse_args(argv)
    import envs  # noqa: F401  (registers Gymnasium-Robotics envs and sets MUJOCO_GL)

    torch.set_num_threads(args.threads)
    rows = []
    for env_id in args.tasks.split(","):
        ours = run_suite(env_id, args.steps, args.seed, args.episodes)
        theirs = run_sb3(env_id, args.steps, args.seed, args.episodes)
        rows.append({"task": env_id, "suite": ours, "sb3": theirs,
                     "throughput_ratio": ours["steps_per_s"] / theirs["steps_per_s"]})
        print(f"{env_id}: {args.steps} steps, seed {args.seed}, {args.threads} torch thread(s)")
        for name, r in (("rsbench sac", ours), ("sb3 SAC+HER", theirs)):
            print(f"  {name:<12} success {100 * r['success']:5.1f}%  "
                  f"{r['steps_per_s']:7.1f} env steps/s (updates included)")
        print(f"  throughput ratio rsbench/sb3: {rows[-1]['throughput_ratio']:.2f}; success "
              f"difference: {100 * (ours['success'] - theirs['success']):+.1f} points")
    if args.json:
        args.json.write_text(json.dumps({"config": {**SHARED, "steps": args.steps,
                                                    "seed": args.seed}, "rows": rows},
                                        indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
