"""Offline stand-ins for the four FM roles: deterministic programs, no network.

``surrogate/coder`` composes reward programs from the task's reward API (a sparse version 1,
then refinements that add the dense terms a diagnosis calls for); ``surrogate/critic`` turns
the failed episode's privileged summary (``context``) into a short physical diagnosis;
``surrogate/policy`` and ``surrogate/planner`` answer from the state summary. Each answers
as a live model would (prose around a fenced block), so one extraction path serves both.
Their per-task knowledge is the ``StandInKnowledge`` next to each task. They are stand-ins,
not foundation models, and every result made with them says so.
"""

from __future__ import annotations

import json
import re
import textwrap
from typing import Any

from benchmark.fm.errors import FMError

SURROGATE_VERSION = 1
TERM_MARK = re.compile(r"#\s*term:\s*(\w+)")


def _knowledge(model: str, context: Any):
    from envs import get_task

    if not isinstance(context, dict) or "task" not in context or "stage" not in context:
        raise FMError(f"the offline stand-in '{model}' needs context={{'task': ..., 'stage': ...}}"
                      " (and the stage's fields); live models ignore context")
    task = get_task(context["task"])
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

    Bump ``SURROGATE_VERSION`` (or a task's ``StandInKnowledge.version``) whenever what a
    stand-in answers changes, so caches and cassettes never replay a stale stand-in answer.
    """
    from envs import get_task

    task = get_task(task_name)
    return f"{SURROGATE_VERSION}.{task.standin.version if task.standin else 0}"


def _pick_term(task, used: list[str], diagnosis: str) -> str | None:
    unused = [t for t in task.standin.dense_terms if t.name not in used]
    text = diagnosis.lower()
    for term in unused:
        if any(k.lower() in text for k in term.keywords):
            return term.name
    return unused[0].name if unused else None


def _code_answer(lead: str, code: str) -> str:
    return f"{lead}\n\n```python\n{code}```\n"


def _coder(model: str, context: dict) -> str:
    task, _ = _knowledge(model, context)
    stage, version = context["stage"], int(context.get("version", 1))
    if stage == "initial":
        return _code_answer("Stand-in coder: a first, sparse reward from the instruction.",
                            compose_program(task, [], version))
    used = TERM_MARK.findall(str(context.get("program", context.get("code", ""))))
    if stage == "repair":
        return _code_answer("Stand-in coder: the program rewritten from its terms.",
                            compose_program(task, used, version))
    if stage == "vlm_only":
        diagnosis = task.standin.diagnose(context["summary"])
    elif stage == "refine":
        diagnosis = str(context.get("diagnosis", ""))
    else:
        raise FMError(f"stand-in coder: unknown stage '{stage}'")
    term = _pick_term(task, used, diagnosis)
    terms = used + ([term] if term else [])
    why = f"added term '{term}'" if term else "no further terms to add; program kept"
    lead = (f"Diagnosis: {diagnosis}\n" if stage == "vlm_only" else "") + f"Stand-in coder: {why}."
    return _code_answer(lead, compose_program(task, terms, version, notes=diagnosis))


def answer(model: str, role: str, messages: list[dict], context: Any) -> str:
    """Returns the stand-in's answer text for ``role``."""
    task, knowledge = _knowledge(model, context)
    if role == "coder" or context.get("stage") == "vlm_only":  # the single VLM writes code too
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
