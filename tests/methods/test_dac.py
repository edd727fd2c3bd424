"""DAC: the absorbing-state wrapper, the discriminator's reward, deployment and a smoke run."""

import numpy as np
import pytest
import torch

from benchmark.floor.context import RunContext
from benchmark.floor.runlog import RunLog
from benchmark.harness.config import flat_config, load_profile, resolve
from benchmark.harness.runner import RunSpec, execute, plan
from envs.base import get_task
from methods.core.demos import DemoConfig, demo_seeds
from methods.dac import DAC, AbsorbingBuffer, DACConfig

pytestmark = pytest.mark.usefixtures("isolated_fm_cache")


@pytest.fixture(autouse=True)
def _one_thread():
    # As the harness runs methods (run.torch_threads = 1): small nets are many times slower
    # with threads contending on a loaded 2-core machine.
    threads = torch.get_num_threads()
    torch.set_num_threads(1)
    yield
    torch.set_num_threads(threads)


def _episode(steps, obs_dim=3, goal_dim=2, act_dim=2):
    obs = np.arange((steps + 1) * obs_dim, dtype=float).reshape(steps + 1, obs_dim) + 1.0
    goal = np.full((steps, goal_dim), 7.0)
    action = np.full((steps, act_dim), 0.5)
    return obs, goal, action


def _flags(batch):
    return batch.obs[:, -1], batch.next_obs[:, -1]


def test_a_termination_stores_one_step_into_absorbing_and_one_self_loop():
    buf = AbsorbingBuffer(episodes=4, horizon=8, obs_dim=3, goal_dim=2, act_dim=2)
    buf.add_episode(*_episode(5), terminated=True)
    assert buf.transitions == 5 + 2
    ep = buf.episode(0)
    flag, next_flag = _flags(ep)
    assert int(((flag == 1) & (next_flag == 1)).sum()) == 1  # the self-loop
    assert int(((flag == 0) & (next_flag == 1)).sum()) == 1  # the step into absorbing
    assert flag[:6].tolist() == [0] * 6 and next_flag[5:].tolist() == [1, 1]
    # The last real state steps into the absorbing state: zeros with indicator 1, zero action.
    assert np.array_equal(ep.obs[5, :-1], _episode(5)[0][-1])
    assert np.array_equal(ep.next_obs[5], [0, 0, 0, 1]) and np.array_equal(ep.obs[6], [0, 0, 0, 1])
    assert not ep.action[5:].any() and (ep.action[:5] == 0.5).all()
    assert (ep.goal == 7.0).all()


def test_a_truncation_stores_its_steps_only_and_sampling_stays_in_them():
    buf = AbsorbingBuffer(episodes=4, horizon=8, obs_dim=3, goal_dim=2, act_dim=2)
    buf.add_episode(*_episode(5), terminated=False)
    assert buf.transitions == 5
    flag, next_flag = _flags(buf.episode(0))
    assert not flag.any() and not next_flag.any()
    # Stored over a terminated episode's slot (capacity 1): no absorbing row survives.
    ring = AbsorbingBuffer(episodes=1, horizon=8, obs_dim=3, goal_dim=2, act_dim=2)
    ring.add_episode(*_episode(5), terminated=True)
    ring.add_episode(*_episode(5), terminated=False)
    assert ring.transitions == 5
    b = ring.sample(500, np.random.default_rng(0))
    assert not b.obs[:, -1].any() and not b.next_obs[:, -1].any()
    assert np.array_equal(b.next_obs[:, 0] - b.obs[:, 0], np.full(500, 3.0))  # consecutive


def test_sampling_is_uniform_over_transitions_not_episodes():
    buf = AbsorbingBuffer(episodes=4, horizon=8, obs_dim=3, goal_dim=2, act_dim=2)
    obs, goal, action = _episode(1)
    buf.add_episode(obs - 100.0, goal, action, terminated=False)  # 1 transition
    buf.add_episode(*_episode(5), terminated=True)  # 7 transitions, the last a self-loop
    b = buf.sample(8000, np.random.default_rng(0))
    # Each of the 8 transitions is drawn 1/8 of the time; drawing an episode first would
    # give the short episode's single transition 1/2 and the self-loop 1/14.
    assert 0.1 < np.mean(b.obs[:, 0] < 0) < 0.15
    assert 0.1 < np.mean(b.obs[:, -1] == 1) < 0.15


def test_add_episode_rejects_inconsistent_lengths():
    buf = AbsorbingBuffer(episodes=2, horizon=4, obs_dim=3, goal_dim=2, act_dim=2)
    with pytest.raises(ValueError, match="T\\+1 observations"):
        buf.add_episode(*_episode(5), terminated=False)
    obs, goal, action = _episode(3)
    with pytest.raises(ValueError, match="T\\+1 observations"):
        buf.add_episode(obs[:-1], goal, action, terminated=False)


def _dac(tmp_path, task="reach", **kw):
    cfg = flat_config(DACConfig, hidden=32, layers=2, batch_size=64, warmup_episodes=1, **kw)
    log = RunLog(tmp_path)
    log.open(None)
    return DAC(get_task(task), cfg, RunContext(0, tmp_path, log))


def test_the_demonstration_is_the_expert_data(tmp_path):
    method = _dac(tmp_path)
    assert method.expert.size == 1 and method.expert.transitions == 50  # no termination
    ep = method.expert.episode(0)
    assert not ep.obs[:, -1].any()
    assert np.abs(ep.action).max() > 0  # the scripted policy's actions, not zeros


def test_the_reward_is_the_current_discriminators_and_favours_the_expert(tmp_path):
    method = _dac(tmp_path)
    method._rollout()  # a warm-up episode: uniform random actions
    policy = method.buffer.sample(256, np.random.default_rng(1))
    expert = method.expert.sample(256, np.random.default_rng(1))
    before = method.reward(policy)
    assert np.array_equal(before, method.reward(policy))  # no hidden randomness
    for _ in range(200):
        method._disc_step()
    after = method.reward(policy)
    assert not np.allclose(before, after, atol=1e-3)
    assert method.reward(expert).mean() > after.mean() + 1.0
    # The SAC step uses the discriminator's reward of its batch, not a stored one.
    assert method._sac_step()["disc_reward"] < 0


def test_grad_penalty_is_a_config_field_that_reaches_the_discriminator(tmp_path):
    assert DACConfig().grad_penalty == 10.0
    assert _dac(tmp_path, grad_penalty=0.0).disc.grad_penalty == 0.0
    with pytest.raises(ValueError, match="grad_penalty"):
        DACConfig(grad_penalty=-1.0)
    with pytest.raises(ValueError, match="demos.episodes"):
        DACConfig(demos=DemoConfig(episodes=0))
    with pytest.raises(ValueError, match="demos.relabel"):
        DACConfig(demos=DemoConfig(episodes=1, relabel=True))


def test_a_profile_that_sets_other_demo_fields_keeps_dacs_one_demonstration():
    # The part starts from DAC's own default (one demonstration, no cloning loss), not from
    # DemoConfig's class defaults (none, weight 1).
    cfg = flat_config(DACConfig, reset_p=0.5)
    assert (cfg.demos.episodes, cfg.demos.bc_weight, cfg.demos.reset_p) == (1, 0.0, 0.5)
    assert resolve(load_profile("paper"), "bin", "dac").method.demos.episodes == 1
    assert resolve(load_profile("paper"), "pick_place", "dac").method.demos.bc_weight == 0.0


def test_dac_takes_the_demos_part_as_the_flat_learner_does(tmp_path):
    """Demonstrations from the shared stream (never an evaluation seed), episodes that start
    along one, expert rows in SAC's batch and a Q-filtered cloning loss on them."""
    method = _dac(tmp_path, task="pick_place", episodes=2, reset_p=1.0, in_critic=True,
                  bc_weight=1.0, q_filter=True, batch_share=0.25)
    env = method.task.make_env()
    for seed, demo in zip(demo_seeds(method.ctx, 2), method.demos.played, strict=True):
        assert np.array_equal(env.reset(seed=seed)[0]["observation"], demo.obs[0])
    env.close()
    assert method.expert.size == 2
    played = np.concatenate([d.obs[:-1] for d in method.demos.played])
    method._rollout()  # reset_p 1: it starts from a state along a demonstration
    first = method.buffer.episode(0).obs[0, :-1]
    assert np.any(np.all(np.isclose(played, first, atol=1e-6), axis=1))
    method._rollout()
    seen = {}
    update = method.agent.update

    def spy(x, action, reward, next_x, done=None, demo=None, actor_term=None):
        seen.update(rows=len(x), rewards=len(reward), demo=demo)
        return update(x, action, reward, next_x, done, demo, actor_term)

    method.agent.update = spy
    out = method._sac_step()
    assert seen["rows"] == seen["rewards"] == 64 + 16  # a quarter of a batch of expert rows
    assert seen["demo"] is not None and seen["demo"].q_filter and len(seen["demo"].x) == 16
    assert 0.0 <= out["bc_kept"] <= 1.0


def test_learn_takes_one_discriminator_and_one_sac_step_per_env_step(tmp_path):
    method = _dac(tmp_path, disc_updates=2.0)
    calls = {"disc": 0, "sac": 0}
    disc_step, sac_step = method._disc_step, method._sac_step

    def count(name, step):
        def wrapped():
            calls[name] += 1
            return step()
        return wrapped

    method._disc_step, method._sac_step = count("disc", disc_step), count("sac", sac_step)
    method.learn(100)  # two reach episodes of 50 steps, the first a warm-up
    assert calls == {"disc": 200, "sac": 100}


def test_act_and_the_deployed_policy_agree_on_real_states(tmp_path):
    method = _dac(tmp_path)
    method.learn(100)
    env = method.task.make_env()
    obs, _ = env.reset(seed=5)
    fast = method.deployed()
    fast.reset()
    assert np.abs(fast.act(obs) - method.act(obs)).max() < 1e-4
    assert np.array_equal(method.act(obs), method.act(obs))


def test_dac_smoke_run_finishes_on_pick_place(tmp_path):
    planned = plan(RunSpec("smoke", "pick_place", "dac", 0), tmp_path)
    assert execute(planned)["status"] == "finished"
    rows = (planned.run_dir / "train.csv").read_text()
    for name in ("train/disc_loss", "train/disc_reward", "train/success_rate"):
        assert name in rows
