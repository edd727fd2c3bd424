"""The sections of ``rsbench report``'s run page, as HTML, from one run folder's files.

Every value taken from a run folder (programs, diagnoses, messages, config values, model
names) goes through ``esc`` before it reaches the page: a reward program is model-written
text, and ``<`` in it must show as ``<``, not open a tag. Nothing here needs JavaScript:
folded parts are ``<details>`` elements, which browsers open by themselves.
"""

from __future__ import annotations

import difflib
import html
import json
import re
import shutil
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import pandas as pd

from benchmark.floor.fm.backends import is_standin
from benchmark.floor.runlog import CRITIC_FRAMES
from benchmark.harness.results import describe_models
from benchmark.harness.run_folder import REWARD_VERSIONS

STANDIN_TAG = "offline stand-in"
"""How a page names a model answered by a stand-in (the word ``describe_models`` uses)."""
FM_ROWS = 200
"""FM calls listed one by one; a policy model in the loop makes thousands, summarised by role."""
CRITIC_ROWS = 200
"""Critic calls shown with their frames; the rest are counted."""
NO_FRAMES = "frames not kept by this run"
GENERATOR = "rsbench report"
"""Marks a page as this module's, so a report's folder can be told from any other."""

_FRAME = re.compile(r"(\d+)_(\d+)\.png")


@dataclass
class RunData:
    """What a run page shows, read from one run folder."""

    run_dir: Path
    manifest: dict[str, Any]
    events: list[dict[str, Any]]
    """``events.jsonl`` in order."""
    scalars: pd.DataFrame
    """The run's evaluations and training scalars, tidy (``results.load_run``)."""

    def of_kind(self, kind: str) -> list[dict[str, Any]]:
        """Returns the run's events of one kind, in order."""
        return [e for e in self.events if e.get("kind") == kind]


@dataclass(frozen=True)
class Assets:
    """Where one page's images go: ``folder`` on disk, ``href`` the same folder relative to
    the page (so the site opens from disk and can be moved whole)."""

    folder: Path
    href: str


def esc(value: Any) -> str:
    """Returns ``value`` as text safe inside HTML elements and quoted attributes."""
    return html.escape("" if value is None else str(value), quote=True)


def table(head: Sequence[str], rows: Iterable[Sequence[str]], cls: str = "") -> str:
    """Returns an HTML table; ``head`` is plain text, ``rows`` cells are HTML already."""
    attr = f' class="{cls}"' if cls else ""
    lines = [f"<table{attr}><thead><tr>"
             + "".join(f"<th>{esc(h)}</th>" for h in head) + "</tr></thead><tbody>"]
    lines += ["<tr>" + "".join(f"<td>{cell}</td>" for cell in row) + "</tr>" for row in rows]
    return "\n".join(lines) + "\n</tbody></table>"


def section(anchor: str, title: str, body: str) -> str:
    """Returns a titled section whose id the page's contents link to."""
    return f'<section id="{esc(anchor)}">\n<h2>{esc(title)}</h2>\n{body}\n</section>'


def page(title: str, body: str, css_href: str) -> str:
    """Returns a whole HTML page; ``css_href`` is the stylesheet relative to it."""
    return ("<!DOCTYPE html>\n<html lang=\"en\">\n<head>\n<meta charset=\"utf-8\">\n"
            f"<meta name=\"generator\" content=\"{GENERATOR}\">\n"
            f"<title>{esc(title)}</title>\n<link rel=\"stylesheet\" href=\"{esc(css_href)}\">\n"
            f"</head>\n<body>\n{body}\n</body>\n</html>\n")


def percent(value: Any) -> str:
    """Returns a success rate as "45.0%", or "-" when there is none."""
    return "-" if value is None or pd.isna(value) else f"{100 * float(value):.1f}%"


def model_label(model: str) -> str:
    """Returns a model string, marked when an offline stand-in answered it."""
    return f"{model} ({STANDIN_TAG})" if is_standin(model) else str(model)


def _flat(d: dict[str, Any], prefix: str = "") -> list[tuple[str, Any]]:
    rows: list[tuple[str, Any]] = []
    for key, value in sorted(d.items()):
        if isinstance(value, dict) and value:
            rows += _flat(value, f"{prefix}{key}.")
        else:
            rows.append((f"{prefix}{key}", value))
    return rows


def dict_table(d: dict[str, Any]) -> str:
    """Returns a key/value table of a (nested) dict, nested keys dotted."""
    def shown(value: Any) -> str:
        return value if isinstance(value, str) else json.dumps(value, default=str)
    return table(("key", "value"), ((f"<code>{esc(k)}</code>", esc(shown(v)))
                                    for k, v in _flat(d)), "kv")


def header_section(run: RunData) -> str:
    """Returns the run's identity, status, final success and models (stand-ins named)."""
    m = run.manifest
    error_rate = float(m.get("config", {}).get("fm", {}).get("standin_error_rate", 0.0))
    rows = [("status", esc(m.get("status"))),
            ("final success", percent(m.get("final", {}).get("success_rate"))
             + esc(f" at step {m['final']['step']}" if "step" in m.get("final", {}) else "")),
            ("models", esc(describe_models(m.get("fm_models", {}), error_rate))),
            ("run folder", f"<code>{esc(run.run_dir)}</code>")]
    body = table(("", ""), ((f"<b>{k}</b>", v) for k, v in rows), "kv")
    if any(is_standin(model) for model in m.get("fm_models", {}).values()):
        body = (f'<p class="standin">This run\'s foundation-model answers came from '
                f"{STANDIN_TAG} models, not live ones.</p>\n" + body)
    if m.get("error"):
        body += f"\n<p class=\"error\">{esc(m['error'])}</p>"
    return body


def _program(run: RunData, file: str | None) -> str | None:
    if not file:
        return None
    # Only the name: a file field must not reach outside the run's reward_versions folder.
    path = run.run_dir / REWARD_VERSIONS / Path(file).name
    return path.read_text(encoding="utf-8", errors="replace") if path.is_file() else None


def _diff(old: str, new: str, old_name: str, new_name: str) -> str:
    lines = difflib.unified_diff(old.splitlines(), new.splitlines(), old_name, new_name,
                                 lineterm="")
    styled = []
    for k, line in enumerate(lines):
        # The first two lines name the versions ("--- v1", "+++ v2"); they add nothing.
        cls = ("hunk" if k < 2 or line.startswith("@@") else "add" if line.startswith("+")
               else "del" if line.startswith("-") else "")
        styled.append(f'<span class="{cls}">{esc(line)}</span>' if cls else esc(line))
    return "\n".join(styled) or "(no change)"


def reward_section(run: RunData) -> str:
    """Returns every reward version's program, its diff against the one before, and the
    step it took effect from (the ``reward_version`` events)."""
    files = {e.get("version"): e.get("file") for e in run.of_kind("reward_attempt")
             if e.get("accepted")}
    versions = run.of_kind("reward_version")
    if not versions:
        return "<p>This run wrote no reward programs.</p>"
    parts, previous = [], None
    for event in versions:
        version = event.get("version")
        text = _program(run, files.get(version))
        parts.append(f'<h3 id="reward-v{esc(version)}">version {esc(version)}: from step '
                     f"{esc(event.get('step'))} ({esc(event.get('reason', ''))})</h3>")
        if text is None:
            parts.append(f"<p class=\"error\">program file {esc(files.get(version))} not "
                         "found in the run folder</p>")
            continue
        parts.append(f'<pre class="program">{esc(text)}</pre>')
        if previous is not None:
            old_version, old_text = previous
            diff = _diff(old_text, text, f"v{old_version}", f"v{version}")
            parts.append(f"<p>Changes from version {esc(old_version)}:</p>\n"
                         f'<pre class="diff">{diff}</pre>')
        previous = (version, text)
    kept = run.of_kind("reward_kept")
    if kept:
        parts.append(f"<p>{len(kept)} refinement(s) kept the current version "
                     f"(first reason: {esc(kept[0].get('reason'))}).</p>")
    return "\n".join(parts)


def _frames(run: RunData, step: Any, assets: Assets) -> str:
    found = []
    # A step that is not a plain number names no frame file (and never reaches a glob).
    pattern = f"{step}_*.png" if str(step).isdigit() else None
    for path in (run.run_dir / CRITIC_FRAMES).glob(pattern) if pattern else ():
        match = _FRAME.fullmatch(path.name)
        if match and match.group(1) == str(step):
            found.append((int(match.group(2)), path))
    if not found:
        return '<p class="note">no frames kept for this call</p>'
    (assets.folder / "frames").mkdir(parents=True, exist_ok=True)
    images = []
    for i, path in sorted(found):
        name = f"{step}_{i}.png"  # digits only: the pattern matched str(step)
        shutil.copyfile(path, assets.folder / "frames" / name)
        images.append(f'<img src="{esc(assets.href)}/frames/{name}" '
                      f'alt="frame {i} shown to the critic at step {esc(step)}">')
    return '<div class="frames">' + "".join(images) + "</div>"


def critic_section(run: RunData, assets: Assets) -> str:
    """Returns each critic call (a ``stagnation`` event): its step, diagnosis and the frames
    it was shown beside it, copied into the site."""
    calls = run.of_kind("stagnation")
    if not calls:
        return "<p>This run made no critic calls.</p>"
    kept = (run.run_dir / CRITIC_FRAMES).is_dir()
    parts = [] if kept else [f'<p class="note">{NO_FRAMES}.</p>']
    for k, event in enumerate(calls[:CRITIC_ROWS]):
        step = event.get("step")
        frames = _frames(run, step, assets) if kept else f'<p class="note">{NO_FRAMES}</p>'
        facts = (f"step {esc(step)}, reward version {esc(event.get('reward_version', '-'))}, "
                 f"accepted: {esc(event.get('accepted', '-'))}")
        parts.append(f'<div class="critic" id="critic-{k}"><div class="diagnosis">'
                     f"<h3>critic call {k + 1}</h3><p class=\"facts\">{facts}</p>"
                     f"<p>{esc(event.get('diagnosis', ''))}</p></div>{frames}</div>")
    if len(calls) > CRITIC_ROWS:
        parts.append(f"<p>{len(calls) - CRITIC_ROWS} more critic calls left out "
                     f"(all {len(calls)} are in events.jsonl).</p>")
    return "\n".join(parts)


def _role_summary(calls: list[dict[str, Any]]) -> str:
    rows = []
    for role in sorted({str(c.get("role")) for c in calls}):
        mine = [c for c in calls if str(c.get("role")) == role]
        latency = [float(c["latency_s"]) for c in mine if c.get("latency_s") is not None]
        tokens = sum(int(c.get("tokens") or 0) for c in mine)
        cached = sum(1 for c in mine if c.get("cached"))
        models = sorted({model_label(str(c.get("model"))) for c in mine})
        rows.append((esc(role), str(len(mine)), str(len(mine) - cached), str(cached),
                     esc(", ".join(models)),
                     f"{sum(latency) / len(latency):.3f}" if latency else "-",
                     f"{sum(latency):.1f}", str(tokens)))
    return table(("role", "calls", "live", "cached", "models", "mean latency (s)",
                  "total latency (s)", "tokens"), rows)


def fm_section(events: list[dict[str, Any]]) -> str:
    """Returns the FM calls: a summary per role, then the first ``FM_ROWS`` one by one."""
    calls = [e for e in events if e.get("kind") == "fm_call"]
    if not calls:
        return "<p>This run made no foundation-model calls.</p>"
    rows = []
    for c in calls[:FM_ROWS]:
        model = str(c.get("model"))
        latency = c.get("latency_s")
        rows.append((esc(c.get("step")), esc(c.get("role")), esc(c.get("stage", "-")),
                     esc(model), STANDIN_TAG if is_standin(model) else "live model",
                     "cached" if c.get("cached") else "live",
                     "-" if latency is None else f"{float(latency):.3f}",
                     esc(c.get("tokens", "-")), str(len(c.get("images") or ()))))
    shown = (f"All {len(calls)} calls, in order:" if len(calls) <= FM_ROWS else
             f"The first {FM_ROWS} of {len(calls)} calls, in order; "
             f"{len(calls) - FM_ROWS} left out (all are in events.jsonl):")
    return (_role_summary(calls) + f"\n<p>{shown}</p>\n"
            + table(("step", "role", "stage", "model", "stand-in", "answer", "latency (s)",
                     "tokens", "images"), rows, "calls"))


def refusals_section(run: RunData) -> str:
    """Returns the reward programs the sandbox refused: category, message, the program."""
    refused = [e for e in run.of_kind("reward_attempt") if not e.get("accepted")]
    if not refused:
        return "<p>The sandbox refused no reward program.</p>"
    rows = []
    for e in refused:
        text = _program(run, e.get("file"))
        program = ("-" if text is None else
                   f"<details><summary>{esc(e.get('file'))}</summary>"
                   f'<pre class="program">{esc(text)}</pre></details>')
        rows.append((esc(e.get("step")), esc(e.get("version")), esc(e.get("attempt")),
                     esc(e.get("category")), esc(e.get("message")), program))
    return table(("step", "version", "attempt", "category", "message", "program"), rows)


def config_section(manifest: dict[str, Any]) -> str:
    """Returns the resolved config (``manifest["config"]``), one table per part."""
    config = manifest.get("config") or {}
    if not config:
        return "<p>The manifest records no config.</p>"
    parts = []
    for part, values in sorted(config.items()):
        body = dict_table(values) if isinstance(values, dict) else esc(json.dumps(values))
        parts.append(f"<h3>{esc(part)}</h3>\n{body}")
    overrides = manifest.get("overrides") or []
    if overrides:
        parts.insert(0, "<p>Overrides: " + ", ".join(f"<code>{esc(o)}</code>"
                                                    for o in overrides) + "</p>")
    return "\n".join(parts)


def provenance_section(manifest: dict[str, Any]) -> str:
    """Returns where the run came from: git commit and dirty flag, package versions,
    machine, numerics, profile and times."""
    git = manifest.get("git") or {}
    dirty = {True: "yes: the code had uncommitted changes", False: "no",
             None: "unknown"}.get(git.get("dirty"), str(git.get("dirty")))
    facts = {"run id": manifest.get("run_id"), "git commit": git.get("commit", "unknown"),
             "dirty": dirty, "profile": manifest.get("profile"),
             "profile file": manifest.get("profile_file"), "FM cache mode": manifest.get("fm_mode"),
             "created": manifest.get("created"), "finished": manifest.get("finished"),
             "attempts": manifest.get("attempts")}
    parts = [table(("", ""), ((f"<b>{esc(k)}</b>", esc(v)) for k, v in facts.items()), "kv")]
    for key, title in (("versions", "package versions"), ("machine", "machine"),
                       ("numerics", "numerics")):
        parts.append(f"<h3>{title}</h3>\n" + (dict_table(manifest[key]) if manifest.get(key)
                                              else "<p>not recorded by this run</p>"))
    if manifest.get("traceback"):
        parts.append(f'<h3>traceback</h3>\n<pre>{esc(manifest["traceback"])}</pre>')
    return "\n".join(parts)
