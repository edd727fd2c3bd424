"""Reward reflection (Ma et al. 2023, "Eureka", section 3.3): training statistics of a program.

Eureka shows the coder, instead of frames, how the current reward program behaved in
training: the task's success rate and the values each reward component took. Here a program
written as a sum of named terms (top-level assignments ``term_<name> = ...`` in the function
body) is split by an AST rewrite into one variant per term, each returning that term; every
variant goes through the sandbox (``compile_reward``) like any generated program, never plain
``exec``. The terms and the total are evaluated on a fixed-size sample of recent high-level
windows (drawn with the caller's seeded generator, so a replayed run draws the same sample),
and ``render_table`` writes the statistics as the plain-text table the prompt carries;
``parse_table`` reads it back (the offline stand-in reads the prompt, as a model would).
"""

from __future__ import annotations

import ast
import re
from dataclasses import dataclass

import numpy as np

from benchmark.floor.reward_code import RewardCodeError, RewardProgram, compile_reward
from methods.core.hierarchy import TwoLevelLearner

TERM_PREFIX = "term_"
"""Variables of the function body whose names start so are the program's reward terms."""
TOTAL = "total"
"""The row of the table that holds what the program returns."""
_NP = "reward_stats_np"
"""The alias under which a term variant imports numpy (to broadcast the term to (N,))."""


@dataclass(frozen=True)
class TermStats:
    """Statistics of one reward component over the sample; None where its variant was refused."""

    name: str
    mean: float | None
    std: float | None
    min: float | None
    max: float | None
    note: str = ""
    """Why there are no values (the sandbox's category), empty otherwise."""


@dataclass(frozen=True)
class Reflection:
    """What the coder is shown about the current program (Eureka's reward reflection)."""

    version: int
    """The program's reward version."""
    success_rate: float
    """Training success over the last ``window`` episodes."""
    window: int
    """Episodes in ``success_rate``."""
    episodes: int
    """Training episodes played while this version was in force."""
    samples: int
    """High-level windows the components were evaluated on."""
    terms: tuple[TermStats, ...]
    """One row per ``term_`` variable, in the program's order, then the total."""


def _function(tree: ast.Module, function: str) -> ast.FunctionDef:
    """Returns the reward function's definition (the sandbox has checked that it exists)."""
    for stmt in tree.body:
        if isinstance(stmt, ast.FunctionDef) and stmt.name == function:
            return stmt
    raise RewardCodeError("signature", f"the program defines no function `{function}`")


def term_names(source: str, function: str) -> list[str]:
    """Returns the program's terms: the ``term_<name>`` variables assigned at the top level of
    the function body, in order (empty for a program written as a single expression)."""
    names: list[str] = []
    for stmt in _function(ast.parse(source), function).body:
        if isinstance(stmt, ast.Assign) and len(stmt.targets) == 1:
            target = stmt.targets[0]
            if (isinstance(target, ast.Name) and target.id.startswith(TERM_PREFIX)
                    and target.id not in names):
                names.append(target.id)
    return names


class _ReturnTerm(ast.NodeTransformer):
    """Replaces every ``return`` of one function (not of functions nested in it) by one that
    returns a term; in a batched program broadcast to (N,), as a constant term may be."""

    def __init__(self, term: str, first_arg: str, batched: bool) -> None:
        value = f"{_NP}.asarray({term}) * 1.0"
        if batched:  # a per-row program's scalar must stay one, or it would pass as batched
            value = f"{_NP}.broadcast_to({value}, {_NP}.shape({first_arg})[:1])"
        self.value = ast.parse(value, mode="eval").body

    def visit_FunctionDef(self, node: ast.FunctionDef) -> ast.FunctionDef:
        return node  # a helper defined inside keeps its own returns

    def visit_Lambda(self, node: ast.Lambda) -> ast.Lambda:
        return node

    def visit_Return(self, node: ast.Return) -> ast.Return:
        return ast.copy_location(ast.Return(value=self.value), node)


def term_variant(source: str, function: str, term: str, batched: bool = True) -> str:
    """Returns the program rewritten to return ``term`` instead of its total (``batched``:
    whether the program takes whole batches, as the sandbox found)."""
    tree = ast.parse(source)
    fn = _function(tree, function)
    if not fn.args.args:
        raise RewardCodeError("signature", f"`{function}` takes no arguments")
    rewrite = _ReturnTerm(term, fn.args.args[0].arg, batched)
    fn.body = [rewrite.visit(stmt) for stmt in fn.body]
    tree.body.insert(0, ast.Import(names=[ast.alias(name="numpy", asname=_NP)]))
    return ast.unparse(ast.fix_missing_locations(tree)) + "\n"


def compile_terms(source: str, task,
                  batched: bool = True) -> dict[str, RewardProgram | RewardCodeError]:
    """Compiles one variant per term through the sandbox; a refused variant maps to the
    sandbox's error (a program the sandbox refuses as a whole is refused here too)."""
    function = task.reward_signature.function
    variants: dict[str, RewardProgram | RewardCodeError] = {}
    for name in term_names(source, function):
        try:
            variants[name] = compile_reward(term_variant(source, function, name, batched),
                                            task)
        except RewardCodeError as exc:
            variants[name] = exc
    return variants


def recent_inputs(learner: TwoLevelLearner, episodes: int, n: int,
                  rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Draws ``n`` windows of the latest ``episodes`` training episodes from the learner's
    high-level buffer; returns the program's inputs for them (next_achieved, subgoal, goal),
    the subgoal being the proposal as made and the goal the episode's own, as in training."""
    buf, sub = learner.high_buffer, learner.sub
    recent = min(episodes, buf.size)
    if recent == 0:
        raise ValueError("the high-level buffer holds no episode yet")
    slots = (buf.next_slot - 1 - np.arange(recent)) % buf.capacity
    ep = slots[rng.integers(0, recent, n)]
    length = buf.length[ep]
    w = (rng.random(n) * -(-length // buf.k)).astype(np.int64)
    end = np.minimum((w + 1) * buf.k, length)
    next_achieved, start = buf.achieved[ep, end], buf.achieved[ep, w * buf.k]
    subgoal = sub.embed(sub.from_action(buf.action[ep, w], sub.project(start)), next_achieved)
    return next_achieved, subgoal, buf.goal[ep, w]


def _stats(name: str, values: np.ndarray) -> TermStats:
    return TermStats(name, float(values.mean()), float(values.std()), float(values.min()),
                     float(values.max()))


def term_statistics(program: RewardProgram, task,
                    inputs: tuple[np.ndarray, np.ndarray, np.ndarray]) -> tuple[TermStats, ...]:
    """Returns the statistics of every term of ``program`` and of its total on ``inputs``."""
    rows = []
    for name, variant in compile_terms(program.source, task, program.batched).items():
        if isinstance(variant, RewardCodeError):
            rows.append(TermStats(name, None, None, None, None, f"refused: {variant.category}"))
        else:
            rows.append(_stats(name, np.asarray(variant(*inputs))))
    rows.append(_stats(TOTAL, np.asarray(program(*inputs))))
    return tuple(rows)


def render_table(reflection: Reflection) -> str:
    """Writes the reflection as the plain-text table the prompt carries."""
    r = reflection
    lines = [f"success rate: {r.success_rate:.2f} over the last {r.window} training episodes "
             f"({r.episodes} episodes trained with version {r.version})",
             f"reward components on {r.samples} high-level windows of those episodes:",
             "",
             f"{'component':<28} {'mean':>11} {'std':>11} {'min':>11} {'max':>11}"]
    for t in r.terms:
        if t.mean is None:
            lines.append(f"{t.name:<28} {'n/a':>11} ({t.note})")
        else:
            cells = " ".join(f"{v:>11.4g}" for v in (t.mean, t.std, t.min, t.max))
            lines.append(f"{t.name:<28} {cells}")
    return "\n".join(lines)


_SUCCESS = re.compile(r"^success rate: ([-\d.]+) over the last (\d+) training episodes "
                      r"\((\d+) episodes trained with version (\d+)\)$", re.M)
_SAMPLES = re.compile(r"^reward components on (\d+) high-level windows.*\n\n.*\n", re.M)


def parse_table(text: str) -> Reflection | None:
    """Reads a table ``render_table`` wrote out of a prompt's text; None when it has none."""
    head, samples = _SUCCESS.search(text), _SAMPLES.search(text)
    if head is None or samples is None:
        return None
    rows = []
    for line in text[samples.end():].splitlines():
        cells = line.split()
        if len(cells) < 2:  # the table ends at the first blank line
            break
        try:
            mean, std, low, high = (float(v) for v in cells[1:5])
        except ValueError:  # a term with no values (its variant was refused)
            continue
        rows.append(TermStats(cells[0], mean, std, low, high))
    return Reflection(int(head.group(4)), float(head.group(1)), int(head.group(2)),
                      int(head.group(3)), int(samples.group(1)), tuple(rows))
