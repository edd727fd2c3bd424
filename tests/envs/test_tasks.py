import numpy as np
import pytest
from conftest import contract_tasks
from gymnasium.utils.env_checker import check_env

from envs import TASKS


@pytest.mark.parametrize("name", TASKS.names())
def test_env_passes_gymnasium_check_env(name):
    env = TASKS.get(name).make_env()
    check_env(env.unwrapped, skip_render_check=True)
    env.close()


@pytest.mark.parametrize("name", contract_tasks())
def test_goal_env_observations_and_success_every_step(name):
    task = TASKS.get(name)
    env = task.make_env()
    obs, _ = env.reset(seed=0)
    assert set(obs) == {"observation", "achieved_goal", "desired_goal"}
    for _ in range(task.episode_steps):
        obs, _, term, trunc, info = env.step(env.action_space.sample())
        assert "is_success" in info
        if term or trunc:
            break
    assert trunc or term, "episode must end within episode_steps"
    env.close()


@pytest.mark.parametrize("name", contract_tasks())
def test_scripted_demo_solves_the_task(name):
    from benchmark.harness.evaluation import evaluate

    task = TASKS.get(name)
    result = evaluate(task, task.demo_policy, episodes=10)
    assert result.success_rate >= 0.9


def test_eval_seeds_are_fixed_and_distinct():
    task = TASKS.get("reach")
    assert task.eval_seeds(5) == task.eval_seeds(5)
    assert len(set(task.eval_seeds(5))) == 5
    assert np.all(np.array(task.eval_seeds(3)) >= 1_000_000)


@pytest.mark.parametrize("name", contract_tasks())
def test_same_seed_same_actions_same_observations(name):
    task = TASKS.get(name)
    runs = []
    for _ in range(2):
        env = task.make_env()
        rng = np.random.default_rng(7)
        obs, _ = env.reset(seed=123)
        seq = [np.concatenate([np.ravel(v) for v in obs.values()])]
        for _ in range(20):
            action = rng.uniform(env.action_space.low, env.action_space.high)
            obs, *_ = env.step(action.astype(env.action_space.dtype))
            seq.append(np.concatenate([np.ravel(v) for v in obs.values()]))
        runs.append(np.array(seq))
        env.close()
    assert np.array_equal(runs[0], runs[1])
