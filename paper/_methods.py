"""What every figure and table says about a method, in one place: its family and line style,
whether its model was a scripted stand-in, and which methods the offline stand-ins cannot
tell apart. Reads stored run folders only.
"""

from __future__ import annotations

import csv
import hashlib
import io
import itertools
from collections import defaultdict
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path

from benchmark.floor.errors import RsbenchError
from benchmark.floor.fm.backends import is_standin
from benchmark.harness.results import CONTROL_ROLES, SCRIPTED
from benchmark.harness.run_folder import EVALS, find_runs, read_attempts, read_manifest

STUDY_PROFILE = "budget"
"""The budget study's profile (issue 18): ``fig_budget`` draws its runs."""

PAPER_TASKS = ("maze", "pick_place", "bin", "kitchen")
"""The paper's four tasks, in the order its figures take them; other tasks (the case study's
maze_wall, reach, Meta-World) follow in name order."""


CASE_STUDY_TASK = "maze_wall"
"""The case study's task (RQ4), which figures title as such."""


def task_title(task: str) -> str:
    """A panel's title: the task's name, the case study's marked."""
    return f"{task} (case study)" if task == CASE_STUDY_TASK else task


def task_order(tasks: Iterable[str]) -> list[str]:
    """``tasks`` in the figures' order: the paper's four first, then the rest by name."""
    rank = {t: i for i, t in enumerate(PAPER_TASKS)}
    return sorted(set(tasks), key=lambda t: (rank.get(t, len(rank)), t))


# --- families and styles ---------------------------------------------------------------------

FAMILY_LINESTYLE: dict[str, str | tuple] = {
    "FM reward synthesis": "-",
    "model in the loop": "--",
    "hierarchical / imitation": "-.",
    "flat": ":",
    "other": (0, (5, 1, 1, 1, 1, 1)),  # dash-dot-dot: a method this table does not know yet
}
"""Line style of each method family, so 14+ lines stay apart where colours repeat."""

DEFAULT_FAMILY = "other"

METHOD_STYLE: dict[str, tuple[str, str]] = {
    "vgrs": ("FM reward synthesis", "C3"),
    "llm_static": ("FM reward synthesis", "C0"),
    "eureka": ("FM reward synthesis", "C2"),
    "l2r": ("FM reward synthesis", "C4"),
    "vlm_only": ("FM reward synthesis", "C1"),
    "cap": ("model in the loop", "C9"),
    "direct_vlm": ("model in the loop", "C6"),
    "hac": ("hierarchical / imitation", "C5"),
    "hier": ("hierarchical / imitation", "C8"),
    "saga": ("hierarchical / imitation", "C1"),
    "raps": ("hierarchical / imitation", "C0"),
    "dac": ("hierarchical / imitation", "C2"),
    "sac": ("flat", "C7"),
    "random": ("flat", "k"),
}
"""Family and colour of every method. Colours are unique within a family; across families
the line style tells two methods of one colour apart."""

_SPARE_COLOURS = ("#9edae5", "#c5b0d5", "#f7b6d2", "#dbdb8d", "#c49c94", "#ffbb78")
"""tab20's light tones, for methods missing from ``METHOD_STYLE`` (in name order)."""


@dataclass(frozen=True)
class Style:
    """How one method is drawn."""

    family: str
    color: str
    linestyle: str | tuple


def style(method: str, shown: Iterable[str] = ()) -> Style:
    """Returns ``method``'s style; an unknown method gets the default family and a spare
    colour picked by its rank among the unknown methods in ``shown``."""
    if method in METHOD_STYLE:
        family, colour = METHOD_STYLE[method]
        return Style(family, colour, FAMILY_LINESTYLE[family])
    unknown = sorted({m for m in shown if m not in METHOD_STYLE} | {method})
    colour = _SPARE_COLOURS[unknown.index(method) % len(_SPARE_COLOURS)]
    return Style(DEFAULT_FAMILY, colour, FAMILY_LINESTYLE[DEFAULT_FAMILY])


def ordered(methods: Iterable[str]) -> list[str]:
    """Sorts methods by family (in ``FAMILY_LINESTYLE`` order), then by name: legend order."""
    rank = {f: i for i, f in enumerate(FAMILY_LINESTYLE)}
    return sorted(set(methods), key=lambda m: (rank[style(m).family], m))


# --- scripted stand-ins ----------------------------------------------------------------------

_SCRIPTS = {"policy": "the task's scripted controller",
            "planner": "the task's scripted route planner"}
"""What answers each control-loop role offline (benchmark/floor/fm/standins.py), for footnotes."""

Cell = tuple[str, str, str]
"""(profile, task, method), as ``benchmark.harness.results.CELL``."""


def scripted_cells(results: Path | Iterable[Path]) -> dict[Cell, str]:
    """Returns the cells whose runs had a control-loop role (``CONTROL_ROLES``) answered by
    an offline stand-in, each with what answered it ("policy: the task's scripted controller")."""
    out: dict[Cell, set[str]] = defaultdict(set)
    for run_dir in find_runs(results):
        m = read_manifest(run_dir)
        for role, model in m.get("fm_models", {}).items():
            if role in CONTROL_ROLES and is_standin(model):
                script = _SCRIPTS.get(role, "a script of the task")
                out[(m["profile"], m["task"], m["method"])].add(f"{role}: {script}")
    return {cell: "; ".join(sorted(what)) for cell, what in out.items()}


def scripted_note(used: Iterable[str]) -> str:
    """The footnote for cells of ``scripted_cells`` (``used``: its values)."""
    return (f"{SCRIPTED}: a model role answered offline by a script of the task "
            f"({'; '.join(sorted(set(used)))}); such a result measures the script, not a "
            "model")


def label(method: str, scripted: bool = False, coincides: bool = False) -> str:
    """A method's name as a legend or table shows it: "cap (scripted stand-in)", "vgrs ‡"."""
    return method + (f" ({SCRIPTED})" if scripted else "") + (f" {SAME_MARK}" if coincides else "")


# --- methods the stand-ins cannot tell apart -------------------------------------------------

SAME_MARK = "‡"
"""Marks a method whose evaluations coincide with another's (see ``coincidences``)."""

FEW_SEEDS_MARK = "†"
"""Marks a cell backed by fewer than ``MIN_SEEDS`` seeds."""

MIN_SEEDS = 5
"""Seeds a cell needs before its numbers are compared without a flag."""


@dataclass(frozen=True)
class Coincidence:
    """Two methods whose runs on one task are indistinguishable in the stored files."""

    profile: str
    task: str
    methods: tuple[str, str]
    """The two methods, in name order."""
    seeds: tuple[int, ...]
    """The seeds both have; every one coincides."""
    programs: bool
    """Whether the runs synthesized reward programs (then identical ones, version by version)."""

    def note(self) -> str:
        """The footnote a table or figure prints for it."""
        what = "identical evaluations" + (" and reward programs" if self.programs else "")
        return (f"{SAME_MARK} {self.methods[0]} = {self.methods[1]} on {self.task} "
                f"[{self.profile}] under the offline stand-ins: {what} on every seed "
                f"({', '.join(map(str, self.seeds))}); telling them apart needs live models")


def _varies(evals: bytes) -> bool:
    """Whether evaluations tell anything apart: not every row the same (success, return), as
    when every method fails at the time limit."""
    rows = csv.DictReader(io.StringIO(evals.decode("utf-8", "replace")))
    return len({(r.get("success_rate"), r.get("return")) for r in rows}) > 1


def _fingerprint(run_dir: Path, manifest: dict) -> tuple[bool, str] | None:
    """(whether it has reward programs, a hash of its evaluations (the bytes of evals.csv)
    and accepted reward programs (version and code, in order)); None: nothing to compare.

    Only runs whose every model is an offline stand-in count, and only with something that
    can differ: reward programs, or evaluations that vary. The programs are compared by their
    code, not their files: a saved file's header and the attempt log carry the model's prose
    (and, in runs made before timings moved to events, the probe's timing), which differ
    between identical programs.
    """
    models = manifest.get("fm_models") or {}
    if not models or not all(is_standin(m) for m in models.values()):
        return None
    try:
        evals = (run_dir / EVALS).read_bytes()
        attempts = read_attempts(run_dir)
    except RsbenchError:  # no reward programs in this run
        attempts = []
    except (OSError, ValueError):  # an unreadable file cannot vouch for identical runs
        return None
    accepted = [a for a in attempts if a.get("accepted")]
    if not accepted and not _varies(evals):
        return None
    digest = hashlib.sha256(evals)
    for a in accepted:
        digest.update(f"\0v{a.get('version')}\0{a.get('code')}".encode())
    return bool(accepted), digest.hexdigest()


def coincidences(results: Path | Iterable[Path]) -> list[Coincidence]:
    """Returns every pair of methods whose finished runs on a task coincide on every seed
    both have (at least one): byte-identical evals.csv and identical accepted reward programs,
    in runs made with offline stand-ins only (see ``_fingerprint``).

    Under the offline stand-ins two methods can reduce to the same computation (today a
    single VLM and the coder-critic pair get the same privileged diagnosis and the same
    coder); the tables and figures must then say that the comparison is not tested.
    """
    runs: dict[tuple[str, str], dict[str, dict[int, tuple[bool, str] | None]]] = defaultdict(
        lambda: defaultdict(dict))
    for run_dir in find_runs(results):
        m = read_manifest(run_dir)
        if m.get("status") == "finished":
            runs[(m["profile"], m["task"])][m["method"]][m["seed"]] = _fingerprint(run_dir, m)
    out = []
    for (profile, task), by_method in sorted(runs.items()):
        for a, b in itertools.combinations(sorted(by_method), 2):
            seeds = sorted(set(by_method[a]) & set(by_method[b]))
            prints = [by_method[a][s] for s in seeds]
            if seeds and all(p is not None and p == by_method[b][s]
                             for p, s in zip(prints, seeds)):
                programs = any(p is not None and p[0] for p in prints)
                out.append(Coincidence(profile, task, (a, b), tuple(seeds), programs))
    return out


def same_as(found: Iterable[Coincidence], profile: str, task: str, method: str,
            among: Iterable[str] | None = None) -> list[str]:
    """The methods (of ``among``, default all) that ``method`` coincides with on one task."""
    keep = None if among is None else set(among)
    out = []
    for c in found:
        if (c.profile, c.task) == (profile, task) and method in c.methods:
            other = c.methods[1] if c.methods[0] == method else c.methods[0]
            if keep is None or other in keep:
                out.append(other)
    return sorted(out)
