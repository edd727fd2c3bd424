"""Portable numerics: which variables a process is pinned with, and what a mismatch says."""

import os

import pytest

from benchmark.floor import numerics


@pytest.fixture
def fresh_env(monkeypatch):
    """The pinned variables as a user without them has them; restored after the test."""
    for name in (*numerics.PINS, numerics.MODE_ENV, numerics.BEFORE_ENV):
        monkeypatch.delenv(name, raising=False)
    return monkeypatch


@pytest.mark.skipif(not numerics.can_pin(), reason="needs an x86-64 CPU with AVX2 and FMA")
def test_portable_sets_every_pin_and_native_gives_the_users_values_back(fresh_env):
    fresh_env.setenv("ATEN_CPU_CAPABILITY", "default")  # the user's own choice
    numerics.pin_process(True)
    assert {name: os.environ[name] for name in numerics.PINS} == numerics.PINS
    assert os.environ[numerics.MODE_ENV] == "portable"
    numerics.pin_process(False)
    assert os.environ["ATEN_CPU_CAPABILITY"] == "default"
    assert not any(name in os.environ for name in numerics.PINS if name != "ATEN_CPU_CAPABILITY")
    assert os.environ[numerics.MODE_ENV] == "native"


@pytest.mark.skipif(not numerics.can_pin(), reason="needs an x86-64 CPU with AVX2 and FMA")
def test_a_child_of_a_portable_process_gets_the_users_values_when_native(fresh_env):
    numerics.pin_process(True)
    child = numerics.environment_for(False, os.environ)
    # What the child's `rsbench` does first: pin itself, from the environment it was given.
    for name, value in child.items():
        fresh_env.setenv(name, value)
    numerics.pin_process(child[numerics.MODE_ENV] == "portable")
    assert not any(name in os.environ for name in numerics.PINS)


def test_a_process_in_the_other_mode_is_refused_with_what_to_do(fresh_env):
    fresh_env.setenv(numerics.MODE_ENV, "native")
    problem = numerics.problem(True) if numerics.can_pin() else None
    if numerics.can_pin():
        assert "computes with native numerics and the run asks for portable" in problem
        assert "pin_process(True)" in problem
    fresh_env.delenv(numerics.MODE_ENV)
    assert "unpinned numerics" in numerics.problem(False)


@pytest.mark.skipif(not numerics.can_pin(), reason="needs an x86-64 CPU with AVX2 and FMA")
def test_this_test_process_computes_at_the_pinned_level():
    # tests/conftest.py pins before NumPy and torch load, as `rsbench` does.
    import torch  # noqa: F401

    state = numerics.settings()
    assert numerics.problem(True) is None
    assert state["portable"] and state["level"] == numerics.LEVEL
    assert state["torch_cpu_capability"] == "AVX2"
    assert not any("V4" in f or "AVX512" in f for f in state["numpy_simd"])


def _state(portable, simd="avx2", **more):
    variables = dict(numerics.PINS) if portable else {name: None for name in numerics.PINS}
    return {"portable": portable, "cpu_simd": simd, "variables": variables, **more}


def test_the_cause_of_a_divergence_names_the_cpus_and_the_mode():
    cause = numerics.mismatch_cause(_state(False, "avx512"), "Intel Xeon", _state(False),
                                    "AMD EPYC")
    assert cause == ("recorded on AVX512 (Intel Xeon) with portable numerics off; this "
                     "machine is AVX2 (AMD EPYC)")
    cause = numerics.mismatch_cause(_state(False), "AMD EPYC", _state(True), "AMD EPYC")
    assert "recorded with portable numerics off, replayed with portable numerics" in cause
    native = _state(False)
    native["variables"]["ATEN_CPU_CAPABILITY"] = "default"
    cause = numerics.mismatch_cause(native, "AMD EPYC", _state(False), "AMD EPYC")
    assert cause == ("kernel selection differs: ATEN_CPU_CAPABILITY='default' recorded, None "
                     "here")
    native["torch_cpu_capability"] = "DEFAULT"
    cause = numerics.mismatch_cause(native, "AMD EPYC", _state(False, torch_cpu_capability="AVX2"),
                                    "AMD EPYC")
    assert cause.startswith("torch_cpu_capability DEFAULT recorded, AVX2 here; kernel selection")
    assert numerics.mismatch_cause(_state(True, "avx512"), "Intel", _state(True), "AMD") is None
    assert "before runs recorded their numerics" in numerics.mismatch_cause(
        None, "Intel Xeon", _state(True), "AMD EPYC")


def test_the_vector_level_of_a_cpu_is_read_from_its_flags():
    assert numerics.simd_level({"avx2", "fma", "avx512f"}) == "avx512"
    assert numerics.simd_level({"avx2", "fma", "sse4_2"}) == "avx2"
    assert numerics.simd_level({"sse4_2"}) == "sse"
    assert not numerics.can_pin({"avx2"})
