"""Success rate over environment steps: one panel per task, one line per method.

Lines are the mean over seeds of ``eval/success_rate``; the shaded band is +-1 standard
deviation over seeds (clipped to [0, 1]). Reads stored results only; never trains.

Usage: python paper/fig_success.py [--results results/runs] [--out paper/figures]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402

from benchmark.results import SUCCESS, load_manifests, load_results  # noqa: E402


def plot(results: Path, out: Path, profile: str | None = None) -> Path | None:
    """Draws the figure from the runs under ``results``; returns the PNG path (None: no runs)."""
    df = load_results(results)
    if profile:
        df = df[df["profile"] == profile]
    df = df[df["metric"] == SUCCESS]
    if df.empty:
        print(f"fig_success: no finished runs under {results}; nothing drawn")
        return None
    runs = load_manifests(results)
    tasks = sorted(df["task"].unique())
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for method, group in df[df["task"] == task].groupby("method"):
            stats = group.groupby("step")["value"].agg(["mean", "std", "count"]).fillna(0.0)
            n = int(group["seed"].nunique())
            models = runs[(runs["task"] == task) & (runs["method"] == method)]["models"]
            label = f"{method} (n={n}; {models.iloc[0] if len(models) else '?'})"
            ax.plot(stats.index, stats["mean"], label=label)
            lo = (stats["mean"] - stats["std"]).clip(0, 1)
            hi = (stats["mean"] + stats["std"]).clip(0, 1)
            ax.fill_between(stats.index, lo, hi, alpha=0.2)
        ax.set_title(task)
        ax.set_xlabel("environment steps")
        ax.set_ylim(-0.02, 1.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper left")
    axes[0][0].set_ylabel("success rate (mean, band: ±1 std over seeds)")
    profiles = ", ".join(sorted(df["profile"].unique()))
    fig.suptitle(f"Success rate over training (profile: {profiles})", fontsize=10)
    fig.tight_layout()
    out.mkdir(parents=True, exist_ok=True)
    path = out / "fig_success.png"
    fig.savefig(path, dpi=120)
    plt.close(fig)
    print(f"fig_success: wrote {path}")
    return path


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--results", type=Path, default=Path("results/runs"))
    parser.add_argument("--out", type=Path, default=Path("paper/figures"))
    parser.add_argument("--profile", default=None, help="only runs of this profile")
    args = parser.parse_args(argv)
    plot(args.results, args.out, args.profile)
    return 0


if __name__ == "__main__":
    sys.exit(main())
