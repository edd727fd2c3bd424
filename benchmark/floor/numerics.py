"""Portable numerics: the same floats on every x86-64 CPU from the last ten years.

Several libraries a run uses pick their kernels for the CPU they find: torch's elementwise
kernels (``ATEN_CPU_CAPABILITY``: tanh, exp, softplus give other bits on AVX-512 than on
AVX2), NumPy's SIMD dispatch (``NPY_DISABLE_CPU_FEATURES``), the BLAS libraries (MKL in
torch, OpenBLAS in NumPy, oneDNN) and Mesa's llvmpipe, which compiles its shaders for the host
CPU. A run recorded on one CPU then replays other numbers on another (docs/reproducing.md
lists what was measured). A portable run pins every such choice to x86-64-v3 (AVX2 and FMA:
Intel since Haswell, 2013; AMD since Excavator, 2015) through the variables in ``PINS``.

The variables are read when each library loads, so they are set by ``pin_process`` before
anything imports NumPy or torch: the ``rsbench`` command does it first thing (sweep workers
and replays are ``rsbench run`` processes, told their mode by ``MODE_ENV``). A process in the
other mode than its run asks for starts again in the right one (``restart_in``). The mode is
``run.portable_numerics`` (on by default; off: every library uses what it finds).
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

MODE_ENV = "RSBENCH_NUMERICS"
"""``portable`` or ``native``: the mode the ``rsbench`` command pins its process to."""

LEVEL = "x86-64-v3"
"""The instruction-set level portable numerics pin to (AVX2, FMA; no AVX-512)."""

PINS: dict[str, str] = {
    # torch's vectorised elementwise kernels (ATen's CPU capability dispatch).
    "ATEN_CPU_CAPABILITY": "avx2",
    # torch's matmuls (MKL's sgemm): MKL's conditional numerical reproducibility, AVX2 path.
    "MKL_CBWR": "AVX2",
    "MKL_ENABLE_INSTRUCTIONS": "AVX2",
    # oneDNN (torch's mkldnn kernels).
    "ONEDNN_MAX_CPU_ISA": "AVX2",
    # NumPy's dispatched loops: no AVX-512 targets (NumPy 2.x names them X86_V4, AVX512_*).
    "NPY_DISABLE_CPU_FEATURES": "X86_V4 AVX512_ICL AVX512_SPR",
    # NumPy's OpenBLAS (DYNAMIC_ARCH) would pick SkylakeX or Zen kernels by itself.
    "OPENBLAS_CORETYPE": "Haswell",
    # Mesa's llvmpipe (frames without a GPU): no AVX-512 in its shaders, 256-bit vectors.
    "GALLIUM_OVERRIDE_CPU_CAPS": "avx",
    "LP_NATIVE_VECTOR_WIDTH": "256",
}
"""Variable -> value that portable numerics set before the libraries load."""

NEEDS = ("avx2", "fma")
"""CPU flags (as /proc/cpuinfo names them) without which the pinned level cannot run."""

BEFORE_ENV = "RSBENCH_NUMERICS_BEFORE"
"""JSON of what each pinned variable held before the first pin in this process tree, so a
native run (a child of a portable process, say) gets the user's own values back."""


def cpu_flags() -> set[str]:
    """Returns the CPU's flags as /proc/cpuinfo lists them (empty where it cannot be read)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("flags"):
                return set(line.split(":", 1)[1].split())
    except OSError:
        pass
    return set()


def simd_level(flags: set[str] | None = None) -> str:
    """Returns the widest vector level of a CPU: "avx512", "avx2", "sse" or "unknown"."""
    flags = cpu_flags() if flags is None else flags
    if not flags:
        return "unknown"
    if "avx512f" in flags:
        return "avx512"
    return "avx2" if {"avx2", "fma"} <= flags else "sse"


def can_pin(flags: set[str] | None = None) -> bool:
    """Whether this machine can run the pinned level (an x86-64 CPU with AVX2 and FMA)."""
    flags = cpu_flags() if flags is None else flags
    return set(NEEDS) <= flags


def loaded() -> list[str]:
    """Returns which of the pinned libraries this process has already imported."""
    return [name for name in ("numpy", "torch", "mujoco") if name in sys.modules]


def pin_process(portable: bool) -> None:
    """Sets (portable) or restores (native: the user's own values) the pinned variables for
    this process and its children, and records the mode in ``MODE_ENV``; must run before
    NumPy or torch load."""
    if BEFORE_ENV in os.environ:
        before = json.loads(os.environ[BEFORE_ENV])
    else:
        before = {name: os.environ.get(name) for name in PINS}
        os.environ[BEFORE_ENV] = json.dumps(before, sort_keys=True)
    portable = portable and can_pin()
    for name, value in PINS.items():
        if portable:
            os.environ[name] = value
        elif before.get(name) is None:
            os.environ.pop(name, None)
        else:
            os.environ[name] = before[name]
    os.environ[MODE_ENV] = "portable" if portable else "native"


def process_mode() -> str | None:
    """Returns the mode this process was pinned to ("portable", "native"), None if never."""
    return os.environ.get(MODE_ENV)


def environment_for(portable: bool, env: Mapping[str, str]) -> dict[str, str]:
    """Returns the environment of a child ``rsbench`` process for a run in the given mode
    (the child pins itself as it starts)."""
    out = dict(env)
    out[MODE_ENV] = "portable" if portable else "native"
    return out


def settings() -> dict[str, Any]:
    """Returns what this process computes with: the mode, each pinned variable's value, the
    CPU's vector level, and what torch and NumPy chose (those already imported). A run's
    manifest records it as ``numerics``."""
    out: dict[str, Any] = {
        "portable": os.environ.get(MODE_ENV) == "portable",
        "level": LEVEL if os.environ.get(MODE_ENV) == "portable" else "native",
        "cpu_simd": simd_level(),
        "variables": {name: os.environ.get(name) for name in PINS},
    }
    if "torch" in sys.modules:
        out["torch_cpu_capability"] = sys.modules["torch"].backends.cpu.get_cpu_capability()
    if "numpy" in sys.modules:
        out["numpy_simd"] = _numpy_simd()
    return out


def _numpy_simd() -> list[str]:
    """The dispatch targets NumPy uses in this process (its baseline excluded)."""
    import importlib

    try:
        umath = importlib.import_module("numpy._core._multiarray_umath")
    except ImportError:  # NumPy 1.x
        umath = importlib.import_module("numpy.core._multiarray_umath")
    features = umath.__cpu_features__
    return [name for name in umath.__cpu_dispatch__ if features.get(name)]


def mismatch_cause(recorded: Mapping[str, Any] | None, recorded_cpu: str | None,
                   current: Mapping[str, Any], current_cpu: str | None) -> str | None:
    """Says how the numerics a run was recorded with differ from this process's, as the
    likely cause of a replay that diverged; None when nothing that decides floats differs."""
    if recorded is None:
        return (f"it was recorded before runs recorded their numerics (on {recorded_cpu}, "
                f"kernels chosen for that CPU); this machine is {current_cpu} "
                f"({current.get('cpu_simd')})")
    reasons = []
    if recorded.get("portable") != current.get("portable"):
        said = {True: "with portable numerics", False: "with portable numerics off"}
        reasons.append(f"recorded {said[bool(recorded.get('portable'))]}, replayed "
                       f"{said[bool(current.get('portable'))]}")
    elif not recorded.get("portable") and recorded.get("cpu_simd") != current.get("cpu_simd"):
        reasons.append(f"recorded on {recorded.get('cpu_simd', '?').upper()} ({recorded_cpu}) "
                       f"with portable numerics off; this machine is "
                       f"{str(current.get('cpu_simd')).upper()} ({current_cpu})")
    for key in ("torch_cpu_capability", "numpy_simd"):
        if key in recorded and key in current and recorded[key] != current[key]:
            reasons.append(f"{key} {recorded[key]} recorded, {current[key]} here")
    old, new = recorded.get("variables", {}), current.get("variables", {})
    changed = [f"{k}={old.get(k)!r} recorded, {new.get(k)!r} here"
               for k in sorted(set(old) | set(new)) if old.get(k) != new.get(k)]
    if changed and recorded.get("portable") == current.get("portable"):
        reasons.append("kernel selection differs: " + "; ".join(changed))
    return "; ".join(reasons) or None


def restart_in(portable: bool) -> None:
    """Starts this command again in a process of the other mode (the variables only act
    before the libraries load; the new process's ``rsbench`` pins them); never returns."""
    sys.stdout.flush()
    sys.stderr.flush()
    os.execve(sys.executable, [sys.executable, "-m", "benchmark.cli.main", *sys.argv[1:]],
              environment_for(portable, os.environ))


def problem(portable: bool) -> str | None:
    """Says why this process cannot compute a run that asks for ``portable`` numerics (it
    was pinned to the other mode, or not before its libraries loaded); None when it can."""
    want = "portable" if portable and can_pin() else "native"
    mode = process_mode()
    how = (f"start it with the rsbench command, or call benchmark.floor.numerics."
           f"pin_process({portable}) before NumPy and torch are imported")
    if mode != want:
        return (f"this process computes with {mode or 'unpinned'} numerics and the run asks "
                f"for {want} (run.portable_numerics={str(portable).lower()}); {how}")
    if want == "portable":
        state = settings()
        if "torch_cpu_capability" in state and state["torch_cpu_capability"] != "AVX2":
            return (f"torch runs {state['torch_cpu_capability']} kernels although this "
                    f"process is pinned to {LEVEL}: it was imported before the pin; {how}")
        wide = [f for f in state.get("numpy_simd", []) if "V4" in f or "AVX512" in f]
        if wide:
            return (f"NumPy dispatches to {', '.join(wide)} although this process is pinned "
                    f"to {LEVEL}: it was imported before the pin; {how}")
    return None
