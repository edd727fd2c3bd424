"""Shared drawing for the curve figures: one panel per task, one line per method, a band of
+-1 standard deviation over seeds. Reads the tidy table from ``benchmark.results`` only."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from benchmark.results import load_manifests  # noqa: E402


def draw_curves(df: pd.DataFrame, results: Path, out_file: Path, ylabel: str, title: str,
                clip: tuple[float, float] | None = None) -> Path:
    """Draws ``df`` (rows of one metric) and saves it to ``out_file``."""
    runs = load_manifests(results)
    tasks = sorted(df["task"].unique())
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.2 * len(tasks), 3.4), squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for (profile, method), group in df[df["task"] == task].groupby(["profile", "method"]):
            stats = group.groupby("step")["value"].agg(["mean", "std"]).fillna(0.0)
            models = runs[(runs["task"] == task) & (runs["method"] == method)
                          & (runs["profile"] == profile)]["models"]
            label = (f"{method} [{profile}] (n={group['seed'].nunique()}; "
                     f"{models.iloc[0] if len(models) else '?'})")
            ax.plot(stats.index, stats["mean"], label=label)
            lo, hi = stats["mean"] - stats["std"], stats["mean"] + stats["std"]
            if clip is not None:
                lo, hi = lo.clip(*clip), hi.clip(*clip)
            ax.fill_between(stats.index, lo, hi, alpha=0.2)
        ax.set_title(task)
        ax.set_xlabel("environment steps")
        if clip is not None:
            ax.set_ylim(clip[0] - 0.02, clip[1] + 0.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="best")
    axes[0][0].set_ylabel(ylabel)
    profiles = ", ".join(sorted(df["profile"].unique()))
    fig.suptitle(f"{title} (profile: {profiles})", fontsize=10)
    fig.tight_layout()
    out_file.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_file, dpi=120)
    plt.close(fig)
    return out_file
