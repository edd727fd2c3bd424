"""Deployment without PyTorch (methods/core/deploy.py) and the ``rsbench latency`` command."""

import json
import os

import numpy as np
import pytest
import torch

from benchmark.cli.main import main
from benchmark.harness.runner import RunSpec, execute, plan
from methods.core.deploy import NumpyActor
from methods.core.nets import SquashedGaussianActor
from methods.core.normalizer import Normalizer

pytestmark = pytest.mark.usefixtures("isolated_fm_cache")


@pytest.fixture(autouse=True)
def _keep_affinity():
    # The command pins its process to one CPU; give the test process its CPUs back.
    cpus = os.sched_getaffinity(0)
    threads = torch.get_num_threads()
    yield
    os.sched_setaffinity(0, cpus)
    torch.set_num_threads(threads)


@pytest.mark.parametrize("activation", ["relu", "tanh", "elu"])
def test_numpy_actor_equals_the_torch_actor_with_normalisation_and_clipping(activation):
    rng = np.random.default_rng(0)
    torch.manual_seed(0)
    actor = SquashedGaussianActor(7, 3, 32, 2, activation)
    norms = [Normalizer(4), Normalizer(3, norm_clip=2.0)]
    norms[0].update(rng.normal(3.0, 2.0, (50, 4)))
    norms[1].update(rng.normal(-1.0, 0.1, (50, 3)))
    fast = NumpyActor(actor, norms)
    # Inputs far outside the statistics exercise both clips (obs clip and norm clip).
    x = np.concatenate([rng.normal(3.0, 20.0, (200, 4)), rng.normal(-1.0, 1.0, (200, 3))], 1)
    x[0, 0] = 1e6
    normed = np.concatenate([norms[0](x[:, :4]), norms[1](x[:, 4:])], 1)
    with torch.no_grad():
        want = actor(torch.as_tensor(normed, dtype=torch.float32), deterministic=True)[0]
    got = np.array([fast(row) for row in x])
    assert np.abs(got - want.numpy()).max() < 1e-5


def _trained_run(tmp_path, method):
    planned = plan(RunSpec("smoke", "reach", method, 0), tmp_path)
    execute(planned)
    return planned.run_dir


@pytest.mark.parametrize("method", ["sac", "hier"])
def test_latency_times_both_forms_and_they_act_alike(tmp_path, method, capsys):
    run_dir = _trained_run(tmp_path, method)
    assert main(["latency", "--run", str(run_dir), "--calls", "400", "--episodes", "2"]) == 0
    record = json.loads((run_dir / "latency.json").read_text())
    assert record["method"] == method and record["observations"] == 2 * 50
    assert record["max_action_difference"] < 1e-4
    for form in ("torch", "numpy"):
        assert record[form]["calls"] == 400
        assert 0 < record[form]["median_us"] <= record[form]["p99_us"]
    assert "numpy/torch" in capsys.readouterr().out


def test_two_level_deployment_keeps_each_subgoal_for_k_steps(tmp_path):
    from benchmark.harness.latency import load_trained

    method, task, _ = load_trained(_trained_run(tmp_path, "vgrs"))
    fast = method.deployed()
    env = task.make_env()
    obs, _ = env.reset(seed=3)
    fast.reset()
    subgoals = []
    for _ in range(2 * method.cfg.two_level.k + 1):
        fast.act(obs)
        subgoals.append(fast.subgoal.copy())
        obs, *_ = env.step(env.action_space.sample())
    k = method.cfg.two_level.k
    assert all(np.array_equal(subgoals[0], s) for s in subgoals[:k])
    assert not np.array_equal(subgoals[k - 1], subgoals[k])  # a new one after k calls


def test_latency_refuses_folders_without_a_checkpoint(tmp_path, capsys):
    run_dir = _trained_run(tmp_path, "sac")
    (run_dir / "checkpoint.pt").unlink()
    assert main(["latency", "--run", str(run_dir)]) == 1
    assert "no run folder with a checkpoint" in capsys.readouterr().err


@pytest.mark.parametrize("method, role", [("cap", "policy"), ("direct_vlm", "planner")])
def test_models_in_the_loop_are_reported_from_the_latencies_their_run_recorded(tmp_path, capsys,
                                                                                method, role):
    from benchmark.harness.latency import measure_run

    planned = plan(RunSpec("smoke", "reach", method, 0, ("run.eval_episodes=1",)), tmp_path)
    execute(planned)
    # Measured from the run folder alone: a committed run has no checkpoint.
    (planned.run_dir / "checkpoint.pt").unlink()
    events = [json.loads(x) for x in (planned.run_dir / "events.jsonl").read_text().splitlines()]
    recorded = [e["latency_s"] for e in events if e["kind"] == "fm_call"]
    record = measure_run(planned.run_dir)
    calls = record["model_calls"]
    assert calls["calls"] == len(recorded) and calls["role"] == role
    assert calls["median_us"] == pytest.approx(np.median(recorded) * 1e6)
    # A policy is called every step, a planner every k steps (its two-level config's k).
    config = json.loads((planned.run_dir / "manifest.json").read_text())["config"]["method"]
    expected = 1 if role == "policy" else config["two_level"]["k"]
    assert expected > 1 or role == "policy"
    assert calls["steps_per_call"] == expected and calls["standin"] is True
    assert calls["control_hz"] == pytest.approx(expected * calls["median_hz"])
    assert "torch" not in record  # a model in the loop is not timed through the cache
    assert main(["latency", "--run", str(planned.run_dir)]) == 0
    assert "offline stand-in: no model inference" in capsys.readouterr().out


def test_the_vla_study_times_the_model_and_writes_its_record(tmp_path, monkeypatch, capsys):
    from benchmark.studies import vla_latency

    # The same architecture at toy width, so the test takes milliseconds, not seconds.
    tiny = {"image": 32, "patch": 16, "vision_layers": 1, "vision_width": 8, "vision_heads": 2,
            "vision_mlp": 16, "visual_tokens": 1, "text_tokens": 2, "lm_layers": 1,
            "lm_width": 8, "lm_heads": 2, "lm_mlp": 16, "expert_layers": 1, "expert_width": 8,
            "expert_heads": 2, "expert_mlp": 16, "chunk": 5, "flow_steps": 2}
    monkeypatch.setattr(vla_latency, "VLA_DIMS", tiny)
    out = tmp_path / "latency" / "vla.json"
    assert vla_latency.main(["--calls", "2", "--out", str(out)]) == 0
    record = json.loads(out.read_text())
    assert record["calls"] == 2 and record["chunk_actions"] == 5 and record["dims"] == tiny
    assert record["machine"]["cores"] >= 1 and record["parameters"] > 0
    assert f"one forward = a chunk of 5 actions) -> {out}" in capsys.readouterr().out


def test_the_latency_command_no_longer_times_the_vla(capsys):
    with pytest.raises(SystemExit):
        main(["latency", "--run", ".", "--vla"])
    assert "unrecognized arguments: --vla" in capsys.readouterr().err
