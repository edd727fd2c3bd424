"""Offline stand-ins for the four FM roles: deterministic programs, no network.

``surrogate/coder`` composes reward programs from the task's reward API (a sparse version 1,
then refinements that add the dense terms a diagnosis calls for) and plays L2R's two stages
(a motion description from the task's terms, then weights for the terms it names);
``surrogate/critic`` turns the failed episode's privileged summary (``context``) into a short
physical diagnosis; ``surrogate/policy`` and ``surrogate/planner`` answer from the state
summary. Each answers as a live model would (prose around a fenced block), so one extraction
path serves both.
Their per-task knowledge is the ``StandInKnowledge`` next to each task. They are stand-ins,
not foundation models, and every result made with them says so.
"""

from __future__ import annotations

import json
import re
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from benchmark.fm.errors import FMError
from benchmark.fm.prompts import STAGES
from benchmark.registry import Registry

STANDIN_VERSION = 1
TERM_MARK = re.compile(r"#\s*term:\s*(\w+)")


STANDIN_TASKS: Registry[Any] = Registry("task")
"""Every registered task, by name, as the stand-ins see it: ``envs.base.register_task`` adds
each ``TaskSpec`` here, so the floor never imports ``envs`` (the stand-ins only read a task's
name, instruction, reward signature, success threshold and ``standin`` knowledge)."""


@dataclass(frozen=True)
class DenseTerm:
    """A reward term the offline stand-in coder can add when a diagnosis calls for it."""

    name: str
    """Identifier written into the program as ``# term: <name>`` (how refinements see it)."""
    keywords: tuple[str, ...]
    """Words of a critic diagnosis that call for this term (any one suffices)."""
    expression: str
    """A NumPy expression over the signature's arguments giving shape (N,)."""
    weight: float
    """Weight of the term in the reward sum."""
    why: str
    """One-line comment explaining the term, written above it."""


@dataclass(frozen=True)
class StandInKnowledge:
    """What the offline stand-in models know about one task (kept next to the task).

    The stand-ins are deterministic programs, not foundation models; results made with them
    are labelled as such wherever they appear.
    """

    sparse_expression: str
    """Expression of the first (version 1) reward: the sparse success signal."""
    dense_terms: tuple[DenseTerm, ...]
    """Terms refinements may add, in order of preference."""
    diagnose: Callable[[dict[str, Any]], str]
    """Critic: privileged episode summary -> one-or-two-sentence physical diagnosis."""
    policy_action: Callable[[dict[str, Any]], list[float]] | None = None
    """Code-as-policies stand-in: observation (dict of lists) -> action."""
    next_waypoint: Callable[[dict[str, Any]], list[float]] | None = None
    """Planner stand-in: observation (dict of lists) -> next waypoint (a subgoal)."""
    version: int = 1
    """Bump when the stand-ins' answers on this task change (it is part of their cache key)."""


def _task(name: str) -> Any:
    if name not in STANDIN_TASKS:
        raise FMError(f"the offline stand-ins know no task '{name}' (tasks register with them "
                      "when the envs package is imported; known: "
                      f"{', '.join(STANDIN_TASKS.names()) or 'none'})")
    return STANDIN_TASKS.get(name)


def _knowledge(model: str, context: Any):
    if not isinstance(context, dict) or "task" not in context or "stage" not in context:
        raise FMError(f"the offline stand-in '{model}' needs context={{'task': ..., 'stage': ...}}"
                      " (and the stage's fields); live models ignore context")
    task = _task(context["task"])
    if task.standin is None:
        raise FMError(f"task '{task.name}' has no stand-in knowledge (TaskSpec.standin)")
    return task, task.standin


def compose_program(task, terms: list[str], version: int, notes: str = "") -> str:
    """Writes a reward program: the sparse signal plus the named dense terms, batched."""
    sig = task.reward_signature
    by_name = {t.name: t for t in task.standin.dense_terms}
    lines = ["import numpy as np", "", "",
             f"def {sig.function}({', '.join(sig.args)}):",
             f'    """Reward program version {version} for \'{task.name}\' (offline stand-in).',
             "",
             "    Inputs are batches with a leading dimension N; the result has shape (N,).",
             '    """']
    if notes:
        lines += [f"    # {line}" for line in textwrap.wrap(f"Refined after: {notes}", 88)]
    lines += ["    # Sparse success signal: 0 once the goal is reached, -1 before.",
              f"    reward = {task.standin.sparse_expression}"]
    for name in terms:
        term = by_name[name]
        lines += [f"    # term: {term.name} -- {term.why}",
                  f"    reward = reward + {term.weight!r} * ({term.expression})"]
    lines.append("    return reward")
    return "\n".join(lines) + "\n"


def standin_version(task_name: str) -> str:
    """Returns the version of the stand-ins' behaviour on a task (part of their cache keys).

    Bump ``STANDIN_VERSION`` (or a task's ``StandInKnowledge.version``) whenever what a
    stand-in answers changes, so caches and cassettes never replay a stale stand-in answer.
    """
    task = _task(task_name)
    return f"{STANDIN_VERSION}.{task.standin.version if task.standin else 0}"


def _pick_term(task, used: list[str], diagnosis: str) -> str | None:
    unused = [t for t in task.standin.dense_terms if t.name not in used]
    text = diagnosis.lower()
    for term in unused:
        if any(k.lower() in text for k in term.keywords):
            return term.name
    return unused[0].name if unused else None


def _code_answer(lead: str, code: str) -> str:
    return f"{lead}\n\n```python\n{code}```\n"


def mentions(name: str, text: str) -> bool:
    """True where ``name`` appears in ``text`` as a whole word (goal_distance is not in
    subgoal_distance)."""
    return re.search(rf"\b{re.escape(name.lower())}\b", text) is not None


def refine_answer(task: Any, context: dict[str, Any], diagnosis: str,
                  show_diagnosis: bool = False) -> str:
    """The stand-in coder's version m+1: the current program's terms plus the one the
    diagnosis calls for (``show_diagnosis``: the answer opens with the diagnosis, as a single
    VLM that diagnoses and rewrites in one answer would)."""
    version = int(context.get("version", 1))
    used = TERM_MARK.findall(str(context.get("program", context.get("code", ""))))
    term = _pick_term(task, used, diagnosis)
    terms = used + ([term] if term else [])
    why = f"added term '{term}'" if term else "no further terms to add; program kept"
    lead = (f"Diagnosis: {diagnosis}\n" if show_diagnosis else "") + f"Stand-in coder: {why}."
    return _code_answer(lead, compose_program(task, terms, version, notes=diagnosis))


def _declared_standin(stage: str) -> Any:
    """Returns the stand-in answer a method declared with its stage, or None."""
    return STAGES.get(stage).standin if stage in STAGES else None


def _coder(model: str, context: dict) -> str:
    task, _ = _knowledge(model, context)
    stage, version = context["stage"], int(context.get("version", 1))
    if stage == "initial":
        return _code_answer("Stand-in coder: a first, sparse reward from the instruction.",
                            compose_program(task, [], version))
    if stage == "repair":
        used = TERM_MARK.findall(str(context.get("program", context.get("code", ""))))
        return _code_answer("Stand-in coder: the program rewritten from its terms.",
                            compose_program(task, used, version))
    if stage == "refine":
        return refine_answer(task, context, str(context.get("diagnosis", "")))
    raise FMError(f"stand-in coder: unknown stage '{stage}'")


def answer(model: str, role: str, messages: list[dict], context: Any) -> str:
    """Returns the stand-in's answer text for ``role``."""
    task, knowledge = _knowledge(model, context)
    # A stage a method declared with its own stand-in answer is answered by it; a single VLM
    # (a critic-role model writing programs) answers the code-writing stages as the coder would.
    declared = _declared_standin(str(context.get("stage")))
    if declared is not None:
        return declared(task, context)
    if role == "coder" or context.get("stage") in ("initial", "refine", "repair"):
        return _coder(model, context)
    if role == "critic":
        return knowledge.diagnose(context["summary"])
    if role in ("policy", "planner"):
        fn = knowledge.policy_action if role == "policy" else knowledge.next_waypoint
        if fn is None:
            raise FMError(f"task '{task.name}' has no stand-in {role}")
        values = [round(float(v), 4) for v in fn(context["state"])]
        return f"Stand-in {role}:\n\n```json\n{json.dumps(values)}\n```\n"
    raise FMError(f"stand-in: unknown role '{role}'")
