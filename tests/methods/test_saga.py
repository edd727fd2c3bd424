"""SAGA: the subgoal discriminator, the adversarial term on the high level, and a smoke run."""

import numpy as np
import pytest
import torch

from benchmark.floor.context import RunContext
from benchmark.harness.config import flat_config
from benchmark.harness.runner import RunSpec, execute, plan
from envs.base import get_task
from methods.saga import SAGA, SAGAConfig

pytestmark = pytest.mark.usefixtures("isolated_fm_cache")


@pytest.fixture(autouse=True)
def _one_thread():
    # As the harness runs methods (run.torch_threads = 1): small nets are many times slower
    # with threads contending on a loaded 2-core machine.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


class _Log:
    """Collects ctx.log rows (the RunLog interface the context uses)."""

    def __init__(self):
        self.rows = []

    def train_row(self, step, name, value):
        self.rows.append((step, name, value))


def _saga(tmp_path, task="maze", episodes=2, seed=0, log=None, **fields):
    """A SAGA method with small nets whose high buffer holds ``episodes`` random episodes."""
    torch.manual_seed(0)  # the same initial networks for every call
    values = dict(hidden=64, layers=2, batch_size=128, warmup_episodes=10) | fields
    config = flat_config(SAGAConfig, **values)
    method = SAGA(get_task(task), config, RunContext(seed, tmp_path, log=log))
    for _ in range(episodes):  # inside warm-up: uniform actions at both levels
        method.learner.rollout()
    return method


def _accuracy(method, batch=512):
    positive, negative = method.discriminator_batch(batch)
    hits = ((method.disc.prob_positive(positive) > 0.5).mean()
            + (method.disc.prob_positive(negative) < 0.5).mean())
    return 0.5 * float(hits)


def _pin_high_proposals(method, value=2.0):
    """Makes the high actor propose tanh(value) in every entry, with almost no spread."""
    last, dim = method.learner.high.actor.body[-1], method.learner.sub.dim
    with torch.no_grad():
        last.weight.zero_()
        last.bias[:dim] = value
        last.bias[dim:] = -4.0  # log-std


def test_negatives_are_the_actors_sampled_proposals_from_the_methods_own_generator(tmp_path):
    method = _saga(tmp_path)
    positive, negative = method.discriminator_batch(256)
    dim = method.learner.sub.dim
    # The same windows' high-level inputs on both sides; only the action differs.
    assert np.array_equal(positive[:, :-dim], negative[:, :-dim])
    assert np.abs(positive[:, -dim:]).max() <= 1.0 and np.abs(negative[:, -dim:]).max() <= 1.0
    x = positive[:, :-dim]
    torch_state = torch.get_rng_state()
    state = method.disc_rng.bit_generator.state
    first = method.proposals(x)
    method.disc_rng.bit_generator.state = state
    assert np.array_equal(method.proposals(x), first)  # drawn from disc_rng...
    assert torch.equal(torch.get_rng_state(), torch_state)  # ...not torch's global generator
    mean = method.learner.high.act(x, True)
    assert np.abs(first - mean).mean() > 0.1  # sampled, not the deterministic action
    _pin_high_proposals(method)
    assert np.allclose(method.proposals(x), np.tanh(2.0), atol=0.05)


def test_the_discriminator_separates_reached_subgoals_from_the_actors_proposals(tmp_path):
    # Proposals pinned near +0.96 in every entry, far from where an exploring low level
    # gets in k steps: a few steps of the method's own updates (default disc settings) must
    # tell them apart on held-out windows.
    method = _saga(tmp_path)
    _pin_high_proposals(method)
    assert _accuracy(method) < 0.75
    losses = [method.train_discriminator()["disc_loss"] for _ in range(60)]
    assert np.mean(losses[-10:]) < np.mean(losses[:10])
    assert _accuracy(method) > 0.9


def _trained_discriminator(tmp_path):
    """A discriminator trained on reached subgoals against an untrained actor's proposals."""
    ref = _saga(tmp_path / "ref", adv_weight=0.0, disc_grad_penalty=0.0)
    for _ in range(150):
        ref.train_discriminator()
    assert _accuracy(ref) > 0.85
    x = ref.discriminator_batch(512)[0][:, :-ref.learner.sub.dim]
    return ref.disc.state_dict(), x


def _score_after_high_updates(tmp_path, disc_state, x, adv_weight, updates=30):
    """Mean D(x, pi(x)) of the deterministic high-level actor after high-level updates."""
    method = _saga(tmp_path, adv_weight=adv_weight, disc_grad_penalty=0.0)
    method.disc.load_state_dict(disc_state)
    before = [p.detach().clone() for p in method.disc.net.parameters()]
    torch.manual_seed(1)  # the same actor samples in both runs
    for _ in range(updates):
        method.learner._high_update()
    params = list(method.disc.net.parameters())
    assert all(torch.equal(a, b) for a, b in zip(before, params))  # D is not updated...
    assert all(p.grad is None for p in params)  # ...nor left with accumulated gradients
    assert len(method._adv_terms) == (updates if adv_weight > 0 else 0)
    action = method.learner.high.act(x, True)
    with torch.no_grad():
        return float(method.disc.logits(np.concatenate([x, action], -1)).mean())


def test_the_adversarial_term_moves_proposals_toward_higher_discriminator_scores(tmp_path):
    disc_state, x = _trained_discriminator(tmp_path)
    without = _score_after_high_updates(tmp_path / "a", disc_state, x, adv_weight=0.0)
    with_term = _score_after_high_updates(tmp_path / "b", disc_state, x, adv_weight=10.0)
    assert with_term > without + 0.3


def test_discriminator_steps_start_once_the_buffer_holds_warmup_episodes(tmp_path):
    log = _Log()
    method = _saga(tmp_path, task="reach", episodes=0, log=log, warmup_episodes=2,
                   disc_updates_per_episode=3)
    method.learn(50)  # one reach episode: the buffer holds 1 < 2, no discriminator step
    assert method._disc_stats == [] and method._adv_terms == []
    assert not any(name.startswith("train/disc") for _, name, _ in log.rows)
    method.learn(50)  # the second: 3 discriminator steps, then the high level's updates
    assert len(method._disc_stats) == 3 and method._adv_terms
    logged = {name for _, name, _ in log.rows}
    assert {"train/disc_loss", "train/disc_acc", "train/adv_term"} <= logged


def test_state_dict_restores_the_discriminator_and_its_generator(tmp_path):
    a = _saga(tmp_path / "a", task="reach", episodes=0, log=_Log(), warmup_episodes=1)
    a.learn(100)
    assert a._disc_stats  # the discriminator has been trained
    b = _saga(tmp_path / "b", task="reach", episodes=0, seed=1, log=_Log(), warmup_episodes=1)
    b.load_state_dict(a.state_dict())
    for p, q in zip(a.disc.net.parameters(), b.disc.net.parameters()):
        assert torch.equal(p, q)
    # The next step draws the same batch, noise and interpolation from the restored stream.
    assert a.train_discriminator() == b.train_discriminator()


def test_config_rejects_out_of_range_values():
    for bad in (dict(adv_weight=-1.0), dict(disc_lr=0.0), dict(disc_grad_penalty=-0.1),
                dict(disc_updates_per_episode=0)):
        with pytest.raises(ValueError, match=next(iter(bad))):
            SAGAConfig(**bad)


def test_saga_smoke_run_finishes_and_logs_the_discriminator(tmp_path):
    planned = plan(RunSpec("smoke", "maze", "saga", 0), tmp_path)
    assert execute(planned)["status"] == "finished"
    rows = (planned.run_dir / "train.csv").read_text()
    for name in ("train/disc_loss", "train/disc_acc", "train/adv_term"):
        assert name in rows
