"""Shared drawing for the curve figures: one panel per task, one line per method, a band of
+-1 standard deviation over seeds. Reads the tidy table from ``benchmark.harness.results`` only."""

from __future__ import annotations

from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import pandas as pd  # noqa: E402

from benchmark.harness.results import load_manifests  # noqa: E402


def draw_curves(df: pd.DataFrame, results: Path, out_file: Path, ylabel: str, title: str,
                clip: tuple[float, float] | None = None) -> Path:
    """Draws ``df`` (rows of one metric) and saves it to ``out_file``.

    A method keeps its colour in every panel; each panel's legend sits under it, and the
    models behind each method (stand-ins marked) are listed once, under the figure.
    """
    runs = load_manifests(results)
    tasks = sorted(df["task"].unique())
    methods = sorted(df["method"].unique())
    # Matplotlib's default cycle has 10 colours; past that, tab20 keeps every method distinct.
    palette = [f"C{i}" for i in range(10)] if len(methods) <= 10 else \
        list(plt.get_cmap("tab20").colors)
    colours = {m: palette[i % len(palette)] for i, m in enumerate(methods)}
    lines = df.groupby("task")[["profile", "method"]].apply(lambda g: len(g.drop_duplicates()))
    ncol = 2 if int(lines.max()) > 6 else 1  # long legends in two columns
    legend_h = 0.17 * -(-int(lines.max()) // ncol)
    fig, axes = plt.subplots(1, len(tasks), figsize=(4.0 * len(tasks), 3.2 + legend_h),
                             squeeze=False)
    for ax, task in zip(axes[0], tasks):
        for (profile, method), group in df[df["task"] == task].groupby(["profile", "method"]):
            stats = group.groupby("step")["value"].agg(["mean", "std"]).fillna(0.0)
            label = f"{method} [{profile}], n={group['seed'].nunique()}"
            ax.plot(stats.index, stats["mean"], label=label, color=colours[method])
            lo, hi = stats["mean"] - stats["std"], stats["mean"] + stats["std"]
            if clip is not None:
                lo, hi = lo.clip(*clip), hi.clip(*clip)
            ax.fill_between(stats.index, lo, hi, alpha=0.2, color=colours[method])
        ax.set_title(task)
        ax.set_xlabel("environment steps")
        if clip is not None:
            ax.set_ylim(clip[0] - 0.02, clip[1] + 0.02)
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7, loc="upper center", bbox_to_anchor=(0.5, -0.25), frameon=False,
                  ncol=ncol, columnspacing=1.0)
    axes[0][0].set_ylabel(ylabel)
    shown = runs[runs["method"].isin(colours)]
    models = shown.groupby("method")["models"].agg(lambda m: "; ".join(sorted(set(m))))
    fig.suptitle(title, fontsize=10)
    fig.text(0.01, 0.01, "models: " + " | ".join(f"{m}: {d}" for m, d in models.items()),
             fontsize=6, va="bottom", wrap=True)
    fig.tight_layout(rect=(0, 0.05, 1, 1))
    out_file.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out_file, dpi=120)
    plt.close(fig)
    return out_file


def save_figure(fig, out_dir: Path, name: str, dpi: int = 150) -> Path:
    """Lays out ``fig``, writes it to ``out_dir/name`` and says so; returns the path."""
    fig.tight_layout()
    out_dir.mkdir(parents=True, exist_ok=True)
    path = out_dir / name
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    print(f"{Path(name).stem}: wrote {path}")
    return path
