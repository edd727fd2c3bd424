"""Unit tests of the shared RL pieces in methods/core/."""

import ast
import dataclasses
import inspect
import textwrap

import numpy as np
import pytest
import torch

from methods import METHODS
from methods.core.buffers import EpisodeBuffer
from methods.core.hierarchy import TwoLevelConfig
from methods.core.nets import SquashedGaussianActor, TwinQ
from methods.core.normalizer import Normalizer
from methods.core.reward_synthesis import FeedbackConfig
from methods.core.sac import AgentConfig, DemoTerm, SACAgent, polyak_update
from methods.core.schedule import due_updates


def _filled_buffer(episodes=5, horizon=10):
    buf = EpisodeBuffer(episodes, horizon, obs_dim=2, goal_dim=2, act_dim=1)
    for e in range(episodes):
        achieved = np.stack([np.full(horizon + 1, e), np.arange(horizon + 1)], 1)
        buf.add_episode(achieved.astype(np.float32), achieved, np.full((horizon, 2), -1.0),
                        np.zeros((horizon, 1)))
    return buf


def test_future_relabelling_uses_a_later_state_of_the_same_episode():
    buf = _filled_buffer()
    batch = buf.sample(4096, np.random.default_rng(0), future_p=0.8)
    assert 0.75 < batch.relabelled.mean() < 0.85
    relabelled = batch.relabelled
    episode, step = batch.obs[:, 0], batch.obs[:, 1]
    assert np.all(batch.goal[relabelled, 0] == episode[relabelled])  # same episode
    assert np.all(batch.goal[relabelled, 1] > step[relabelled])  # strictly later in it
    assert np.all(batch.goal[~relabelled] == -1.0)  # the others keep the episode's goal
    assert np.all(batch.next_achieved[:, 1] == step + 1)


def test_buffer_is_a_ring_and_round_trips():
    buf = _filled_buffer(episodes=3)
    buf.add_episode(np.zeros((11, 2)), np.zeros((11, 2)), np.zeros((10, 2)), np.zeros((10, 1)))
    assert buf.size == 3 and buf.next_slot == 1 and buf.obs[0].sum() == 0
    copy = EpisodeBuffer(3, 10, 2, 2, 1)
    copy.load_state_dict(buf.state_dict())
    a = buf.sample(64, np.random.default_rng(1), 0.5)
    b = copy.sample(64, np.random.default_rng(1), 0.5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))


def test_normalizer_clips_and_standardises():
    norm = Normalizer(2, obs_clip=200.0, norm_clip=5.0, eps=0.01)
    data = np.random.default_rng(0).normal([3.0, -1.0], [2.0, 0.5], size=(10_000, 2))
    norm.update(data)
    assert np.allclose(norm.mean, [3.0, -1.0], atol=0.05)
    assert np.allclose(norm.std, [2.0, 0.5], atol=0.05)
    assert norm(np.array([1e6, -1e6])).tolist() == [5.0, -5.0]


def test_twin_q_members_are_independent_networks():
    q = TwinQ(in_dim=4, hidden=8, layers=2, activation="relu")
    x = torch.randn(5, 4)
    out = q(x)
    assert out.shape == (2, 5)
    assert not torch.allclose(out[0], out[1])
    out[0].sum().backward()  # the first critic's loss leaves the second's weights untouched
    first_layer = q.net[0].weight.grad
    assert first_layer[0].abs().sum() > 0 and first_layer[1].abs().sum() == 0


def test_squashed_actor_log_prob_matches_a_numerical_density():
    torch.manual_seed(0)
    actor = SquashedGaussianActor(3, 1, 16, 1, "tanh")
    x = torch.randn(1, 3).expand(200_000, 3)
    with torch.no_grad():
        action, logp = actor(x)
    hist, edges = np.histogram(action.numpy().ravel(), bins=50, range=(-0.98, 0.98))
    centres = torch.tensor((edges[:-1] + edges[1:]) / 2, dtype=torch.float32)
    # Density implied by the log-probs at the sampled points, binned, vs the histogram.
    density = hist / (len(action) * (edges[1] - edges[0]))
    order = torch.argsort(action.ravel())
    implied = np.interp(centres.numpy(), action.ravel()[order].numpy(),
                        logp.detach()[order].exp().numpy())
    mask = density > 0.2
    assert np.allclose(implied[mask], density[mask], rtol=0.1)


def test_acting_draws_the_same_action_as_the_sample_with_its_log_prob():
    # The acting path skips the log-density; its action must be the same draw.
    actor = SquashedGaussianActor(3, 2, 16, 1, "relu")
    x = torch.randn(5, 3)
    with torch.no_grad():
        torch.manual_seed(1)
        acted, none = actor(x, with_log_prob=False)
        torch.manual_seed(1)
        sampled, logp = actor(x)
    assert none is None and logp is not None
    assert torch.equal(acted, sampled)


def test_sac_update_reduces_the_critic_error_and_polyak_moves_targets():
    torch.manual_seed(0)
    agent = SACAgent(4, 2, AgentConfig(hidden=32, layers=2, tau=0.5).sac_params())
    rng = np.random.default_rng(0)
    x, a = rng.normal(size=(256, 4)), rng.uniform(-1, 1, (256, 2))
    reward = -np.ones(256)
    before = [p.clone() for p in agent.critic_target.parameters()]
    losses = [agent.update(x, a, reward, x, done=np.ones(256))["critic_loss"] for _ in range(200)]
    assert losses[-1] < 0.05 * losses[0]  # done=1: the target is the reward itself
    assert any(not torch.equal(b, p) for b, p in zip(before, agent.critic_target.parameters()))
    target, source = torch.nn.Linear(2, 2), torch.nn.Linear(2, 2)
    expected = 0.75 * target.weight.detach() + 0.25 * source.weight.detach()
    polyak_update(target, source, 0.25)
    assert torch.allclose(target.weight, expected)


def test_the_cloning_term_pulls_the_actor_to_the_demonstration_and_terms_reach_the_actor():
    torch.manual_seed(0)
    agent = SACAgent(4, 2, AgentConfig(hidden=32, layers=2).sac_params(learn_alpha=True))
    rng = np.random.default_rng(0)
    x, a = rng.normal(size=(64, 4)), rng.uniform(-1, 1, (64, 2))
    demo_x, demo_a = rng.normal(size=(16, 4)), np.full((16, 2), 0.5)
    gap = lambda: float(np.abs(agent.act(demo_x, True) - demo_a).mean())  # noqa: E731
    first = gap()
    critic_before = [p.clone() for p in agent.critic.parameters()]
    out = {}
    for _ in range(100):
        out = agent.update(x, a, np.zeros(64), x, demo=DemoTerm(demo_x, demo_a, 10.0, False),
                           actor_term=lambda xt, pi_a: 0.1 * pi_a.pow(2).mean())
    assert gap() < 0.25 * first  # the cloning term dominates at weight 10
    assert {"critic_loss", "actor_loss", "actor_term", "alpha"} <= set(out)
    assert out["alpha"] != 0.05  # the temperature was learned
    assert any(not torch.equal(b, p) for b, p in zip(critic_before, agent.critic.parameters()))
    assert all(p.requires_grad for p in agent.critic.parameters())  # unfrozen after the actor


def test_due_updates_repeats_the_learners_old_float_arithmetic():
    # Stored runs replay only if the debt sees the same float operations as the loops the
    # learners had: add steps * ratio, then subtract 1.0 per step paid, while ready.
    def old_loop(debt, steps, ratio, ready):
        debt += steps * ratio
        due = 0
        while debt >= 1.0 and ready:
            debt -= 1.0
            due += 1
        return due, debt

    rng = np.random.default_rng(0)
    for ratio in (0.1, 0.25, 1.0, 1 / 3, 2.5):
        old = new = 0.0
        for i in range(200):
            steps, ready = int(rng.integers(1, 60)), i > 3
            due, new = due_updates(new, steps, ratio, ready)
            old_due, old = old_loop(old, steps, ratio, ready)
            assert due == old_due and new == old
    assert due_updates(0.0, 10, 0.25, ready=False) == (0, 2.5)  # warming up: it only grows


def _field_docs(cls: type) -> dict[str, str]:
    """Returns the docstring under each field declared in ``cls``'s own body."""
    body = ast.parse(textwrap.dedent(inspect.getsource(cls))).body[0].body
    return {stmt.target.id: nxt.value.value for stmt, nxt in zip(body, body[1:])
            if isinstance(stmt, ast.AnnAssign) and isinstance(nxt, ast.Expr)
            and isinstance(nxt.value, ast.Constant) and isinstance(nxt.value.value, str)}


@pytest.mark.parametrize("cls", [*(METHODS.get(m).Config for m in METHODS.names()),
                                 AgentConfig, TwoLevelConfig, FeedbackConfig],
                         ids=lambda c: c.__name__)
def test_every_config_documents_every_field_it_declares(cls):
    assert set(_field_docs(cls)) == {f.name for f in dataclasses.fields(cls)}


@pytest.mark.parametrize("method", METHODS.names())
def test_a_method_config_names_shared_fields_only_through_its_parts(method):
    # One fact, one place: no method repeats a field of a part it uses beside the part.
    config = METHODS.get(method).Config
    own = {f.name for f in dataclasses.fields(config)}
    for part in (AgentConfig, TwoLevelConfig, FeedbackConfig):
        shared = {f.name for f in dataclasses.fields(part)}
        has_part = any(f.type in (part, part.__name__) for f in dataclasses.fields(config))
        assert not has_part or not (own & shared), (method, own & shared)
