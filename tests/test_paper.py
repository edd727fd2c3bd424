import subprocess
import sys
from pathlib import Path

from benchmark.runner import RunSpec, execute, plan

REPO = Path(__file__).resolve().parent.parent


def test_success_figure_is_drawn_from_stored_runs(tmp_path):
    for seed in (0, 1):
        execute(plan(RunSpec("smoke", "reach", "random", seed), tmp_path / "runs"))
    out = tmp_path / "figs"
    proc = subprocess.run([sys.executable, str(REPO / "paper" / "fig_success.py"),
                           "--results", str(tmp_path / "runs"), "--out", str(out)],
                          capture_output=True, text=True)
    assert proc.returncode == 0, proc.stderr
    png = out / "fig_success.png"
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
