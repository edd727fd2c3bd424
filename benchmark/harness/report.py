"""``rsbench report``: a static HTML explorer of run folders.

The site is plain HTML, one stylesheet and PNG images, linked by relative paths only, so it
opens from disk, needs no network and no JavaScript, and can be copied anywhere whole::

    index.html                 final success, tasks x methods per profile; every run
    report.css
    runs/<run>.html            one page per run (benchmark/harness/report_pages.py)
    runs/<run>/*.png           its curves
    runs/<run>/frames/*.png    the frames each critic call was shown, copied from the run

Everything shown comes from the run folders as they are (DESIGN.md section 4); nothing is
trained or recomputed beyond the final-success summary of ``results.final_success``.
"""

from __future__ import annotations

import math
import re
import shutil
from importlib import resources
from pathlib import Path

import pandas as pd
from matplotlib.figure import Figure

from benchmark.floor.errors import FolderError, RunError
from benchmark.floor.fm.backends import is_standin
from benchmark.floor.runlog import read_events
from benchmark.harness.report_pages import (
    GENERATOR,
    STANDIN_TAG,
    Assets,
    RunData,
    config_section,
    critic_section,
    esc,
    fm_section,
    header_section,
    page,
    percent,
    provenance_section,
    refusals_section,
    reward_section,
    section,
    table,
)
from benchmark.harness.results import (
    LATENCY_AWARE,
    NATIVE,
    SCRIPTED,
    SUCCESS,
    describe_models,
    final_success,
    load_manifests,
    load_run,
)
from benchmark.harness.run_folder import (
    check_folder_path,
    make_folder,
    read_manifest,
    runs_under,
)

INDEX = "index.html"
CSS = "report.css"
RUNS = "runs"
"""The site's folder of run pages and their images."""

SUCCESS_METRICS = (SUCCESS, LATENCY_AWARE)
"""Drawn on one axis: the success curve (and its latency-aware twin, where a run has it)."""
TRAIN_GROUPS = (
    ("training success", ("success",)),
    ("reward", ("reward",)),
    ("subgoals (two-level diagnostics)", ("subgoal", "asked", "reached")),
    ("learner", ("critic", "actor", "loss", "alpha", "entropy")),
)
"""How training scalars are grouped into figures: the first group one of whose words is in
the scalar's name; the rest go to "other"."""


def load_run_data(run_dir: Path) -> RunData:
    """Reads what a run page shows from one run folder (finished or not)."""
    return RunData(run_dir, read_manifest(run_dir), read_events(run_dir),
                   load_run(run_dir, include_unfinished=True))


def _group_of(metric: str) -> str:
    name = metric.split("/", 1)[-1]
    for title, words in TRAIN_GROUPS:
        if any(word in name for word in words):
            return title
    return "other"


def _plot(path: Path, panels: list[tuple[str, list[str]]], scalars: pd.DataFrame,
          unit_range: bool = False) -> None:
    """Draws one figure, an axis per panel (title, metrics drawn on it), to a PNG."""
    ncols = min(3, len(panels))
    nrows = math.ceil(len(panels) / ncols)
    width, height = 4.2 * ncols, 2.8 * nrows
    fig = Figure(figsize=(width, height))
    # Fixed margins in inches: a layout engine would draw every figure twice, and drawing
    # is most of a report's time.
    fig.subplots_adjust(left=0.6 / width, right=1 - 0.15 / width, bottom=0.5 / height,
                        top=1 - 0.3 / height, wspace=0.35, hspace=0.55)
    for k, (title, metrics) in enumerate(panels):
        ax = fig.add_subplot(nrows, ncols, k + 1)
        for metric in metrics:
            s = scalars[scalars["metric"] == metric].sort_values("step")
            ax.plot(s["step"], s["value"], marker="o" if len(s) <= 30 else None,
                    markersize=3, label=metric)
        ax.set_title(title, fontsize=9)
        ax.set_xlabel("environment step", fontsize=8)
        ax.tick_params(labelsize=7)
        ax.grid(alpha=0.3)
        if unit_range:
            ax.set_ylim(-0.03, 1.03)
        if len(metrics) > 1:
            ax.legend(fontsize=7)
    fig.savefig(path, dpi=90)


def _figures(scalars: pd.DataFrame) -> list[tuple[str, str, list[tuple[str, list[str]]]]]:
    """Returns the run's figures: (file stem, caption, panels), the success curve first."""
    names = sorted(set(scalars["metric"]))
    figures = []
    success = [m for m in SUCCESS_METRICS if m in names]
    if success:
        figures.append(("success", "evaluation success rate", [("success rate", success)]))
    evals = [m for m in names if m.startswith("eval/") and m not in SUCCESS_METRICS]
    if evals:
        figures.append(("evaluation", "other evaluation curves", [(m, [m]) for m in evals]))
    train = [m for m in names if not m.startswith("eval/")]
    for title, _ in (*TRAIN_GROUPS, ("other", ())):
        mine = [m for m in train if _group_of(m) == title]
        if mine:
            stem = re.sub(r"[^a-z0-9]+", "_", title).strip("_")
            figures.append((f"train_{stem}", f"training: {title}", [(m, [m]) for m in mine]))
    return figures


def curves_section(run: RunData, assets: Assets) -> str:
    """Draws the run's curves into its asset folder and returns the HTML that shows them."""
    if run.scalars.empty:
        return "<p>This run logged no evaluations or training scalars.</p>"
    assets.folder.mkdir(parents=True, exist_ok=True)
    parts = []
    for stem, caption, panels in _figures(run.scalars):
        _plot(assets.folder / f"{stem}.png", panels, run.scalars, unit_range=stem == "success")
        shown = ", ".join(m for _, metrics in panels for m in metrics)
        parts.append(f'<figure><img src="{esc(assets.href)}/{stem}.png" alt="{esc(caption)}">'
                     f"<figcaption>{esc(caption)}: {esc(shown)}</figcaption></figure>")
    return "\n".join(parts)


SECTIONS = (("curves", "curves"), ("rewards", "reward versions"), ("critic", "critic calls"),
            ("fm", "foundation-model calls"), ("refusals", "sandbox refusals"),
            ("config", "resolved config"), ("provenance", "provenance"))
"""A run page's sections in order: (anchor, title)."""


def run_page(run: RunData, slug: str, site: Path) -> Path:
    """Writes one run's page (and its images) under ``site/runs`` and returns its path."""
    assets = Assets(site / RUNS / slug, slug)
    bodies = {"curves": curves_section(run, assets), "rewards": reward_section(run),
              "critic": critic_section(run, assets), "fm": fm_section(run.events),
              "refusals": refusals_section(run), "config": config_section(run.manifest),
              "provenance": provenance_section(run.manifest)}
    m = run.manifest
    title = f"{m.get('task')} / {m.get('method')} / seed {m.get('seed')} ({m.get('profile')})"
    nav = (f'<nav><a href="../{INDEX}">all runs</a> | '
           + " | ".join(f'<a href="#{a}">{esc(t)}</a>' for a, t in SECTIONS) + "</nav>")
    body = "\n".join([nav, f"<h1>{esc(title)}</h1>", header_section(run),
                      *(section(a, t, bodies[a]) for a, t in SECTIONS)])
    path = site / RUNS / f"{slug}.html"
    path.write_text(page(title, body, f"../{CSS}"), encoding="utf-8")
    return path


def _cell(row: dict, hrefs: dict[tuple, str]) -> str:
    """Returns one table cell: mean, interval, each seed linked to its page, the models."""
    values = [value for _, value in row["seeds"]]
    std = "" if pd.isna(row["std"]) else f" &plusmn; {100 * row['std']:.1f} std,"
    ci = ("" if pd.isna(row["ci_lo"]) else
          f" 95% CI {100 * row['ci_lo']:.1f}&ndash;{100 * row['ci_hi']:.1f}%,")
    interval = (f"{std}{ci} min&ndash;max {100 * min(values):.0f}&ndash;"
                f"{100 * max(values):.0f}% (n={row['n']})")
    key = (row["profile"], row["task"], row["method"])
    seeds = ", ".join(f'<a href="{esc(hrefs[(*key, seed)])}">seed {esc(seed)}: '
                      f"{100 * value:.0f}%</a>" if (*key, seed) in hrefs
                      else f"seed {esc(seed)}: {100 * value:.0f}%"
                      for seed, value in row["seeds"])
    notes = [n for n, flag in ((SCRIPTED, row.get("scripted")), (NATIVE, row.get("native")))
             if pd.notna(flag) and bool(flag)]
    models = esc(row.get("models", ""))
    return (f'<span class="mean">{percent(row["mean"])}</span><br>'
            f'<span class="interval">{interval}</span><br>{seeds}<br>'
            f'<span class="models">{models}</span>'
            + "".join(f'<br><span class="note">({esc(n)})</span>' for n in notes))


def _profile_table(cells: pd.DataFrame, hrefs: dict[tuple, str]) -> str:
    tasks, methods = sorted(set(cells["task"])), sorted(set(cells["method"]))
    by_key = {(r["task"], r["method"]): r for r in cells.to_dict("records")}
    rows = [[f"<b>{esc(task)}</b>"]
            + [_cell(by_key[(task, m)], hrefs) if (task, m) in by_key else "-" for m in methods]
            for task in tasks]
    return table(["task \\ method", *methods], rows, "success")


def _success_tables(runs: list[tuple[RunData, str]]) -> str:
    finished = [(r, href) for r, href in runs if r.manifest.get("status") == "finished"
                and not r.scalars.empty]
    if not finished:
        return "<p>No finished run with evaluations: no final success to show.</p>"
    df = pd.concat([r.scalars for r, _ in finished], ignore_index=True)
    cells = final_success(df, load_manifests([r.run_dir for r, _ in finished]))
    if cells.empty:
        return "<p>No finished run evaluated its success rate.</p>"
    hrefs = {(r.manifest["profile"], r.manifest["task"], r.manifest["method"],
              r.manifest["seed"]): href for r, href in finished}
    parts = ["<p>Each cell: the mean over seeds of each run's success rate at its last "
             "evaluation; the sample standard deviation over seeds, the bootstrap 95% "
             "interval of the mean (neither for one seed) and "
             "the min&ndash;max over seeds; each seed's own, linked to its run page; the "
             "models behind the cell.</p>"]
    for profile in sorted(set(cells["profile"])):
        parts.append(f"<h2>profile {esc(profile)}</h2>\n"
                     + _profile_table(cells[cells["profile"] == profile], hrefs))
    return "\n".join(parts)


def index_page(runs: list[tuple[RunData, str]], unreadable: list[tuple[Path, str]]) -> str:
    """Returns the index: final success per profile (tasks x methods), then every run."""
    body = ["<h1>rsbench runs</h1>"]
    if any(is_standin(model) for r, _ in runs for model in r.manifest.get("fm_models", {})
           .values()):
        body.append(f'<p class="standin">Some results here come from {STANDIN_TAG} models, '
                    f"not live foundation models; they are marked \"{STANDIN_TAG}\".</p>")
    body.append(_success_tables(runs))
    rows = []
    for r, href in runs:
        m = r.manifest
        rows.append((esc(m.get("profile")), esc(m.get("task")), esc(m.get("method")),
                     esc(m.get("seed")), esc(m.get("status")),
                     percent(m.get("final", {}).get("success_rate")),
                     esc(describe_models(m.get("fm_models", {}))),
                     f'<a href="{esc(href)}">run page</a>'))
    body.append("<h2>all runs</h2>\n" + table(
        ("profile", "task", "method", "seed", "status", "final success", "models", ""), rows))
    if unreadable:
        body.append("<h2>run folders that could not be read</h2>\n<ul>" + "".join(
            f"<li><code>{esc(path)}</code>: {esc(why)}</li>" for path, why in unreadable)
            + "</ul>")
    return page("rsbench runs", "\n".join(body), CSS)


def _slug(manifest: dict, taken: set[str]) -> str:
    """Returns a file-name-safe, unused page name for a run: profile_task_method_seed<k>."""
    base = re.sub(r"[^A-Za-z0-9_.-]+", "-", "_".join(str(manifest.get(k)) for k in (
        "profile", "task", "method")) + f"_seed{manifest.get('seed')}")
    slug, n = base, 1
    while slug in taken:  # the same run found under two roots, or two copies of it
        n += 1
        slug = f"{base}-{n}"
    taken.add(slug)
    return slug


def _prepare(out: Path) -> None:
    """Makes the report folder; a previous report there is replaced, other files refused."""
    check_folder_path(out, "--out")
    index = out / INDEX
    if out.is_dir() and any(out.iterdir()):
        ours = index.is_file() and GENERATOR in index.read_text(errors="replace")[:1000]
        if not ours:
            raise FolderError(f"--out {out} already holds files that are not an rsbench "
                              "report; give a new or empty folder (a previous report's folder "
                              "is rewritten)")
        # Pages of runs no longer given must not linger among the new ones.
        shutil.rmtree(out / RUNS, ignore_errors=True)
    make_folder(out / RUNS, "report folder")


def build_report(paths: list[Path], out: Path) -> Path:
    """Writes the static site of the runs under ``paths`` to ``out``; returns its index.

    A run folder that cannot be read (a damaged manifest or log) is listed on the index
    with the reason, and the rest are reported.

    Raises:
        FolderError: a path does not exist, or ``out`` is a file or another folder's.
        RsbenchError: a path holds no run folder.
    """
    run_dirs = runs_under(paths)
    out = Path(out)
    _prepare(out)
    css = resources.files("benchmark.harness").joinpath(CSS).read_text(encoding="utf-8")
    (out / CSS).write_text(css, encoding="utf-8")
    runs: list[tuple[RunData, str]] = []
    unreadable: list[tuple[Path, str]] = []
    taken: set[str] = set()
    for run_dir in run_dirs:
        try:
            run = load_run_data(run_dir)
        except (RunError, KeyError, ValueError, OSError) as exc:
            unreadable.append((run_dir, f"{type(exc).__name__}: {exc}"))
            continue
        slug = _slug(run.manifest, taken)
        run_page(run, slug, out)
        runs.append((run, f"{RUNS}/{slug}.html"))
    (out / INDEX).write_text(index_page(runs, unreadable), encoding="utf-8")
    return out / INDEX
