"""Which libraries' results depend on the CPU: one short run under each kernel selection.

The same run (by default a ``vgrs`` run on ``maze_wall`` that calls the critic on frames) is
trained once per selection: a library told to use other kernels than it would pick on this
CPU, as another CPU would make it (``SELECTIONS``). Each is compared with the first
(``native``: every library's own choice) as ``rsbench reproduce`` compares a replay
(``train.csv``, ``evals.csv``, reward programs, FM requests), and the frames of one
scripted episode are rendered under each selection and compared byte for byte. With
``--portable`` the runs keep portable numerics on, which should erase every difference.

    python -m benchmark.studies.numerics --work /tmp/numerics

Each run records its FM calls into a cache of its own, so the offline stand-ins answer
every selection afresh from what it rendered. docs/reproducing.md has the findings.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import subprocess
import sys
from pathlib import Path

from benchmark.floor import numerics
from benchmark.harness.reproduce import compare_run, first_divergence

SELECTIONS: dict[str, dict[str, str]] = {
    "native": {},
    "torch: ATEN_CPU_CAPABILITY=default": {"ATEN_CPU_CAPABILITY": "default"},
    "MKL: MKL_CBWR=COMPATIBLE": {"MKL_CBWR": "COMPATIBLE"},
    "MKL: MKL_ENABLE_INSTRUCTIONS=SSE4_2": {"MKL_ENABLE_INSTRUCTIONS": "SSE4_2"},
    "oneDNN: ONEDNN_MAX_CPU_ISA=SSE41": {"ONEDNN_MAX_CPU_ISA": "SSE41"},
    "NumPy: NPY_DISABLE_CPU_FEATURES=X86_V3": {"NPY_DISABLE_CPU_FEATURES": "X86_V3"},
    "OpenBLAS: OPENBLAS_CORETYPE=Sandybridge": {"OPENBLAS_CORETYPE": "Sandybridge"},
    "glibc libm: no AVX2/FMA": {"GLIBC_TUNABLES": "glibc.cpu.hwcaps=-AVX2,-FMA,-AVX"},
    "llvmpipe: LP_NATIVE_VECTOR_WIDTH=128": {"LP_NATIVE_VECTOR_WIDTH": "128"},
    "llvmpipe: GALLIUM_OVERRIDE_CPU_CAPS=sse4.1": {"GALLIUM_OVERRIDE_CPU_CAPS": "sse4.1"},
}
"""Name -> variables that make a library choose other kernels than this CPU's own."""

RUN = ("--profile", "smoke", "--task", "maze_wall", "--method", "vgrs", "--seed", "0",
       "--set", "feedback.window=2", "--set", "feedback.level=1.0",
       "--set", "feedback.slope_eps=1.0", "--set", "run.eval_every=300")
"""The run: the smoke profile's networks, refinement forced early so the critic is asked."""


def _env(selection: dict[str, str], work: Path, name: str, portable: bool) -> dict[str, str]:
    env = {k: v for k, v in os.environ.items() if k not in numerics.PINS
           and k not in (numerics.MODE_ENV, numerics.BEFORE_ENV)}
    env.update(selection, MUJOCO_GL=env.get("MUJOCO_GL", "egl"),
               RSBENCH_FM_CACHE=str(work / "fm-cache" / name))
    return numerics.environment_for(portable, env)


def train(name: str, selection: dict[str, str], work: Path, steps: int,
          portable: bool) -> Path:
    """Trains the study's run under one selection; returns its folder."""
    out = work / "runs" / _slug(name)
    cmd = [sys.executable, "-m", "benchmark.cli.main", "run", *RUN, "--set",
           f"run.total_steps={steps}", "--set",
           f"run.portable_numerics={str(portable).lower()}", "--out", str(out),
           "--fm-mode", "record", "--progress", "none"]
    subprocess.run(cmd, env=_env(selection, work, _slug(name), portable), check=True,
                   stdout=subprocess.DEVNULL)
    return out


def frame_digests(name: str, selection: dict[str, str], work: Path,
                  portable: bool) -> list[str]:
    """Renders three frames of pick_place's scripted episode; returns their SHA-256s."""
    out = work / "frames" / _slug(name)
    cmd = [sys.executable, "-m", "benchmark.cli.main", "render", "--task", "pick_place",
           "--frames", "3", "--policy", "demo", "--out", str(out)]
    subprocess.run(cmd, env=_env(selection, work, _slug(name), portable), check=True,
                   stdout=subprocess.DEVNULL)
    return [hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(out.glob("*.png"))]


def _slug(name: str) -> str:
    return "".join(c if c.isalnum() else "_" for c in name).strip("_").lower()


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--work", type=Path, required=True, help="folder for runs and frames")
    parser.add_argument("--steps", type=int, default=1500, help="env steps of the run")
    parser.add_argument("--portable", action="store_true",
                        help="keep portable numerics on (every row should then match)")
    parser.add_argument("--only", help="comma list of selection names to run (besides native)")
    args = parser.parse_args(argv)
    chosen = [n for n in SELECTIONS if n == "native" or not args.only
              or n in args.only.split(",")]
    mode = "portable numerics on" if args.portable else "portable numerics off"
    print(f"{'+'.join(sorted(numerics.cpu_flags() & {'avx2', 'avx512f'})) or '?'} CPU, "
          f"{mode}; each selection against native\n")
    print("| selection | run (first difference) | frames |\n|---|---|---|")
    base_run = base_frames = None
    for name in chosen:
        run = train(name, SELECTIONS[name], args.work, args.steps, args.portable)
        frames = frame_digests(name, SELECTIONS[name], args.work, args.portable)
        if base_run is None:
            base_run, base_frames = run, frames
            continue
        found = first_divergence(compare_run(base_run, run))
        same_frames = sum(a == b for a, b in zip(frames, base_frames or []))
        print(f"| {name} | {found.text if found else 'identical'} | "
              f"{same_frames} of {len(frames)} identical |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
