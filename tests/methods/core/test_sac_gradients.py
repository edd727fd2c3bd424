"""The SAC update's hand-written gradients (methods/core/nets.py) against autograd's.

``autograd_update`` (benchmark/studies/sac_update.py, which also times the two) is the
update as autograd computes it, the suite's update before issue 17. Both agents start alike,
step with plain SGD (so a parameter's change is its gradient, which Adam's first step would
reduce to a sign) and draw the same noise; every parameter must then agree.
"""

import copy

import numpy as np
import pytest
import torch

from benchmark.studies.sac_update import autograd_update, time_both
from methods.core.sac import AgentConfig, SACAgent


def _with_sgd(agent):
    """Plain SGD (lr 0.1) in place of Adam, so a parameter's change is its gradient."""
    agent.actor_opt = torch.optim.SGD(agent.actor.parameters(), lr=0.1)
    agent.critic_opt = torch.optim.SGD(agent.critic.parameters(), lr=0.1)
    agent.alpha_opt = torch.optim.SGD([agent.log_alpha], lr=0.1)
    return agent


def _term(x, pi_a):
    return 0.3 * (pi_a.pow(2).sum(-1) * x[:, 0].tanh()).mean()


CASES = {
    "relu, 2 layers, clipped targets": dict(activation="relu", layers=2, clip=(-5.0, 0.0)),
    "tanh, 1 layer, terminals": dict(activation="tanh", layers=1, done=True),
    "elu, 3 layers, learned temperature": dict(activation="elu", layers=3, learn_alpha=True),
    "relu, imitation term": dict(activation="relu", layers=2, bc=True),
    "relu, an extra actor term": dict(activation="relu", layers=2, term=True),
}


@pytest.mark.parametrize("case", list(CASES))
def test_written_out_gradients_equal_autograds(case):
    c = CASES[case]
    cfg = AgentConfig(hidden=24, layers=c["layers"], activation=c["activation"], alpha=0.2)
    torch.manual_seed(0)
    ours = SACAgent(6, 3, cfg.sac_params(c.get("learn_alpha", False), c.get("clip")))
    with torch.no_grad():  # log-stds above and below the clamp exercise its zero gradient
        ours.actor.body[-1].bias[3:] = torch.tensor([4.0, -8.0, 0.0])
    theirs = copy.deepcopy(ours)
    _with_sgd(ours), _with_sgd(theirs)
    rng = np.random.default_rng(1)
    n = 64
    batch = dict(x=rng.normal(size=(n, 6)), action=rng.uniform(-1, 1, (n, 3)),
                 reward=-rng.uniform(0, 1, n), next_x=rng.normal(size=(n, 6)))
    if c.get("done"):
        batch["done"] = (rng.random(n) < 0.3).astype(np.float32)
    if c.get("bc"):
        batch.update(bc=(rng.normal(size=(16, 6)), rng.uniform(-1, 1, (16, 3))), bc_weight=2.0)
    if c.get("term"):
        batch["actor_term"] = _term
    for step in range(3):
        torch.manual_seed(10 + step)
        got = ours.update(**batch)
        torch.manual_seed(10 + step)
        want = autograd_update(theirs, **batch)
        assert got["critic_loss"] == pytest.approx(want["critic_loss"], rel=1e-5)
        assert got["actor_loss"] == pytest.approx(want["actor_loss"], rel=1e-5, abs=1e-6)
    for (name, p), q in zip(ours.state_dict().items(), theirs.state_dict().values()):
        if name.endswith("_opt"):
            continue
        for key in p if isinstance(p, dict) else [None]:
            a, b = (p, q) if key is None else (p[key], q[key])
            assert torch.allclose(a, b, rtol=1e-4, atol=1e-6), (name, key)


def test_the_clamped_log_std_gets_no_gradient():
    cfg = AgentConfig(hidden=8, layers=1)
    torch.manual_seed(0)
    agent = _with_sgd(SACAgent(3, 2, cfg.sac_params()))
    with torch.no_grad():
        agent.actor.body[-1].weight[2:] = 0.0
        agent.actor.body[-1].bias[2:] = torch.tensor([9.0, -9.0])  # both outside [-5, 2]
    before = agent.actor.body[-1].weight[2:].clone()
    rng = np.random.default_rng(0)
    agent.update(rng.normal(size=(32, 3)), rng.uniform(-1, 1, (32, 2)), -np.ones(32),
                 rng.normal(size=(32, 3)))
    assert torch.equal(agent.actor.body[-1].weight[2:], before)


def test_the_timing_study_times_both_forms():
    r = time_both(hidden=8, layers=1, batch=16, updates=3)
    assert r["written_ms"] > 0 and r["autograd_ms"] > 0
    assert r["ratio"] == pytest.approx(r["autograd_ms"] / r["written_ms"])
