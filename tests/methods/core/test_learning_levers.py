"""The learners' levers of issue 29: the per-entry reach test, the demonstration batch and
its Q-filter, episodes that start along a demonstration, and exploration that keeps the
fingers."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
import torch

from benchmark.floor.context import RunContext
from benchmark.floor.runlog import RunLog
from envs.base import EVAL_SEED_BASE, SubgoalSpace, get_task
from methods.core.demos import DemoConfig, Demonstrations, demo_seeds, joined
from methods.core.deploy import SubgoalMap
from methods.core.hierarchy import TwoLevelConfig, TwoLevelLearner
from methods.core.sac import AgentConfig, DemoTerm, SACAgent, explore


def _ctx(tmp_path: Path, seed: int = 0) -> RunContext:
    log = RunLog(tmp_path)
    log.open(None)
    return RunContext(seed, tmp_path, log)


def test_the_reach_test_holds_each_entry_to_its_own_tolerance():
    # Metres and radians: 5 cm on the position, 0.1 rad on the angle.
    space = SubgoalSpace((0, 1), (0.0, -1.0), (1.0, 1.0), tolerance=(0.05, 0.1),
                         units=("m", "rad"))
    per_entry = SubgoalMap(space)
    goal = np.array([0.5, 0.0])
    assert per_entry.reached(np.array([0.54, 0.09]), goal)  # each entry within its own
    assert not per_entry.reached(np.array([0.56, 0.0]), goal)  # the metre entry misses
    assert not per_entry.reached(np.array([0.5, 0.11]), goal)  # the radian entry misses
    assert per_entry.gap(np.array([0.5, 0.05]), goal) == pytest.approx(0.5)
    # The paper's test: one Euclidean distance over all entries.
    paper = SubgoalMap(space, eps=0.05)
    assert not paper.reached(np.array([0.54, 0.09]), goal)
    assert paper.reached(np.array([0.53, 0.03]), goal)
    batch = per_entry.reached(np.array([[0.54, 0.09], [0.56, 0.0]]), np.array([goal, goal]))
    assert batch.tolist() == [True, False]
    with pytest.raises(ValueError, match="tolerance"):
        SubgoalSpace((0, 1), (0.0, 0.0), (1.0, 1.0), tolerance=(0.05,))


def test_demonstrations_avoid_evaluation_seeds_and_fill_their_share_of_a_batch(tmp_path):
    task = get_task("pick_place")
    ctx = _ctx(tmp_path)
    seeds = demo_seeds(ctx, 3)
    assert len(set(seeds)) == 3
    assert not any(EVAL_SEED_BASE <= s < 2 * EVAL_SEED_BASE for s in seeds)
    env = task.make_env()
    cfg = DemoConfig(episodes=2, batch_share=0.25)
    demos = Demonstrations(task, cfg, ctx, env, lambda d: (d.achieved, d.goal))
    assert demos.successes == 2  # the scripted demo solves its episodes
    rng = np.random.default_rng(0)
    sample = demos.sample(64, rng, future_p=1.0)
    d = sample.batch
    assert np.array_equal(sample.label, d.action)  # clean demonstrations clone what they did
    assert len(d.obs) == 16  # a quarter of a 64-transition batch
    assert not d.relabelled.any()  # relabel = false: the demonstrated goals as played
    demo_obs = np.concatenate([p.obs for p in demos.played]).astype(np.float32)
    assert all((demo_obs == row).all(1).any() for row in d.obs)  # rows are demonstrated
    relabelled = Demonstrations(task, DemoConfig(episodes=1, relabel=True), ctx, env,
                                lambda p: (p.achieved, p.goal)).sample(256, rng, 0.8).batch
    assert 0.6 < relabelled.relabelled.mean() < 0.95  # hindsight goals at future_p
    both = joined(d, d)
    assert len(both.obs) == 32 and np.array_equal(both.action[16:], d.action)
    env.close()


def test_noisy_demonstrations_execute_noise_and_clone_the_scripted_action(tmp_path):
    task = get_task("pick_place")
    env = task.make_env()
    demos = Demonstrations(task, DemoConfig(episodes=2, noise=0.3), _ctx(tmp_path), env,
                           lambda d: (d.achieved, d.goal))
    played = demos.played[0]
    scripted = np.array([task.demo_policy({"observation": o, "achieved_goal": a,
                                           "desired_goal": g})
                         for o, a, g in zip(played.obs, played.achieved, played.goal)])
    assert np.allclose(played.label, scripted, atol=1e-6)  # the label: what the script says
    moved = np.abs(played.action - played.label)
    assert moved.mean() > 0.1 and np.abs(played.action).max() <= 1.0  # executed: clipped noise
    # A sampled row's label is the scripted action at that row's observation.
    sample = demos.sample(256, np.random.default_rng(1), future_p=0.0)
    rows = [(p, t) for p in demos.played for t in range(len(p.action))]
    stored = np.array([p.obs[t] for p, t in rows], dtype=np.float32)
    for obs, action, label in zip(sample.batch.obs, sample.batch.action, sample.label):
        p, t = rows[int(np.flatnonzero((stored == obs).all(1))[0])]
        assert np.array_equal(label, p.label[t])
        assert np.array_equal(action, p.action[t])  # the critic's row: what was executed
    env.close()


def test_the_low_levels_critic_batch_holds_the_demonstrations_with_window_subgoals(tmp_path):
    task = get_task("pick_place")
    agent = AgentConfig(hidden=16, layers=1, batch_size=32, warmup_episodes=0)
    learner = TwoLevelLearner(task, agent, TwoLevelConfig(k=5), _ctx(tmp_path),
                              lambda *b: b[3], demos=DemoConfig(episodes=1, in_critic=True))
    assert learner.demos is not None
    demo = learner.demos.played[0]
    achieved = learner.sub.project(demo.achieved)
    stored = learner.demos.buffer
    # The subgoal of each demonstrated step is the state at the end of its window of k.
    assert np.allclose(stored.goal[0, 0], achieved[5]) and np.allclose(stored.goal[0, 7],
                                                                       achieved[10])
    seen = []
    learner.low.update = lambda x, a, r, nx, demo=None: seen.append((x, demo)) or {  # type: ignore[method-assign]
        "critic_loss": 0.0}
    learner.rollout()
    learner.train(1)
    x, term = seen[0]
    assert len(x) == 32 + 8  # the replayed batch plus a quarter of it from the demonstration
    assert term is not None and np.array_equal(x[32:], term.x)  # cloned rows are the same


def test_demonstrations_teach_the_high_level_windows_that_propose_what_they_reached(tmp_path):
    task = get_task("pick_place")
    agent = AgentConfig(hidden=16, layers=1, batch_size=32, warmup_episodes=0)
    demos = DemoConfig(episodes=1, in_critic=True, high_level=True)
    learner = TwoLevelLearner(task, agent, TwoLevelConfig(k=5), _ctx(tmp_path),
                              lambda *b: b[3], demos=demos)
    assert learner.high_demos is not None and learner.demos is not None
    demo = learner.demos.played[0]
    windows = learner.high_demos
    assert windows.length[0] == len(demo.action)
    achieved = learner.sub.project(demo.achieved)
    origin, reached = achieved[5], achieved[10]  # the second window
    proposed = learner.sub.from_action(windows.action[0, 1], origin)
    # (a block resting a fraction of a millimetre below its nominal height is clipped)
    assert np.allclose(proposed, np.clip(reached, learner.sub.low, learner.sub.high),
                       atol=1e-5)
    seen = []
    learner.high.update = lambda x, a, r, nx, done=None, demo=None, actor_term=None: (  # type: ignore[method-assign]
        seen.append((x, demo)) or {"critic_loss": 0.0})
    learner.rollout()
    learner.train(1)
    x, term = seen[0]
    assert len(x) == 32 + 8 and term is not None and np.array_equal(x[32:], term.x)


class _BowlQ(torch.nn.Module):
    """A stand-in critic: Q(s, a) = -||a - best||^2, the same for both twins."""

    def __init__(self, act_dim: int, best: float) -> None:
        super().__init__()
        self.act_dim, self.best = act_dim, best
        self.scale = torch.nn.Parameter(torch.ones(()))

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        q = -self.scale * (x[..., -self.act_dim:] - self.best).pow(2).sum(-1)
        return torch.stack([q, q])


@pytest.mark.parametrize("best, kept", [(0.9, 1.0), (0.0, 0.0)])
def test_the_q_filter_clones_only_what_the_critic_rates_above_the_actor(best, kept):
    torch.manual_seed(0)
    agent = SACAgent(4, 2, AgentConfig(hidden=16, layers=1).sac_params())
    agent.critic = agent.critic_target = _BowlQ(2, best)  # the actor starts near 0
    rng = np.random.default_rng(0)
    x = rng.normal(size=(32, 4))
    demo = DemoTerm(rng.normal(size=(8, 4)), np.full((8, 2), 0.9), 1.0, True)
    out = agent.update(x, rng.uniform(-1, 1, (32, 2)), np.zeros(32), x, demo=demo)
    assert out["bc_kept"] == kept


def test_random_actions_can_leave_the_fingers_to_the_policy():
    agent = SACAgent(3, 4, AgentConfig(hidden=16, layers=1).sac_params())
    x = np.zeros(3, np.float32)
    for i in range(5):
        torch.manual_seed(i)
        action = explore(agent, x, np.random.default_rng(i), 1.0, 0.0, 4, keep=(3,))
        torch.manual_seed(i)
        policy = agent.act(x, False)
        uniform = np.random.default_rng(i)
        uniform.random()
        arm = uniform.uniform(-1.0, 1.0, 4)
        assert np.allclose(action[:3], arm[:3])  # the arm's entries are uniform
        assert action[3] == np.float32(policy[3])  # the finger is the policy's sample
        assert explore(agent, x, np.random.default_rng(i), 1.0, 0.0, 4)[3] == np.float32(
            arm[3])  # without keep, the finger is drawn too


class _ConstantQ(torch.nn.Module):
    def __init__(self, value: float) -> None:
        super().__init__()
        self.value = value

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return torch.full((2, x.shape[0]), self.value)


@pytest.mark.parametrize("bounded", [True, False])
def test_reward_bounds_keep_a_runaway_target_within_the_returns_rewards_allow(bounded):
    # A target critic gone to 1e6 (the high level's divergence on pick_place): with bounds,
    # rewards in [-2, -1] allow returns in [-2 / (1 - gamma), -1] and the loss stays small.
    torch.manual_seed(0)
    params = AgentConfig(hidden=16, layers=1, gamma=0.98).sac_params(reward_bounds=bounded)
    agent = SACAgent(4, 2, params)
    agent.critic_target = _ConstantQ(1e6)
    rng = np.random.default_rng(0)
    x = rng.normal(size=(32, 4))
    reward = rng.uniform(-2.0, -1.0, 32)
    out = agent.update(x, rng.uniform(-1, 1, (32, 2)), reward, x)
    assert (out["critic_loss"] < 100.0) if bounded else (out["critic_loss"] > 1e11)


@pytest.mark.parametrize("method", ["vgrs", "hier", "sac", "l2r"])
def test_the_paper_profile_keeps_the_papers_setting_of_every_lever(method):
    from benchmark.harness.config import load_profile, resolve

    paper = resolve(load_profile("paper"), "pick_place", method).method
    study = resolve(load_profile("learning"), "pick_place", method).method
    assert paper.demos == DemoConfig(episodes=1)  # one demonstration, cloning alone
    assert paper.agent.random_eps == 0.2 and paper.agent.random_fingers
    assert study.demos.episodes == 20 and study.demos.q_filter and study.demos.reset_p == 0.5
    assert not study.agent.random_fingers and study.agent.random_eps == 0.1
    if hasattr(paper, "two_level"):
        assert (paper.two_level.subgoals, paper.two_level.subgoal_eps) == ("paper", 0.05)
        assert (study.two_level.subgoals, study.two_level.subgoal_eps) == ("paper", 0.05)
        assert study.two_level.high_gamma == 0.8
        assert paper.two_level.high_random_eps == 0.2 and paper.two_level.high_gamma == 0.0


def test_hindsight_actions_propose_what_the_low_level_reached(tmp_path):
    task = get_task("pick_place")
    agent = AgentConfig(hidden=16, layers=1, batch_size=16, warmup_episodes=0)
    learner = TwoLevelLearner(task, agent, TwoLevelConfig(k=5, hindsight_share=1.0),
                              _ctx(tmp_path), lambda *b: b[3])
    learner.rollout()
    h = learner.high_buffer.sample(16, learner.rng, 0.0)
    action, swap = learner.hindsight_actions(h, 1.0)
    assert swap.all()
    reached = np.clip(learner.sub.project(h.next_achieved), learner.sub.low, learner.sub.high)
    proposed = learner.sub.from_action(action, learner.sub.project(h.start_achieved))
    assert np.allclose(proposed, reached, atol=1e-5)
    kept, none = learner.hindsight_actions(h, 0.0)
    assert np.array_equal(kept, h.action) and not none.any()


@pytest.mark.parametrize("name, entries", [("paper", [0, 1, 2]), ("reachable", list(range(6)))])
def test_the_coders_prompt_names_the_subgoal_entries_the_learner_sets(tmp_path, name, entries):
    """The reward program is written for the learner's subgoal space: with the paper's block
    space a subgoal sets the block's entries only, and the prompt says so."""
    from benchmark.floor.fm import FMConfig, FMGateway
    from methods.core.reward_synthesis import RewardSynthesizer

    task = get_task("pick_place")
    asked: list[str] = []
    gateway = FMGateway(FMConfig(), "auto", store=tmp_path / "c", cassettes=tmp_path / "none")
    real = gateway.complete

    def complete(role, messages, *args, **kwargs):
        asked.append(messages[-1]["content"])
        return real(role, messages, *args, **kwargs)

    gateway.complete = complete  # type: ignore[method-assign]
    log = RunLog(tmp_path)
    log.open(None)
    ctx = RunContext(0, tmp_path, log, fm_factory=lambda on_call: gateway)
    synth = RewardSynthesizer(task, ctx, 1, space=task.subgoals(name))
    synth.initial()
    line = next(ln for ln in asked[0].splitlines() if "subgoals set" in ln)
    assert [int(i) for i in re.findall(r"entry (\d+)", line)] == entries
    assert ("other entries hold the state reached" in line) == (name == "paper")
    assert synth.program is not None


def test_the_high_level_discounts_its_windows_by_its_own_gamma(tmp_path):
    task = get_task("pick_place")
    agent = AgentConfig(hidden=16, layers=1, batch_size=16, warmup_episodes=0, gamma=0.98)
    own = TwoLevelLearner(task, agent, TwoLevelConfig(k=5, high_gamma=0.8), _ctx(tmp_path),
                          lambda *b: b[3])
    assert (own.high.params.agent.gamma, own.low.params.agent.gamma) == (0.8, 0.98)
    shared = TwoLevelLearner(task, agent, TwoLevelConfig(k=5), _ctx(tmp_path / "b"),
                             lambda *b: b[3])
    assert shared.high.params.agent.gamma == 0.98
    with pytest.raises(ValueError, match="high_gamma"):
        TwoLevelConfig(high_gamma=1.0)
