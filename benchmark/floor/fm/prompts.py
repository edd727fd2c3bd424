"""Prompt templates: ``prompts/<task>/<stage>.md``, one file per stage, rendered to messages.

A template has a ``# system`` and a ``# user`` section and ``$name`` placeholders
(``string.Template``). A missing placeholder value is an error; any change to a template
changes the rendered text and so the cache key, so a stale answer is never replayed.
"""

from __future__ import annotations

import inspect
import re
import string
from collections.abc import Sequence
from pathlib import Path
from typing import Any

from benchmark.floor.errors import RsbenchError, UnknownNameError, unknown_name_message
from benchmark.floor.fm.gateway import FMGateway, FMResponse
from benchmark.floor.fm.observations import describe
from benchmark.floor.fm.request import Image
from benchmark.floor.fm.stages import STAGES, PromptStage

PROMPT_DIR = Path(__file__).resolve().parents[3] / "prompts"


def describe_api(api: Any) -> str:
    """Returns one line per public member of a reward API: signature and first doc line."""
    lines = []
    for name in sorted(n for n in dir(api) if not n.startswith("_")):
        value = getattr(api, name)
        if callable(value):
            doc = (inspect.getdoc(value) or "").splitlines()
            sig = str(inspect.signature(value)) if not inspect.isclass(value) else "(...)"
            lines.append(f"- api.{name}{sig}: {doc[0] if doc else ''}")
        else:
            lines.append(f"- api.{name} = {value!r}")
    return "\n".join(lines)


def base_vars(task, space: Any = None) -> dict[str, str]:
    """Returns the placeholders every template of ``task`` may use; ``$coordinates`` names the
    entries a subgoal sets in ``space``, the learner's subgoal space (by default the task's
    ``subgoal_space``), so that the prompt describes the subgoals the model's code is given."""
    sig = task.reward_signature
    space = space or task.subgoal_space
    bounds = ", ".join(f"entry {i} in [{lo:.2f}, {hi:.2f}]"
                       for i, lo, hi in zip(space.indices, space.low, space.high))
    if set(space.indices) < set(task.subgoal_space.indices):
        bounds += " (a subgoal row's other entries hold the state reached)"
    return {
        "instruction": task.instruction,
        "signature": f"def {sig.function}({', '.join(sig.args)}):",
        "arg_doc": sig.doc,
        "reward_api": describe_api(task.reward_api()),
        "coordinates": f"positions are in metres in the robot's world frame; subgoals set {bounds}",
        "episode_steps": str(task.episode_steps),
        "scene": describe(task.palette) if getattr(task, "palette", None) else
        "(No colours are given for this scene.)",
    }


def template_path(task_name: str, stage: str) -> Path:
    """Returns the template file of (task, stage), raising a clear error when missing."""
    if stage not in STAGES:
        raise UnknownNameError(unknown_name_message("prompt stage", stage, STAGES.names()))
    path = PROMPT_DIR / task_name / f"{stage}.md"
    if not path.is_file() and task_name.startswith("mw/"):
        # Meta-World adapter tasks share one generic set of templates.
        path = PROMPT_DIR / "_metaworld" / f"{stage}.md"
    if not path.is_file():
        raise RsbenchError(f"task '{task_name}' has no prompt for stage '{stage}' ({path})")
    return path


def render(task, stage: str, *, space: Any = None,
           **values: Any) -> list[dict[str, str]]:
    """Renders ``prompts/<task>/<stage>.md`` into chat messages (system, user); ``space`` is
    the learner's subgoal space (``base_vars``)."""
    path = template_path(task.name, stage)
    text = path.read_text(encoding="utf-8")
    sections = dict(re.findall(r"^# (system|user)\n(.*?)(?=^# (?:system|user)\n|\Z)", text,
                               flags=re.S | re.M))
    if "user" not in sections:
        raise RsbenchError(f"prompt {path} has no '# user' section")
    mapping = {**base_vars(task, space), **{k: str(v) for k, v in values.items()}}
    messages = []
    for role in ("system", "user"):
        if role in sections:
            try:
                content = string.Template(sections[role]).substitute(mapping).strip()
            except KeyError as exc:
                raise RsbenchError(f"prompt {path} needs a value for ${exc.args[0]}") from None
            messages.append({"role": role, "content": content})
    return messages


def ask_stage(fm: FMGateway, stage: PromptStage, task: Any, images: Sequence[Image] = (),
              *, messages: list[dict[str, str]] | None = None, role: str | None = None,
              context: dict[str, Any] | None = None, space: Any = None,
              **values: Any) -> FMResponse:
    """Asks one stage: renders its template with ``values`` and the learner's subgoal
    ``space`` (unless ``messages`` are given, as in a repair conversation), and sends it
    to the stage's role (or ``role``) with the stand-in context
    ``{"task", "stage", **context}`` and the task and stage as labels."""
    if messages is None:
        messages = render(task, stage.name, space=space, **values)
    fields = {"task": task.name, "stage": stage.name, **(context or {})}
    return fm.complete(role or stage.role, messages, images, context=fields,
                       meta={"task": task.name, "stage": stage.name})


def cut_off_phrase(max_tokens: int | None) -> str:
    """Returns the words for an answer that stopped at the length limit (``FMResponse.cut_off``),
    naming the limit: every role's refusal of a cut-off answer says it the same way."""
    limit = f" (fm.max_tokens={max_tokens})" if max_tokens is not None else ""
    return f"cut off at the length limit{limit}"


def all_cut_off_message(answers: int, max_tokens: int | None) -> str:
    """Returns why a run stops when every answer it got was cut off, and what to change."""
    which = "the answer" if answers == 1 else f"every one of the {answers} answers"
    higher = f"{2 * max_tokens}" if max_tokens is not None else "..."
    return (f"{which} was {cut_off_phrase(max_tokens)}; raise it with "
            f"--set fm.max_tokens={higher}")
