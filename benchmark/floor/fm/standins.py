"""Offline stand-ins for the four FM roles: deterministic programs, no network.

Each sees what the model it stands in for would see, and answers as that model would (prose
around a fenced block), so one extraction path serves both:
- ``surrogate/critic`` gets the frames and the prompt, nothing else. It perceives with plain
  image processing (the task's ``palette``: the colours the prompt states;
  ``benchmark/floor/fm/vision.py``), tracks the objects over the frames and says what it saw
  (``benchmark/floor/fm/observations.py``). Its mistakes are perception's: 2-D frames, occlusion.
- ``surrogate/coder`` writes version 1 from the instruction (the terms it asks for, dense or
  sparse as it reads) and refines from what a diagnosis says: every term whose
  ``calls_for`` pattern the diagnosis matches is added; a diagnosis that calls for nothing
  new leaves the program unchanged. It reads only values its prompt states (the current
  program, the diagnosis). It also plays L2R's two stages.
- ``surrogate/policy`` and ``surrogate/planner`` are the task's scripted controller and route
  planner: scripted stand-ins, labelled so wherever their results appear.
Their per-task knowledge is the ``StandInKnowledge`` next to each task. Which of them answers
a request is the request's stage's choice (``declare_stage(name, role, standin)``), whatever
role asks. They are stand-ins, not foundation models, and every result made with them says so.
"""

from __future__ import annotations

import hashlib
import json
import re
import textwrap
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from benchmark.floor.fm.errors import FMError
from benchmark.floor.fm.observations import diagnose, observe
from benchmark.floor.fm.request import images_in
from benchmark.floor.fm.stages import STAGES
from benchmark.floor.registry import Registry

STANDIN_VERSION = 2
TERM_MARK = re.compile(r"#\s*term:\s*(\w+)")


STANDIN_TASKS: Registry[Any] = Registry("task")
"""Every registered task, by name, as the stand-ins see it: ``envs.base.register_task`` adds
each ``TaskSpec`` here, so the floor never imports ``envs`` (the stand-ins only read a task's
name, instruction, reward signature, success threshold and ``standin`` knowledge)."""


@dataclass(frozen=True)
class DenseTerm:
    """A reward term the offline stand-in coder can write, and what makes it write it."""

    name: str
    """Identifier written into the program as ``# term: <name>`` and ``term_<name> = ...``."""
    expression: str
    """A NumPy expression over the signature's arguments giving shape (N,)."""
    weight: float
    """Weight of the term in the reward sum."""
    why: str
    """One-line comment explaining the term, written above it."""
    calls_for: tuple[str, ...] = ()
    """Regular expressions over a critic's diagnosis (lower case): a refinement adds the term
    when one matches, i.e. when the diagnosis says something this term pays for (which
    object, which relation, where)."""
    in_instruction: str | None = None
    """A regular expression over the instruction (lower case): version 1 has the term when it
    matches (the instruction asks for progress that a coder would reward densely)."""


@dataclass(frozen=True)
class StandInKnowledge:
    """What the offline stand-in models know about one task (kept next to the task).

    The stand-ins are deterministic programs, not foundation models; results made with them
    are labelled as such wherever they appear. The critic stand-in knows no more than the
    task's ``palette`` (what its frames look like, which the critic prompt states).
    """

    sparse_expression: str
    """Expression of the sparse success signal every program starts from."""
    dense_terms: tuple[DenseTerm, ...]
    """Terms the stand-in coder may write (the order of this tuple is the order in which the
    terms of one answer are written, never a curriculum)."""
    policy_action: Callable[[dict[str, Any]], list[float]] | None = None
    """Code-as-policies stand-in: observation (dict of lists) -> action (the task's scripted
    controller: a scripted stand-in)."""
    next_waypoint: Callable[[dict[str, Any]], list[float]] | None = None
    """Planner stand-in: observation (dict of lists) -> next waypoint (the task's scripted
    route planner: a scripted stand-in)."""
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
              f"    term_success = {task.standin.sparse_expression}"]
    for name in terms:
        term = by_name[name]
        lines += [f"    # term: {term.name} -- {term.why}",
                  f"    term_{term.name} = {term.weight!r} * ({term.expression})"]
    lines.append("    return " + " + ".join(["term_success", *(f"term_{n}" for n in terms)]))
    return "\n".join(lines) + "\n"


def standin_version(task_name: str) -> str:
    """Returns the version of the stand-ins' behaviour on a task (part of their cache keys).

    Bump ``STANDIN_VERSION`` (or a task's ``StandInKnowledge.version``) whenever what a
    stand-in answers changes, so caches and cassettes never replay a stale stand-in answer.
    """
    task = _task(task_name)
    return f"{STANDIN_VERSION}.{task.standin.version if task.standin else 0}"


def initial_terms(task: Any) -> list[str]:
    """The dense terms version 1 has: those whose ``in_instruction`` the instruction matches."""
    text = task.instruction.lower()
    return [t.name for t in task.standin.dense_terms
            if t.in_instruction and re.search(t.in_instruction, text)]


def called_for(task: Any, diagnosis: str, used: list[str]) -> list[str]:
    """The terms not in ``used`` that something the diagnosis says calls for, in the
    knowledge's order."""
    text = " ".join(diagnosis.lower().split())
    return [t.name for t in task.standin.dense_terms
            if t.name not in used and any(re.search(p, text) for p in t.calls_for)]


def _code_answer(lead: str, code: str) -> str:
    return f"{lead}\n\n```python\n{code}```\n"


def mentions(name: str, text: str) -> bool:
    """True where ``name`` appears in ``text`` as a whole word (goal_distance is not in
    subgoal_distance)."""
    return re.search(rf"\b{re.escape(name.lower())}\b", text) is not None


def refine_answer(task: Any, context: dict[str, Any], diagnosis: str,
                  show_diagnosis: bool = False) -> str:
    """The stand-in coder's version m+1: the current program's terms plus every term the
    diagnosis calls for; the current program itself, unchanged, when it calls for none
    (``show_diagnosis``: the answer opens with the diagnosis, as a single VLM that diagnoses
    and rewrites in one answer would)."""
    version = int(context.get("version", 1))
    current = str(context.get("program", context.get("code", "")))
    used = TERM_MARK.findall(current)
    new = called_for(task, diagnosis, used)
    lead = f"Diagnosis: {diagnosis}\n" if show_diagnosis else ""
    if not new:
        return _code_answer(lead + "Stand-in coder: the diagnosis names nothing the program "
                            "does not already pay for; the program is unchanged.",
                            current.strip() + "\n")
    why = f"added {', '.join(repr(n) for n in new)} for what the diagnosis describes"
    return _code_answer(lead + f"Stand-in coder: {why}.",
                        compose_program(task, used + new, version, notes=diagnosis))


def frame_diagnosis(task: Any, messages: list[dict]) -> str:
    """The stand-in critic: what the frames attached to ``messages`` show of the task's
    palette, in plain sentences (the same frames always give the same words)."""
    frames = images_in(messages)
    palette = getattr(task, "palette", None)
    if not frames:
        return "No frames were attached, so there is nothing to describe."
    if palette is None:
        return "Nothing in the frames could be recognised (no colours are known for this scene)."
    try:
        return diagnose(observe(frames, palette))
    except ValueError as exc:  # frames of different sizes, an unreadable PNG
        return f"The frames could not be read: {exc}."


FAILURE_KINDS = ("syntax", "unknown_api", "shape", "unstable")
"""The failure kinds of generated reward code the VGRS paper reports, as the stand-in coder
writes them into an answer (``inject_failure``)."""


def _unit(key: str, salt: str) -> float:
    """A number in [0, 1) that follows from the request's key (so replay is exact)."""
    return int(hashlib.sha256(f"{key}:{salt}".encode()).hexdigest()[:12], 16) / 16**12


def inject_failure(text: str, key: str, rate: float) -> str:
    """With probability ``rate`` (decided by ``key``), writes one failure into the program of
    a code answer: an unclosed bracket (``syntax``), a call of an API member that does not
    exist (``unknown_api``), two columns instead of one reward per row (``shape``), or a
    coefficient of 1e9 (``unstable``). The answer says nothing of it, as a model would not."""
    if _unit(key, "error") >= rate or "```python\n" not in text:
        return text
    kind = FAILURE_KINDS[int(_unit(key, "kind") * len(FAILURE_KINDS))]
    head, rest = text.split("```python\n", 1)
    code, tail = rest.split("```", 1) if "```" in rest else (rest, "")
    lines = code.splitlines()
    last = max(i for i, line in enumerate(lines) if line.strip().startswith("return "))
    value = lines[last].split("return ", 1)[1]
    indent = lines[last][:len(lines[last]) - len(lines[last].lstrip())]
    if kind == "syntax":
        lines[last] = f"{indent}return ({value}"
    elif kind == "shape":
        lines[last] = f"{indent}return np.stack([{value}, {value}], axis=-1)"
    elif kind == "unstable":
        lines[last] = f"{indent}return 1e9 * ({value})"
    else:
        called = re.search(r"api\.(\w+)\(", code)
        if called is None:
            lines[last] = f"{indent}return {value} + api.progress_bonus(achieved)"
        else:
            code = code.replace(called.group(0), f"api.{called.group(1)}_between(", 1)
            lines = code.splitlines()
    return f"{head}```python\n" + "\n".join(lines) + "\n```" + tail


def write_first_program(task: Any, context: dict[str, Any], messages: list[dict]) -> str:
    """The stand-in coder's version 1: the success signal and every term the instruction
    asks for."""
    terms = initial_terms(task)
    lead = ("a first reward from the instruction: the success signal" +
            (f" and {', '.join(terms)}" if terms else " only (the instruction asks for "
             "no progress a dense term would pay for)"))
    return _code_answer(f"Stand-in coder: {lead}.",
                        compose_program(task, terms, int(context.get("version", 1))))


def refine_program(task: Any, context: dict[str, Any], messages: list[dict]) -> str:
    """The stand-in coder's version m+1 for the diagnosis its prompt states
    (``refine_answer``)."""
    return refine_answer(task, context, str(context.get("diagnosis", "")))


def rewrite_program(task: Any, context: dict[str, Any], messages: list[dict]) -> str:
    """The stand-in coder's repair: the refused program written again from its terms."""
    used = TERM_MARK.findall(str(context.get("program", context.get("code", ""))))
    return _code_answer("Stand-in coder: the program rewritten from its terms.",
                        compose_program(task, used, int(context.get("version", 1))))


def describe_frames(task: Any, context: dict[str, Any], messages: list[dict]) -> str:
    """The stand-in critic: what the attached frames show (``frame_diagnosis``)."""
    return frame_diagnosis(task, messages)


def _scripted(task: Any, context: dict[str, Any],
              act: Callable[[dict[str, Any]], list[float]] | None) -> str:
    """The answer of a scripted stand-in for the state its prompt states, in the words of
    the stage's role."""
    role = STAGES.get(context["stage"]).role
    if act is None:
        raise FMError(f"task '{task.name}' has no stand-in {role}")
    values = [round(float(v), 4) for v in act(context["state"])]
    return f"Stand-in {role}:\n\n```json\n{json.dumps(values)}\n```\n"


def scripted_policy(task: Any, context: dict[str, Any], messages: list[dict]) -> str:
    """The code-as-policies stand-in: the task's scripted controller's next action."""
    return _scripted(task, context, task.standin.policy_action)


def scripted_planner(task: Any, context: dict[str, Any], messages: list[dict]) -> str:
    """The planner stand-in: the task's scripted route planner's next waypoint."""
    return _scripted(task, context, task.standin.next_waypoint)


def answer(model: str, role: str, messages: list[dict], context: Any) -> str:
    """Returns the stand-in's answer text: the stand-in the request's stage declares answers,
    whichever role asked (a single VLM, a critic-role model, writes programs as the coder)."""
    task, _ = _knowledge(model, context)
    name = str(context["stage"])
    if name not in STAGES:
        raise FMError(f"the offline stand-in '{model}' ({role}) knows no prompt stage "
                      f"'{name}' (stages are declared when the methods that ask them are "
                      f"imported; known: {', '.join(STAGES.names()) or 'none'})")
    standin = STAGES.get(name).standin
    if standin is None:
        raise FMError(f"prompt stage '{name}' declares no offline stand-in; ask a live model")
    return standin(task, context, messages)
