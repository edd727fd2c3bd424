"""``rsbench fm ask``: one stage's prompt, rendered, asked and printed with its answer.

The command knows no stage: the stage's declaration (``benchmark/floor/fm/stages.py``) says
what its prompt needs and builds an example of it (``example_of``); ``AskInputs`` supplies
what those examples ask for, from the user's options or as a run would have made it.
"""

from __future__ import annotations

import argparse
import dataclasses
import sys
from pathlib import Path
from typing import Any

import methods  # noqa: F401  (the methods declare the prompt stages they ask)
from benchmark.cli.parsers import cli_models
from benchmark.floor.errors import ConfigError, FolderError, path_problem
from benchmark.floor.fm.backends import is_standin
from benchmark.floor.fm.config import FMConfig, fm_mode, with_model_overrides
from benchmark.floor.fm.errors import FMCutOff
from benchmark.floor.fm.gateway import FMGateway, FMResponse
from benchmark.floor.fm.prompts import render
from benchmark.floor.fm.stages import (
    STAGES,
    Example,
    PromptStage,
    example_of,
    version_one_stage,
)
from benchmark.floor.reward_code.extract import extract_code
from envs import get_task
from envs.base import EpisodeRecord, TaskSpec, record_episode

# Settings ``fm ask`` takes from its options: name -> (lowest value, the rule in words).
_ASK_LIMITS: dict[str, tuple[float, str]] = {
    "timeout_s": (1e-3, "> 0 seconds"), "retries": (0, ">= 0"), "max_tokens": (1, ">= 1")}


def make_gateway(args: argparse.Namespace, cfg: FMConfig | None = None) -> FMGateway:
    """Builds a gateway from the command line's models, mode, api base, timeout, retries
    and answer length limit."""
    cfg = with_model_overrides(cfg or FMConfig(), cli_models(args))
    changes = {name: getattr(args, name) for name in _ASK_LIMITS
               if getattr(args, name, None) is not None}
    for name, value in changes.items():
        low, rule = _ASK_LIMITS[name]
        if not value >= low:
            raise ConfigError(f"--{name.replace('_', '-')} must be {rule}, got {value}")
    if getattr(args, "api_base", None):
        changes["api_base"] = args.api_base
    try:
        cfg = dataclasses.replace(cfg, **changes)
    except ValueError as exc:
        raise ConfigError(f"fm settings cannot be used: {exc}") from None
    return FMGateway(cfg, fm_mode(args.fm_mode))


def cut_off_message(response: FMResponse, max_tokens: int, what: str = "the answer") -> str:
    """Says that ``what`` was cut off at the length limit and how to get a whole one."""
    return (f"{what} was cut off at the length limit (finish_reason=length, "
            f"fm.max_tokens={max_tokens}, key {response.key[:16]}); a method would not use "
            "it. Raise the limit (fm ask: --max-tokens N; run or sweep: --set "
            "fm.max_tokens=N; a new limit is a new cache key) or ask for a shorter answer")


def request_of(stage: PromptStage, task: TaskSpec,
               example: Example) -> tuple[list[dict[str, str]], dict[str, Any], list[Any]]:
    """Returns (messages, stand-in context, frames) of an example of ``stage``."""
    messages = example.messages if example.messages is not None else render(
        task, stage.name, **example.values)
    return messages, {"task": task.name, "stage": stage.name, **example.context}, list(
        example.images)


class AskInputs:
    """What the stages' examples read (``ExampleInputs``): the user's options, else what a
    run would have had: a sample failed episode (random actions from the first evaluation
    start state), version 1 from its stage, other stages' answers. Each is made once."""

    def __init__(self, task: TaskSpec, gateway: FMGateway, args: argparse.Namespace) -> None:
        self.task, self.gateway, self.args = task, gateway, args
        self.version: int = args.version
        self.diagnosis: str | None = args.diagnosis
        self._episode: EpisodeRecord | None = None
        self._frames: list[Any] | None = None
        self._program: str | None = None

    def _sample_episode(self) -> EpisodeRecord:
        if self._episode is None:
            self._episode = record_episode(self.task, None, self.task.eval_seeds(1)[0],
                                           n_frames=self.args.frames)
        return self._episode

    def frames(self) -> list[Any]:
        if self._frames is None:
            self._frames = ([_read_png(path) for path in self.args.images] if self.args.images
                            else list(self._sample_episode().frames))
        return self._frames

    def state(self) -> dict[str, Any]:
        last = self._sample_episode().records[-1]
        return {k: v for k, v in last.items() if k != "info"}

    def program(self) -> str:
        if self._program is None and self.args.program:
            self._program = _read_program(self.args.program)
        elif self._program is None:
            first = version_one_stage()
            example = example_of(first, self).merged(Example(context={"version": 1}))
            text = self.ask(first, example, "the initial program this stage starts from").text
            self._program = extract_code(text, self.task.reward_signature.function)
        return self._program

    def answer(self, stage: PromptStage, what: str) -> str:
        return self.ask(stage, example_of(stage, self), what).text

    def ask(self, stage: PromptStage, example: Example, what: str | None = None,
            sample: int = 0) -> FMResponse:
        """Asks ``stage`` for ``example``; an answer cut off at the length limit raises
        FMCutOff naming ``what`` (None: it is returned, for the caller to show)."""
        messages, context, images = request_of(stage, self.task, example)
        response = self.gateway.complete(stage.role, messages, images, context, sample=sample,
                                         meta={"task": self.task.name, "stage": stage.name})
        if what is not None and response.cut_off:
            raise FMCutOff(cut_off_message(response, self.gateway.cfg.max_tokens, what))
        return response


def cmd_ask(args: argparse.Namespace) -> int:
    stage = STAGES.get(args.stage)
    task = get_task(args.task)
    gateway = make_gateway(args)
    inputs = AskInputs(task, gateway, args)
    try:
        example = example_of(stage, inputs)
    except FMCutOff as exc:  # an answer the asked stage depends on was cut off: exit 1
        print(f"error: {exc}", file=sys.stderr)
        return 1
    response = inputs.ask(stage, example, sample=args.sample)
    messages, _, images = request_of(stage, task, example)
    _print_exchange(messages, images, stage.role, response)
    if response.cut_off:
        print(f"error: {cut_off_message(response, gateway.cfg.max_tokens)}", file=sys.stderr)
        return 1
    return 0


def _read_program(path: str) -> str:
    try:
        return Path(path).read_text(encoding="utf-8")
    except OSError as exc:
        raise path_problem(exc, "program file (--program)") from None
    except UnicodeDecodeError:
        raise FolderError(f"cannot use program file (--program) {path}: it is not UTF-8 "
                          "text; give the Python file of a reward program") from None


def _read_png(path: str) -> bytes:
    try:
        data = Path(path).read_bytes()
    except OSError as exc:
        raise path_problem(exc, "frame (--images)") from None
    if not data.startswith(b"\x89PNG\r\n\x1a\n"):
        raise FolderError(f"cannot use frame (--images) {path}: it is not a PNG file; give PNG "
                          "frames such as rsbench render writes")
    return data


def _print_exchange(messages: list[dict], images: list, role: str,
                    response: FMResponse) -> None:
    for m in messages:
        print(f"----- {m['role']} -----\n{m['content']}")
    if images:
        print(f"----- {len(images)} frames attached as PNG data URLs -----")
    print(f"----- answer ({role}) -----\n{response.text.rstrip()}")
    standin = " (offline stand-in)" if is_standin(response.model) else ""
    print(f"----- model: {response.model}{standin}; cached: {response.cached}; "
          f"key: {response.key[:16]}; recorded latency: {response.latency_s:.3f} s; "
          f"tokens: {response.usage.get('total_tokens', 0)}"
          + ("; cut off at the length limit" if response.cut_off else ""))
