"""The SAC update with its gradients written out, against the same update by autograd.

``SACAgent.update`` (methods/core/sac.py) takes its gradients from ``nets.backward``, not
from autograd (issue 17). ``autograd_update`` here is the update as autograd computes it
(the suite's update before that change, LEARNER_VERSION 1); the tests check that both give
the same gradients, and this command times both, alternately on one pinned core, on
identical agents and batches, at the sizes the profiles use.

Usage: python -m benchmark.studies.sac_update [--sizes 128x2:256,512x3:1024] [--updates 200]
"""

from __future__ import annotations

import argparse
import copy
import time
from collections.abc import Callable
from typing import Any

import numpy as np
import torch

from benchmark.harness.latency import pin_to_one_core
from methods.core.sac import AgentConfig, SACAgent

DEFAULT_SIZES = "128x2:256,256x3:256,512x3:1024"
"""hidden x layers : batch; quick's networks, compare_sb3's, and the paper's."""


def autograd_update(agent: SACAgent, x: np.ndarray, action: np.ndarray, reward: np.ndarray,
                    next_x: np.ndarray, done: np.ndarray | None = None,
                    bc: tuple[np.ndarray, np.ndarray] | None = None, bc_weight: float = 0.0,
                    actor_term: Callable[[torch.Tensor, torch.Tensor], torch.Tensor] | None
                    = None) -> dict[str, float]:
    """``SACAgent.update``'s losses and steps, with autograd taking the gradients."""
    params, gamma = agent.params, agent.params.agent.gamma
    xt, a, next_xt, r = (torch.as_tensor(v, dtype=torch.float32) for v in
                         (x, action, next_x, reward))
    alpha = agent.alpha
    with torch.no_grad():
        next_a, next_logp = agent.actor(next_xt)
        next_q = agent.critic_target(torch.cat([next_xt, next_a], -1)).min(0).values
        not_done = 1.0 if done is None else 1.0 - torch.as_tensor(done, dtype=torch.float32)
        target = r + gamma * not_done * (next_q - alpha * next_logp)
        if params.target_clip is not None:
            target = target.clamp(*params.target_clip)
    critic_loss = (agent.critic(torch.cat([xt, a], -1)) - target).pow(2).mean(1).sum()
    agent.critic_opt.zero_grad()
    critic_loss.backward()
    agent.critic_opt.step()
    pi_a, logp = agent.actor(xt)
    agent.critic.requires_grad_(False)  # the actor's loss steps the actor only
    pi_q = agent.critic(torch.cat([xt, pi_a], -1)).min(0).values
    agent.critic.requires_grad_(True)
    actor_loss = (alpha * logp - pi_q).mean()
    if bc is not None:
        demo_x, demo_a = (torch.as_tensor(v, dtype=torch.float32) for v in bc)
        mean_a, _ = agent.actor(demo_x, deterministic=True)
        actor_loss = actor_loss + bc_weight * (mean_a - demo_a).pow(2).sum(-1).mean()
    if actor_term is not None:
        actor_loss = actor_loss + actor_term(xt, pi_a)
    agent.actor_opt.zero_grad()
    actor_loss.backward()
    agent.actor_opt.step()
    if params.learn_alpha:
        alpha_loss = -(agent.log_alpha * (logp.detach() + agent.target_entropy)).mean()
        agent.alpha_opt.zero_grad()
        alpha_loss.backward()
        agent.alpha_opt.step()
    with torch.no_grad():
        for t, s in zip(agent.critic_target.parameters(), agent.critic.parameters()):
            t.lerp_(s, params.agent.tau)
    return {"critic_loss": critic_loss.item(), "actor_loss": actor_loss.item()}


def time_both(hidden: int, layers: int, batch: int, updates: int,
              in_dim: int = 12, act_dim: int = 2) -> dict[str, Any]:
    """Times ``updates`` steps of each form, alternating, after 20 untimed ones each."""
    cfg = AgentConfig(hidden=hidden, layers=layers, batch_size=batch)
    torch.manual_seed(0)
    ours = SACAgent(in_dim, act_dim, cfg.sac_params(target_clip=(-50.0, 0.0)))
    theirs = copy.deepcopy(ours)
    rng = np.random.default_rng(0)
    batches = [(rng.standard_normal((batch, in_dim)).astype(np.float32),
                rng.uniform(-1, 1, (batch, act_dim)).astype(np.float32),
                -rng.uniform(0, 1, batch).astype(np.float32),
                rng.standard_normal((batch, in_dim)).astype(np.float32)) for _ in range(8)]
    written, auto = [], []
    for i in range(20 + updates):
        b = batches[i % len(batches)]
        start = time.perf_counter()
        ours.update(*b)
        mid = time.perf_counter()
        autograd_update(theirs, *b)
        end = time.perf_counter()
        if i >= 20:
            written.append(mid - start)
            auto.append(end - mid)
    w, a = float(np.median(written)), float(np.median(auto))
    return {"hidden": hidden, "layers": layers, "batch": batch, "written_ms": 1e3 * w,
            "autograd_ms": 1e3 * a, "ratio": a / w}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default=DEFAULT_SIZES,
                        help=f"hidden x layers : batch, comma-separated (default {DEFAULT_SIZES})")
    parser.add_argument("--updates", type=int, default=200, help="timed updates of each form")
    args = parser.parse_args(argv)
    core = pin_to_one_core()
    torch.use_deterministic_algorithms(True)  # as a run sets it
    print(f"one core ({core}), one torch thread; medians of {args.updates} updates each, "
          "the two forms alternating")
    print(f"{'networks':>10} {'batch':>6} {'written out':>12} {'autograd':>10} {'ratio':>6}")
    for size in args.sizes.split(","):
        shape, batch = size.split(":")
        hidden, layers = shape.split("x")
        r = time_both(int(hidden), int(layers), int(batch), args.updates)
        print(f"{shape:>10} {r['batch']:>6} {r['written_ms']:>9.2f} ms {r['autograd_ms']:>7.2f} "
              f"ms {r['ratio']:>5.2f}x")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
