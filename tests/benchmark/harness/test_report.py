"""``rsbench report``: the pages built from hand-written run folders (fast), and the whole
site of a real refining run read in a real headless Chromium (slow)."""

from __future__ import annotations

import argparse
import html
import json
import os
import re
import shutil
from pathlib import Path
from typing import Any
from urllib.parse import unquote, urlparse

import numpy as np
import pytest

from benchmark.cli.report import add_parser, cmd_report
from benchmark.floor.errors import FolderError, RsbenchError
from benchmark.floor.fm.request import to_png
from benchmark.floor.runlog import CRITIC_FRAMES, read_events
from benchmark.harness.report import build_report
from benchmark.harness.report_pages import FM_ROWS, NO_FRAMES, STANDIN_TAG
from benchmark.harness.run_folder import REWARD_VERSIONS, run_path

PROGRAM_1 = 'def compute_reward(achieved, subgoal, goal, api):\n    return -1.0\n'
PROGRAM_2 = ('def compute_reward(achieved, subgoal, goal, api):\n'
             '    if achieved < 1 and goal > 2:  # "<script>alert(1)</script>" & more\n'
             '        return 0.0\n    return -1.0\n')


def write_run(root: Path, *, method: str = "vgrs", seed: int = 0, status: str = "finished",
              events: list[dict[str, Any]] = (), programs: dict[str, str] | None = None,
              manifest: dict[str, Any] | None = None) -> Path:
    """Writes a run folder by hand: manifest, two evaluations, two training scalars, the
    given events and reward-program files."""
    run_dir = run_path(root, "smoke", "maze", method, seed)
    (run_dir / REWARD_VERSIONS).mkdir(parents=True)
    m = {"profile": "smoke", "task": "maze", "method": method, "seed": seed,
         "run_id": f"id{method}{seed}", "status": status,
         "final": {"success_rate": 0.5, "step": 100},
         "fm_models": {"coder": "surrogate/coder", "critic": "openai/gpt-4o"},
         "config": {"run": {"total_steps": 100}, "method": {"lr": 0.001}},
         "git": {"commit": "abc123", "dirty": True}, "versions": {"numpy": "2.0"},
         "machine": {"cores": 2}, "numerics": {"portable": True}, **(manifest or {})}
    (run_dir / "manifest.json").write_text(json.dumps(m))
    (run_dir / "evals.csv").write_text("step,episodes,success_rate,return\n"
                                       f"0,2,0.0,-50.0\n100,2,{0.25 + seed / 4},-20.0\n")
    (run_dir / "train.csv").write_text("step,name,value\n100,train/subgoal_reached,0.3\n"
                                       "100,train/high_reward,-1.5\n")
    (run_dir / "events.jsonl").write_text("".join(json.dumps(e) + "\n" for e in events))
    for name, text in (programs or {}).items():
        (run_dir / REWARD_VERSIONS / name).write_text(text)
    return run_dir


def refining_events() -> list[dict[str, Any]]:
    """Two reward versions, one refused attempt, one critic call, two FM calls."""
    attempt = {"kind": "reward_attempt", "category": None, "message": "accepted"}
    return [
        {"kind": "fm_call", "step": 0, "role": "coder", "model": "surrogate/coder",
         "cached": False, "latency_s": 0.01, "tokens": 500},
        {**attempt, "step": 0, "version": 1, "attempt": 0, "accepted": True,
         "file": "v1_attempt0.py"},
        {"kind": "reward_version", "step": 0, "version": 1, "reason": "initial"},
        {"kind": "stagnation", "step": 100, "accepted": True, "reward_version": 1,
         "diagnosis": "The gripper <img src=x onerror=alert(1)> stayed left."},
        {**attempt, "step": 100, "version": 2, "attempt": 0, "accepted": False,
         "category": "timeout", "message": "ran </td><b>too long</b> & was stopped",
         "file": "v2_attempt0.py"},
        {**attempt, "step": 100, "version": 2, "attempt": 1, "accepted": True,
         "file": "v2_attempt1.py"},
        {"kind": "reward_version", "step": 100, "version": 2, "reason": "refine"},
    ]


def report(tmp_path: Path, *runs: Path) -> Path:
    """Builds a report of ``runs`` (default: everything under tmp_path/runs)."""
    return build_report(list(runs) or [tmp_path / "runs"], tmp_path / "site")


def run_pages(index: Path) -> dict[str, str]:
    """Returns each run page's HTML by its name."""
    return {p.name: p.read_text() for p in sorted((index.parent / "runs").glob("*.html"))}


def test_everything_from_run_files_is_escaped(tmp_path):
    programs = {"v1_attempt0.py": PROGRAM_1, "v2_attempt0.py": "import os <oops>\n",
                "v2_attempt1.py": PROGRAM_2}
    write_run(tmp_path / "runs", events=refining_events(), programs=programs,
              manifest={"overrides": ["method.note=<i>x</i>"]})
    (text,) = run_pages(report(tmp_path)).values()
    for raw in ("<script>", "<img src=x", "<b>too long</b>", "<i>x</i>", "<oops>"):
        assert raw not in text
    assert "&lt;script&gt;alert(1)&lt;/script&gt;" in text
    assert "&lt;/td&gt;&lt;b&gt;too long&lt;/b&gt; &amp; was stopped" in text
    shown = [html.unescape(p) for p in re.findall(r'<pre class="program">(.*?)</pre>', text,
                                                  re.DOTALL)]
    assert shown[:2] == [PROGRAM_1, PROGRAM_2]  # each version, as its file holds it
    assert shown[2] == "import os <oops>\n"  # the refused attempt, in the refusals
    diff = re.search(r'<pre class="diff">(.*?)</pre>', text, re.DOTALL)[1]
    assert '<span class="add">+        return 0.0</span>' in diff
    assert "+    if achieved < 1 and goal > 2:" in html.unescape(re.sub(r"<[^>]+>", "", diff))
    assert "version 2: from step 100 (refine)" in text
    assert ">timeout<" in text


def test_a_run_without_reward_versions_or_frames_says_so(tmp_path):
    events = [{"kind": "stagnation", "step": 100, "diagnosis": "no progress"}]
    write_run(tmp_path / "runs", method="sac", events=events, manifest={"fm_models": {}})
    write_run(tmp_path / "runs", method="hac", status="running")
    damaged = write_run(tmp_path / "runs", method="cap")
    (damaged / "manifest.json").write_text("{not json")
    index = report(tmp_path)
    pages = run_pages(index)
    sac = pages["smoke_maze_sac_seed0.html"]
    assert "This run wrote no reward programs." in sac
    assert NO_FRAMES in sac and "no progress" in sac
    assert "This run made no foundation-model calls." in sac
    assert "The sandbox refused no reward program." in sac
    hac = pages["smoke_maze_hac_seed0.html"]
    assert "This run made no critic calls." in hac and "running" in hac
    text = index.read_text()
    # The unfinished run is listed with its page but kept out of the success table.
    assert 'href="runs/smoke_maze_hac_seed0.html"' in text
    table = text.split("<h2>all runs</h2>")[0]
    assert ">hac<" not in table and ">sac<" in table
    # A damaged run folder is named with the reason; the others are still reported.
    unreadable = text.split("could not be read</h2>")[1]
    assert str(damaged) in unreadable and "unreadable" in unreadable
    assert sorted(pages) == ["smoke_maze_hac_seed0.html", "smoke_maze_sac_seed0.html"]


def test_thousands_of_fm_calls_are_summarised_and_cut(tmp_path):
    calls = [{"kind": "fm_call", "step": k, "role": "policy", "model": "surrogate/policy",
              "cached": k % 2 == 0, "latency_s": 1.0, "tokens": 10} for k in range(3000)]
    calls += [{"kind": "fm_call", "step": 5, "role": "coder", "stage": "initial",
               "model": "openai/gpt-4o", "cached": False, "latency_s": 2.0, "tokens": 700}]
    write_run(tmp_path / "runs", events=calls)
    (text,) = run_pages(report(tmp_path)).values()
    listed = text.split('<table class="calls">')[1].split("</table>")[0]
    assert listed.count("<tr>") == FM_ROWS + 1  # the header and the first FM_ROWS calls
    assert f"The first {FM_ROWS} of 3001 calls" in text
    assert f"{3001 - FM_ROWS} left out" in text
    summary = text.split("<table>")[1].split("</table>")[0]
    assert ("<td>policy</td><td>3000</td><td>1500</td><td>1500</td>"
            f"<td>surrogate/policy ({STANDIN_TAG})</td>") in summary
    assert "<td>coder</td><td>1</td><td>1</td><td>0</td><td>openai/gpt-4o</td>" in summary


def test_the_index_shows_each_cell_with_its_seeds_and_models(tmp_path):
    for seed in (0, 1, 2):
        write_run(tmp_path / "runs", seed=seed)
    text = report(tmp_path).read_text()
    cell = text.split('<table class="success">')[1].split("</table>")[0]
    assert "50.0%" in cell  # mean of 25, 50, 75
    assert "&plusmn; 25.0 std" in cell and "min&ndash;max 25&ndash;75% (n=3)" in cell
    import numpy as np

    from benchmark.harness.seed_stats import mean_ci
    lo, hi = mean_ci(np.array([0.25, 0.5, 0.75]))
    assert f"95% CI {100 * lo:.1f}&ndash;{100 * hi:.1f}%," in cell
    for seed, value in ((0, 25), (1, 50), (2, 75)):
        assert f'<a href="runs/smoke_maze_vgrs_seed{seed}.html">seed {seed}: {value}%</a>' in cell
    assert f"coder=surrogate/coder ({STANDIN_TAG}), critic=openai/gpt-4o" in cell
    assert f'<p class="standin">Some results here come from {STANDIN_TAG}' in text


def _args(*argv: str) -> argparse.Namespace:
    parser = argparse.ArgumentParser()
    add_parser(parser.add_subparsers(dest="command"))
    return parser.parse_args(["report", *argv])


def test_the_command_refuses_paths_without_runs_and_an_out_that_is_not_a_folder(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(RsbenchError, match="no runs under .*empty: a run folder holds a"):
        cmd_report(_args(str(tmp_path / "empty"), "--out", str(tmp_path / "site")))
    with pytest.raises(FolderError, match="nowhere does not exist"):
        cmd_report(_args(str(tmp_path / "nowhere"), "--out", str(tmp_path / "site")))
    run_dir = write_run(tmp_path / "runs")
    (tmp_path / "file").write_text("x")
    with pytest.raises(FolderError, match="a regular file is not a folder"):
        cmd_report(_args(str(run_dir), "--out", str(tmp_path / "file")))
    # A folder of other files is never written into; a previous report is rewritten whole.
    with pytest.raises(FolderError, match="not an rsbench report"):
        cmd_report(_args(str(run_dir), "--out", str(tmp_path / "runs")))
    second = write_run(tmp_path / "runs", seed=1)
    assert cmd_report(_args(str(tmp_path / "runs"), "--out", str(tmp_path / "site"))) == 0
    assert cmd_report(_args(str(second), "--out", str(tmp_path / "site"))) == 0
    assert list(run_pages(tmp_path / "site" / "index.html")) == ["smoke_maze_vgrs_seed1.html"]


# -- the site of a real run, in a real browser ------------------------------------------------

def chromium_binary() -> str:
    """Returns the Chromium to drive ($RSBENCH_CHROMIUM, else Debian's on PATH); skips the
    test without one, except on CI (CI=true), which must have it (`make browser`)."""
    found = os.environ.get("RSBENCH_CHROMIUM") or next(
        filter(None, map(shutil.which, ("chromium", "chromium-browser"))), None)
    if found is None:
        _missing("no chromium binary on PATH (Debian: apt-get install chromium; or set "
                 "RSBENCH_CHROMIUM); `make browser` installs it")
    return str(found)


def _missing(why: str) -> None:
    if os.environ.get("CI") == "true":
        pytest.fail(f"CI must run the browser test: {why}")
    pytest.skip(why)


# Its module-scoped fixtures are built once: under --dist loadgroup the module runs in one worker.
pytestmark = pytest.mark.xdist_group("report")


@pytest.fixture(scope="module")
def browser():
    """A headless Chromium driven by Playwright, launched from the system's binary:
    ``playwright install`` would download its own from the internet."""
    executable = chromium_binary()
    try:
        from playwright.sync_api import sync_playwright
    except ImportError:
        _missing("Playwright for Python is not installed (pip install playwright)")
    # As root, Chromium refuses to start with its sandbox; the pages are local files.
    args = ["--no-sandbox"] if os.geteuid() == 0 else []
    with sync_playwright() as pw:
        chromium = pw.chromium.launch(executable_path=executable, args=args)
        yield chromium
        chromium.close()


@pytest.fixture(scope="module")
def refining_run(tmp_path_factory) -> Path:
    """A smoke vgrs run on maze_wall whose critic makes the coder refine (versions 1, 2),
    made by the runner with the offline stand-ins and its own FM store. Where the run kept
    no frames of its first critic call, two PNG frames are put where runs keep them."""
    root = tmp_path_factory.mktemp("report")
    with pytest.MonkeyPatch.context() as mp:
        mp.setattr("benchmark.floor.fm.store.DEFAULT_CACHE", root / "fm-cache")
        mp.setattr("benchmark.floor.fm.store.DEFAULT_CASSETTES", root / "cassettes")
        from benchmark.harness.runner import RunSpec, execute, plan

        planned = plan(RunSpec("smoke", "maze_wall", "vgrs", 0, (
            "feedback.window=2", "feedback.level=1.0", "feedback.slope_eps=1.0",
            "run.total_steps=480", "run.eval_every=240")), root / "runs")
        assert execute(planned)["status"] == "finished"
    step = read_events(planned.run_dir, "stagnation")[0]["step"]
    folder = planned.run_dir / CRITIC_FRAMES
    folder.mkdir(exist_ok=True)
    if not list(folder.glob(f"{step}_*.png")):
        for i in range(2):
            pixels = np.full((48, 64, 3), 60 * (i + 1), dtype=np.uint8)
            (folder / f"{step}_{i}.png").write_bytes(to_png(pixels))
    return planned.run_dir


def check_links(page: Any) -> None:
    """Fails on any link or image of the open page that is absolute, off disk or broken."""
    found = page.eval_on_selector_all(
        "[href], [src]", "els => els.map(e => [e.getAttribute('href') ?? "
        "e.getAttribute('src'), e.href ?? e.src])")
    assert found
    for raw, resolved in found:
        assert "://" not in raw and not raw.startswith("/"), f"not a relative link: {raw}"
        url = urlparse(resolved)
        if raw.startswith("#"):
            assert page.locator(f"[id='{raw[1:]}']").count() == 1, f"no anchor {raw}"
        else:
            assert url.scheme == "file" and Path(unquote(url.path)).is_file(), raw
    widths = page.eval_on_selector_all("img", "els => els.map(e => [e.src, e.naturalWidth])")
    assert all(width > 0 for _, width in widths), widths


@pytest.mark.slow
def test_the_site_reads_in_a_real_browser(browser, refining_run, tmp_path):
    assert cmd_report(_args(str(refining_run), "--out", str(tmp_path / "site"))) == 0
    page = browser.new_page()
    page.goto((tmp_path / "site" / "index.html").as_uri())
    check_links(page)
    assert f"{STANDIN_TAG}" in page.inner_text("table.success")
    hrefs = page.eval_on_selector_all("a[href$='.html']", "els => els.map(e => e.href)")
    assert len(set(hrefs)) == 1
    page.goto(hrefs[0])
    check_links(page)
    programs = page.locator("#rewards pre.program")
    versions = read_events(refining_run, "reward_version")
    assert len(versions) >= 2 and programs.count() == len(versions)
    files = {e["version"]: e["file"] for e in read_events(refining_run, "reward_attempt")
             if e["accepted"]}
    for k, event in enumerate(versions):
        text = (refining_run / REWARD_VERSIONS / files[event["version"]]).read_text()
        assert programs.nth(k).is_visible()
        assert programs.nth(k).inner_text().rstrip("\n") == text.rstrip("\n")
    calls = read_events(refining_run, "stagnation")
    for k, event in enumerate(calls):
        call = page.locator(f"#critic-{k}")
        assert call.is_visible() and event["diagnosis"] in call.inner_text()
        images = call.locator("img")
        kept = list((refining_run / CRITIC_FRAMES).glob(f"{event['step']}_*.png"))
        assert images.count() == len(kept) and (k > 0 or len(kept) >= 2)
        for i in range(images.count()):
            assert images.nth(i).is_visible()
            assert images.nth(i).evaluate("img => img.naturalWidth") > 0
    assert page.locator("img[src$='/success.png']").evaluate("img => img.naturalWidth") > 0
    page.close()
