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
from benchmark.registry import Registry

SURROGATE_VERSION = 1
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

    Bump ``SURROGATE_VERSION`` (or a task's ``StandInKnowledge.version``) whenever what a
    stand-in answers changes, so caches and cassettes never replay a stale stand-in answer.
    """
    task = _task(task_name)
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


def _mentions(name: str, text: str) -> bool:
    """True where ``name`` appears in ``text`` as a whole word (goal_distance is not in
    subgoal_distance)."""
    return re.search(rf"\b{re.escape(name.lower())}\b", text) is not None


def _l2r_motion(task) -> str:
    """L2R's motion descriptor: the instruction, then the terms that shape the motion in the
    task's order, each with its purpose. Terms over the subgoal follow a plan, not the
    motion itself, so they are left out (and not named, so no weight goes to them)."""
    terms = [t for t in task.standin.dense_terms if not _mentions("subgoal", t.expression)]
    steps = [f"{i}. {t.why} (term: {t.name})" for i, t in enumerate(terms, 1)]
    body = "\n".join([f"Instruction: {task.instruction}", "Motion:", *steps,
                      "Done when: the task's success condition holds.",
                      "Terms that matter: " + (", ".join(t.name for t in terms) or "none")])
    return ("Stand-in motion descriptor: the instruction broken into the steps the task's "
            f"terms describe.\n\n```text\n{body}\n```\n")


def _l2r_params(task, context: dict) -> str:
    """L2R's reward coder: the default weight for every term the description names (or
    one of whose keywords it uses), and the task's own success threshold as the target."""
    text = str(context.get("description", "")).lower()
    weights = {t.name: t.weight for t in task.standin.dense_terms
               if _mentions(t.name, text) or any(k.lower() in text for k in t.keywords)}
    # Rounded so a threshold such as 0.06 - 0.025 reads 0.035, not 0.034999999999999996.
    params = {"weights": weights, "success_distance": round(task.success_threshold, 6)}
    return ("Stand-in coder: default weights for the terms the description names.\n\n"
            f"```json\n{json.dumps(params, indent=2)}\n```\n")


def _coder(model: str, context: dict) -> str:
    task, _ = _knowledge(model, context)
    stage, version = context["stage"], int(context.get("version", 1))
    if stage == "l2r_motion":
        return _l2r_motion(task)
    if stage == "l2r_params":
        return _l2r_params(task, context)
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
    # The single VLM of vlm_only answers the code-writing stages as the coder would.
    if role == "coder" or context.get("stage") in ("initial", "refine", "vlm_only", "repair"):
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
