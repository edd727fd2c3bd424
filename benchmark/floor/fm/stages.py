"""Prompt stages: each kind of request a method makes, declared by the file that asks it.

A stage says what its prompt needs besides the task (frames of an episode, the current
program, the robot's state, other values), whether its answer is a reward program, how the
offline stand-ins answer it and how ``rsbench fm ask`` builds an example of it. What treats
stages differently (``fm ask``, the stand-ins, failure injection) reads it from ``STAGES``,
so a stage's name is written only where it is declared.
"""

from __future__ import annotations

import functools
import json
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass, field
from typing import Any, Protocol

from benchmark.floor.errors import RsbenchError
from benchmark.floor.registry import Registry

StandIn = Callable[[Any, dict[str, Any], list[dict[str, Any]]], str]
"""How the offline stand-in answers a stage: (task, context, messages) -> answer text. It
reads what the model would read, the messages (their text and attached PNG frames); context
holds only the task and stage names and values the prompt states."""

PROGRAM_VALUES = ("program", "code", "version", "next_version")
"""The placeholders of a prompt that shows the current program: the program (as ``$program``
or, in a repair, ``$code``), its version and the version to write."""


@dataclass(frozen=True)
class Example:
    """One request of a stage as ``rsbench fm ask`` sends it, as a method would send it."""

    values: Mapping[str, Any] = field(default_factory=dict)
    """Values of the template's placeholders."""
    context: Mapping[str, Any] = field(default_factory=dict)
    """What the stand-ins read besides the task and stage names (part of the cache key)."""
    images: Sequence[Any] = ()
    """Frames attached to the request, in time order."""
    messages: list[dict[str, str]] | None = None
    """The whole messages, for a stage whose method renders them itself (they are sent
    instead of the template rendered with ``values``)."""

    def merged(self, more: Example) -> Example:
        """Returns this example with ``more``'s values, context, frames and messages added."""
        return Example({**self.values, **more.values}, {**self.context, **more.context},
                       more.images or self.images,
                       more.messages if more.messages is not None else self.messages)


class ExampleInputs(Protocol):
    """What ``rsbench fm ask`` gives a stage's ``example``: the task, the user's options, and
    the inputs a run would have had, each made on first use."""

    task: Any
    """The task whose prompts are asked."""
    version: int
    """The current program's version (``--version``)."""
    diagnosis: str | None
    """A critic's diagnosis the user gave (``--diagnosis``), or None."""

    def frames(self) -> list[Any]:
        """The frames the user gave (``--images``), else a sample failed episode's."""
        ...

    def program(self) -> str:
        """The current program: the user's (``--program``), else the code of the answer of
        the stage that writes version 1."""
        ...

    def state(self) -> dict[str, Any]:
        """The observation at the end of a sample failed episode, as lists of numbers."""
        ...

    def answer(self, stage: PromptStage, what: str) -> str:
        """Asks ``stage`` with its own example and returns the whole answer's text (``what``
        names the answer in the error when it was cut off at the length limit)."""
        ...


@dataclass(frozen=True)
class PromptStage:
    """One kind of request a method makes: its template ``prompts/<task>/<name>.md``, the
    role whose model answers it and what its prompt needs. Declared by the file that asks
    it (``declare_stage``); a test checks each need against every task's template."""

    name: str
    """The template's file stem and the ``stage`` of every request's context."""
    role: str
    """The FM role that answers (``coder``, ``critic``, ``policy``, ``planner``)."""
    standin: StandIn | None = None
    """How the offline stand-in answers (None: only live models can)."""
    code: bool = False
    """The answer is a reward program (``fm.standin_error_rate`` writes failures into it)."""
    frames: bool = False
    """The prompt is shown frames of an episode (attached in time order, ``$n_frames``)."""
    program: bool = False
    """The prompt shows the current program (``PROGRAM_VALUES``)."""
    state: bool = False
    """The prompt gives the robot's current state (``$state``, a JSON object of lists)."""
    values: tuple[str, ...] = ()
    """The prompt's other placeholders, which the asking method fills in (a diagnosis,
    training statistics, ...)."""
    example: Callable[[ExampleInputs], Example] | None = None
    """Builds what ``fm ask`` sends for ``values`` (or the whole messages); the needs above
    are filled in by ``example_of``."""
    version_one: bool = False
    """This stage writes version 1 of the program from the instruction alone: ``fm ask``
    asks it for the current program a stage shows when none is given."""


STAGES: Registry[PromptStage] = Registry("prompt stage")
"""Every declared stage; filled when the modules that ask them are imported."""


def declare_stage(name: str, role: str, standin: StandIn | None = None, *, code: bool = False,
                  frames: bool = False, program: bool = False, state: bool = False,
                  values: tuple[str, ...] = (),
                  example: Callable[[ExampleInputs], Example] | None = None,
                  version_one: bool = False) -> PromptStage:
    """Declares (registers) a prompt stage and returns it (see ``PromptStage``)."""
    stage = PromptStage(name, role, standin, code, frames, program, state, values, example,
                        version_one)
    STAGES.add(name, stage)
    return stage


def answers_code(name: object) -> bool:
    """Whether ``name`` is a declared stage whose answer is a reward program."""
    return isinstance(name, str) and name in STAGES and STAGES.get(name).code


def version_one_stage() -> PromptStage:
    """Returns the stage that writes version 1 of the program (``version_one``)."""
    found = [STAGES.get(name) for name in STAGES if STAGES.get(name).version_one]
    if len(found) != 1:
        names = ", ".join(s.name for s in found) or "none (are the methods imported?)"
        raise RsbenchError(f"exactly one prompt stage must write version 1 of the program "
                           f"(declare_stage(..., version_one=True)); declared: {names}")
    return found[0]


def example_of(stage: PromptStage, inputs: ExampleInputs) -> Example:
    """Returns the example request of ``stage``: the frames, program and state its prompt
    needs, then what its own ``example`` adds."""
    parts = [Example()]
    if stage.frames:
        frames = inputs.frames()
        parts.append(Example({"n_frames": len(frames)}, images=frames))
    if stage.program:
        # As a refinement asks: the program shown stripped, the stand-ins reading it whole.
        program, version = inputs.program(), inputs.version
        parts.append(Example({"program": program.strip(), "code": program.strip(),
                              "version": version, "next_version": version + 1},
                             {"program": program, "code": program, "version": version + 1}))
    if stage.state:
        state = inputs.state()
        parts.append(Example({"state": json.dumps(state)}, {"state": state}))
    if stage.example is not None:
        parts.append(stage.example(inputs))
    return functools.reduce(Example.merged, parts)
