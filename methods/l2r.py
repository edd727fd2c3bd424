"""``l2r``: Language to Rewards, a fixed reward API whose parameters an LLM sets once.

Reference: Yu et al., "Language to Rewards for Robotic Skill Synthesis", CoRL 2023, adapted
as in the VGRS paper (IROS 2026): a **motion descriptor** turns the instruction into a
structured description of the motion; a **reward coder** reads it and only sets the
parameters (weights and a target) of a fixed reward API. Both are asked once, before
training, through the FM gateway (role ``coder`` for both stages); single-level SAC+HER then
optimises the resulting reward, which is never updated.

Design decisions the paper leaves open:

- The fixed reward API is the task's named reward terms (``task.standin.dense_terms``: a
  NumPy expression over the task's reward API, a default weight and a one-line purpose
  each) plus the sparse success term (``task.standin.sparse_expression``): the building
  blocks the stand-in coder composes for VGRS.
- The coder answers ``{"weights": {"<term>": w, ...}, "success_distance": d}``. Weights lie in
  ``WEIGHT_RANGE``; a term left out has weight 0 and is not written into the program.
  ``d`` lies in ``TARGET_SCALE`` times the task's ``success_threshold`` and replaces
  ``api.success_distance`` in the sparse term. On tasks whose success rule has no distance
  parameter (bin: block inside the footprint; kitchen: both joints within the completion
  threshold) the rule stays the task's own; the prompt says so and the ``l2r_params`` event
  records ``target_applied=False``.
- An answer that cannot be used (no JSON, malformed JSON, unknown keys or term names,
  weights or target out of range, or cut off at the length limit, which is never parsed)
  goes back to the coder with the reason, as a chat turn on the ``l2r_params`` stage, at
  most ``max_repairs`` times; then the run fails. A motion description cut off at the
  length limit fails the run at once: half a description would silently drop terms.
- From the parameters this file writes the reward program (the task's ``reward_signature``)
  and passes it through the sandbox (``synthesize``), which checks it and saves it under
  ``reward_versions/`` like every program. A refusal there is a fault of the task's terms,
  which no weight can repair, so the run fails with the sandbox's message.
- The program's signature is (achieved, subgoal, goal, api); the flat level has no subgoal,
  so the goal is passed as the subgoal (a subgoal term then measures the goal).
- Rewards of sampled (HER-relabelled) batches are computed by the program at sampling time,
  as ``sac`` computes the env reward. They are no longer -1/0, so targets are not clipped.

Deviations from the paper: the paper's reward API is MPC cost terms on a quadruped and a
dexterous arm, optimised by MuJoCo MPC in the loop, and the user can correct the motion
description interactively; here the terms are the task's reward terms, the optimiser is
SAC+HER (the suite's common learner), and there is no interactive correction.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.errors import RunError
from benchmark.floor.fm.prompts import (
    all_cut_off_message,
    ask_stage,
    cut_off_phrase,
    render,
)
from benchmark.floor.fm.stages import Example, ExampleInputs, declare_stage
from benchmark.floor.fm.standins import mentions
from benchmark.floor.ranges import Range, check_ranges
from benchmark.floor.reward_code import compile_reward
from benchmark.floor.reward_code.extract import fenced_blocks
from envs.base import DenseTerm, TaskSpec
from methods.base import Method, register_method
from methods.core.demos import DemoConfig
from methods.core.flat import FlatGoalLearner
from methods.core.reward_repair import synthesize
from methods.core.sac import AgentConfig

WEIGHT_RANGE = (0.0, 5.0)
"""Bounds of a term's weight in the coder's answer."""
TARGET_SCALE = (0.5, 2.0)
"""Bounds of ``success_distance``, as multiples of the task's ``success_threshold``."""
DISTANCE = "api.success_distance"
"""The sparse term's threshold that ``success_distance`` replaces."""


class ParamsError(ValueError):
    """A reward-parameter answer that cannot be used; the message is written for the coder."""


@dataclass(frozen=True)
class RewardParams:
    """The coder's parameters of the fixed reward API."""

    weights: dict[str, float]
    """Weight of each used term (terms left out have weight 0)."""
    success_distance: float
    """Distance under which the sparse term counts the goal reached."""


def reward_terms(task: TaskSpec) -> tuple[DenseTerm, ...]:
    """Returns the named terms of the task's fixed reward API, in the task's order."""
    if task.standin is None:
        raise RunError(f"task '{task.name}' has no reward terms (TaskSpec.standin); l2r needs them")
    return task.standin.dense_terms


def target_applies(task: TaskSpec) -> bool:
    """True where the task's sparse term has a distance for ``success_distance`` to set."""
    return DISTANCE in task.standin.sparse_expression


def target_bounds(task: TaskSpec) -> tuple[float, float]:
    """Returns the range ``success_distance`` must lie in."""
    return TARGET_SCALE[0] * task.success_threshold, TARGET_SCALE[1] * task.success_threshold


def _json_text(answer: str) -> str:
    """Returns the answer's JSON: the last ``json`` (else untagged) fenced block, else the
    outermost braces."""
    blocks = fenced_blocks(answer)
    for tags in (("json",), ("",)):
        bodies = [body for tag, body in blocks if tag in tags]
        if bodies:
            return bodies[-1]
    start, end = answer.find("{"), answer.rfind("}")
    if start < 0 or end < start:
        raise ParamsError('no JSON object in the answer; answer with one ```json block holding '
                          '{"weights": {...}, "success_distance": ...}')
    return answer[start:end + 1]


def _number(value: Any, what: str, low: float, high: float) -> tuple[float, str | None]:
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        return 0.0, f"{what} must be a finite number, got {json.dumps(value)}"
    if not low <= value <= high:
        return float(value), f"{what} = {value:g} is outside [{low:g}, {high:g}]"
    return float(value), None


def parse_params(answer: str, task: TaskSpec) -> RewardParams:
    """Parses and checks the coder's answer; raises ``ParamsError`` listing every problem."""
    def no_constant(name: str) -> None:
        raise ParamsError(f"{name} is not a number JSON allows; give a finite number")

    try:
        data = json.loads(_json_text(answer), parse_constant=no_constant)
    except json.JSONDecodeError as exc:
        raise ParamsError(f"the JSON does not parse: {exc.msg} at line {exc.lineno} column "
                          f"{exc.colno}") from None
    if not isinstance(data, dict):
        raise ParamsError(f"the JSON must be an object, got {type(data).__name__}")
    keys = {"weights", "success_distance"}
    if set(data) != keys:
        extra, missing = sorted(set(data) - keys), sorted(keys - set(data))
        raise ParamsError(f"the object must have exactly the keys {sorted(keys)}; "
                          f"unknown: {extra}, missing: {missing}")
    if not isinstance(data["weights"], dict):
        raise ParamsError('"weights" must be an object mapping term names to numbers')
    known = [t.name for t in reward_terms(task)]
    problems, weights = [], {}
    unknown = [name for name in data["weights"] if name not in known]
    if unknown:
        problems.append(f"unknown term names {unknown}; known terms: {known}")
    for name, value in data["weights"].items():
        if name in known:
            weights[name], problem = _number(value, f"weight of '{name}'", *WEIGHT_RANGE)
            problems += [problem] if problem else []
    distance, problem = _number(data["success_distance"], "success_distance",
                                *target_bounds(task))
    problems += [problem] if problem else []
    if problems:
        raise ParamsError("; ".join(problems))
    return RewardParams({n: weights[n] for n in known if weights.get(n, 0.0) > 0}, distance)


def compose_reward(task: TaskSpec, params: RewardParams) -> str:
    """Writes the reward program of ``params``: the sparse term with the target, plus the
    weighted terms in the task's order (weight-0 terms are left out)."""
    sig, standin = task.reward_signature, task.standin
    sparse = standin.sparse_expression.replace(DISTANCE, repr(params.success_distance))
    target = (f"target {params.success_distance!r}" if target_applies(task)
              else "the task's own rule (no distance to set)")
    lines = ["import numpy as np", "", "",
             f"def {sig.function}({', '.join(sig.args)}):",
             f'    """L2R reward for \'{task.name}\': the fixed reward API\'s terms, weighted.',
             "",
             "    Inputs are batches with a leading dimension N; the result has shape (N,).",
             '    """',
             f"    # Sparse success term, {target}: 0 once the goal is reached, -1 before.",
             f"    reward = {sparse}"]
    for term in reward_terms(task):
        if term.name in params.weights:
            lines += [f"    # term: {term.name} -- {term.why}",
                      f"    reward = reward + {params.weights[term.name]!r} * ({term.expression})"]
    lines.append("    return reward")
    return "\n".join(lines) + "\n"


def term_list(task: TaskSpec, details: bool) -> str:
    """Returns the terms for a prompt: name and purpose (with ``details``: default weight
    and expression too)."""
    if details:
        return "\n".join(f"- {t.name} (default weight {t.weight:g}): {t.why}; `{t.expression}`"
                         for t in reward_terms(task))
    return "\n".join(f"- {t.name}: {t.why}" for t in reward_terms(task))


def motion_prompt(task: TaskSpec) -> list[dict[str, str]]:
    """Returns the motion descriptor's messages (stage ``l2r_motion``)."""
    return render(task, "l2r_motion", terms=term_list(task, False))


def params_prompt(task: TaskSpec, description: str) -> list[dict[str, str]]:
    """Returns the reward coder's messages (stage ``l2r_params``) for a motion description."""
    low, high = target_bounds(task)
    if target_applies(task):
        note = f"success_distance replaces {DISTANCE} in the success term."
    else:
        note = ("This task's success rule has no distance parameter: success_distance is "
                "recorded but does not change it.")
    return render(task, "l2r_params", description=description, terms=term_list(task, True),
                  success_term=task.standin.sparse_expression, target_note=note,
                  success_threshold=f"{task.success_threshold:g}", target_low=f"{low:g}",
                  target_high=f"{high:g}", max_weight=f"{WEIGHT_RANGE[1]:g}")


def standin_motion(task: TaskSpec, context: dict[str, Any], messages: list[dict]) -> str:
    """The offline stand-in's motion descriptor: the instruction, then the terms that shape
    the motion in the task's order, each with its purpose. Terms over the subgoal follow a
    plan, not the motion itself, so they are left out (and not named, so no weight goes to
    them)."""
    terms = [t for t in task.standin.dense_terms if not mentions("subgoal", t.expression)]
    steps = [f"{i}. {t.why} (term: {t.name})" for i, t in enumerate(terms, 1)]
    body = "\n".join([f"Instruction: {task.instruction}", "Motion:", *steps,
                      "Done when: the task's success condition holds.",
                      "Terms that matter: " + (", ".join(t.name for t in terms) or "none")])
    return ("Stand-in motion descriptor: the instruction broken into the steps the task's "
            f"terms describe.\n\n```text\n{body}\n```\n")


def standin_params(task: TaskSpec, context: dict[str, Any], messages: list[dict]) -> str:
    """The offline stand-in's reward coder: the default weight for every term the
    description names, and the task's own success threshold as the target."""
    text = str(context.get("description", "")).lower()
    weights = {t.name: t.weight for t in task.standin.dense_terms if mentions(t.name, text)}
    # Rounded so a threshold such as 0.06 - 0.025 reads 0.035, not 0.034999999999999996.
    params = {"weights": weights, "success_distance": round(task.success_threshold, 6)}
    return ("Stand-in coder: default weights for the terms the description names.\n\n"
            f"```json\n{json.dumps(params, indent=2)}\n```\n")


# L2R's two stages, each answered offline by the stand-in above.
def example_motion(inputs: ExampleInputs) -> Example:
    """What ``rsbench fm ask`` sends: the motion descriptor's messages, as asked here."""
    return Example(messages=motion_prompt(inputs.task))


def example_params(inputs: ExampleInputs) -> Example:
    """What ``rsbench fm ask`` sends: the reward coder's first attempt, for the description
    the motion descriptor answers."""
    description = inputs.answer(MOTION, "the motion description l2r_params needs").strip()
    return Example(context={"description": description, "attempt": 0},
                   messages=params_prompt(inputs.task, description))


MOTION = declare_stage("l2r_motion", "coder", standin_motion, values=("terms",),
                       example=example_motion)
"""Stage 1: the motion descriptor describes the motion the instruction asks for."""
PARAMS = declare_stage("l2r_params", "coder", standin_params,
                       values=("description", "terms", "success_term", "success_threshold",
                               "target_low", "target_high", "target_note", "max_weight"),
                       example=example_params)
"""Stage 2: the reward coder sets the weights and target of the fixed term API."""


@dataclass(frozen=True)
class L2RConfig:
    """Config of L2R: reward parameters set once by the coder, then flat SAC+HER."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """The SAC+HER learner (methods/core/sac.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    max_repairs: Annotated[int, Range(ge=0)] = 2
    """Refused parameter answers sent back to the coder before the run fails."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("l2r")
class L2R(Method):
    """Language to Rewards: motion description, then reward parameters; flat SAC+HER."""

    Config = L2RConfig
    fm_roles = ("coder",)

    def __init__(self, task: TaskSpec, cfg: L2RConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        reward_terms(task)  # fail at construction on a task without a reward API's terms
        # The program scores the (relabelled) goal; the goal stands in for the subgoal. Its
        # rewards have the scale its weights give them: no target clipping.
        self.learner = FlatGoalLearner(
            task, cfg.agent, ctx, lambda achieved, goal: self.program(achieved, goal, goal),
            demos=cfg.demos)
        self.program: Any = None
        self.source: str | None = None

    # -- the reward, asked for once ------------------------------------------------------

    def _describe_motion(self) -> str:
        """Stage 1: the motion descriptor's structured description of the motion."""
        answer = ask_stage(self.ctx.fm, MOTION, self.task, messages=motion_prompt(self.task))
        if answer.cut_off:
            raise RunError(f"no motion description: "
                           f"{all_cut_off_message(1, self.ctx.fm.cfg.max_tokens)}")
        description = answer.text.strip()
        self.ctx.event("l2r_motion", description=description)
        return description

    def _ask_params(self, description: str) -> RewardParams:
        """Stage 2: the coder sets the API's parameters; refusals go back as chat turns."""
        task = self.task
        messages = params_prompt(task, description)
        max_tokens, cut_off = self.ctx.fm.cfg.max_tokens, 0
        for attempt in range(self.cfg.max_repairs + 1):
            context: dict[str, Any] = {"description": description, "attempt": attempt}
            if attempt:
                context["error"] = messages[-1]["content"]
            answer = ask_stage(self.ctx.fm, PARAMS, task, messages=messages, context=context)
            text = answer.text
            try:
                if answer.cut_off:  # never parsed: what came before the cut may still parse
                    cut_off += 1
                    raise ParamsError(f"your answer was {cut_off_phrase(max_tokens)} before it "
                                      "ended; give only the ```json block, no explanation")
                return parse_params(text, task)
            except ParamsError as exc:
                self.ctx.event("l2r_params_refused", attempt=attempt, message=str(exc))
                messages = [*messages, {"role": "assistant", "content": text},
                            {"role": "user", "content": f"These parameters were refused: {exc}. "
                             "Answer again with one ```json block in the same format."}]
        if cut_off == self.cfg.max_repairs + 1:
            raise RunError(f"no usable reward parameters: "
                           f"{all_cut_off_message(cut_off, max_tokens)}")
        raise RunError(f"no usable reward parameters after {self.cfg.max_repairs} repairs; "
                       f"the last refusal: {messages[-1]['content']}")

    def _synthesize_reward(self) -> None:
        """Both stages, then the composed program through the sandbox (saved as version 1)."""
        params = self._ask_params(self._describe_motion())
        self.ctx.event("l2r_params", weights=params.weights,
                       success_distance=params.success_distance,
                       target_applied=target_applies(self.task))

        def no_repair(code: str, error: Any) -> str:  # max_repairs=0: never called
            raise AssertionError("the composed program is not repaired")

        result = synthesize(compose_reward(self.task, params), self.task, no_repair,
                            max_repairs=0, version=1,
                            save_dir=self.ctx.reward_dir, log_event=self.ctx.event)
        if result.program is None:
            raise RunError(f"the sandbox refused the composed reward program "
                           f"({result.attempts[-1].category}): {result.attempts[-1].message}")
        self.program, self.source = result.program, result.program.source
        self.ctx.event("reward_version", version=1, reason="l2r", batched=self.program.batched)

    def learn(self, env_steps: int) -> None:
        """Asks for the reward once, then plays whole episodes, updating after each."""
        if self.program is None:
            self._synthesize_reward()
        self.learner.learn_chunk(env_steps, ("reward_mean", "critic_loss", "actor_loss"))
        if self.program.disabled:  # the runtime guard gave up on the program: say so
            raise RunError(f"the reward program was disabled by the sandbox's guard: "
                           f"{self.program.last_error}")

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deterministic policy's action (tanh of the Gaussian mean)."""
        return self.learner.act(obs)

    def deployed(self):
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return {**self.learner.state_dict(), "source": self.source}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores training; the program is recompiled from its source (deterministic)."""
        self.learner.load_state_dict(state)
        self.source = state["source"]
        self.program = compile_reward(self.source, self.task) if self.source else None
