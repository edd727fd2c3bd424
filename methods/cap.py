"""``cap``: code as policies: the policy model chooses every action; nothing is learned.

Reference: Liang et al., "Code as Policies: Language Model Programs for Embodied Control",
ICRA 2023, as the VGRS paper (IROS 2026) uses it for its latency comparison: at **every
control step** the policy model (FM role ``policy``) reads the instruction and the state and
returns the next command, here an end-effector offset and a gripper command (the task's
action: ``prompts/<task>/policy.md`` says what each entry means). Each step's call goes
through the FM gateway, so it is cached by prompt hash and replayed like any other call, and
the gateway records each call's latency (``fm_call`` events), from which ``rsbench latency``
derives the method's control rate.

Deviations and decisions:

- The model answers one action per call as JSON instead of a program that is then executed:
  the paper's LMP would run its generated code once per step too, and a JSON action keeps
  untrusted code out of the control loop (nothing the model writes is executed).
- ``learn`` trains nothing and plays nothing: it only advances the step counter, so the
  harness evaluates cap at the same steps as every other method (its curve is flat by
  construction). Playing the training budget would make 20,000 model calls per run and
  change nothing.
- An answer that is not a list of the action's size, or that was cut off at the length limit
  (never read as complete), is counted, logged as a ``bad_answer`` event with the reason (the
  first ``max_logged_errors``), and the robot holds still for that step (a zero action)
  instead of failing the run.
- With the offline stand-in (``surrogate/policy``) the "model" is the task's scripted
  controller reading the rounded state: its successes and its latency are a stand-in's, not a
  foundation model's, and every table and figure names the model.
- Latency-aware evaluation (``run.latency_aware``): ``act`` goes through ``HeldAnswers``
  (methods/core/model_in_loop.py), so the previous action is held while a call is in flight
  (ceil(latency / control period) steps; zero action before the first answer) and each answer
  is applied late, for the state at which it was asked.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.fm.stages import declare_stage
from benchmark.floor.fm.standins import scripted_policy
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.model_in_loop import (
    ControlAnswer,
    HeldAnswers,
    LatencyClock,
    ModelAnswerError,
    ask_vector,
)

POLICY = declare_stage("policy", "policy", scripted_policy, state=True)
"""The policy model's next action, from the instruction and the state, every step."""


@dataclass(frozen=True)
class CaPConfig:
    """Config of code-as-policies."""

    state_decimals: Annotated[int, Range(ge=0, le=8)] = 4
    """Digits each state entry keeps in the prompt (4: 0.1 mm and 0.1 mrad)."""
    max_logged_errors: Annotated[int, Range(ge=0)] = 20
    """Unreadable answers logged as events, at most (all of them are counted)."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("cap")
class CodeAsPolicies(Method):
    """The policy model returns every action (an end-effector offset and a gripper command)."""

    Config = CaPConfig
    fm_roles = ("policy",)
    model_in_loop = True

    def __init__(self, task: TaskSpec, cfg: CaPConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        space = task.make_env().action_space
        self.low, self.high = space.low, space.high
        self.act_dim = int(space.shape[0])
        self.calls = 0
        self.bad_answers = 0
        self.held: HeldAnswers | None = None  # latency-aware acting, while the harness asks

    def learn(self, env_steps: int) -> None:
        """Nothing to learn: advances the step counter only (see the module docstring)."""
        self.ctx.count_steps(env_steps)
        if self.calls:
            self.ctx.log("train/policy_calls", self.calls)
            self.ctx.log("train/bad_answers", self.bad_answers)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Asks the policy model for this step's action (clipped to the action box); in
        latency-aware mode, the last answer that has arrived."""
        if self.held is not None:
            return self.held.step(obs, self._ask).astype(np.float32)
        return self._ask(obs).vector.astype(np.float32)

    def _ask(self, obs: dict[str, np.ndarray]) -> ControlAnswer:
        """One policy call: the clipped action, or a zero action for an unreadable answer."""
        self.calls += 1
        try:
            answer = ask_vector(self.ctx, self.task, POLICY, obs, (self.act_dim,),
                                self.cfg.state_decimals)
        except ModelAnswerError as exc:
            self.bad_answers += 1
            if self.bad_answers <= self.cfg.max_logged_errors:
                self.ctx.event("bad_answer", role="policy", error=str(exc))
            return ControlAnswer(self._still(obs), exc.latency_s, False, exc.standin)
        vector = np.clip(answer.vector, self.low, self.high)
        return ControlAnswer(vector, answer.latency_s, answer.cached, answer.standin)

    def _still(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return np.zeros(self.act_dim, dtype=np.float32)

    def reset_episode(self) -> None:
        if self.held is not None:
            self.held.reset()

    def hold_for_latency(self, clock: LatencyClock | None) -> HeldAnswers | None:
        self.held = HeldAnswers(clock, 1, self._still) if clock is not None else None
        return self.held

    def state_dict(self) -> dict[str, Any]:
        return {"calls": self.calls, "bad_answers": self.bad_answers}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.calls, self.bad_answers = int(state["calls"]), int(state["bad_answers"])
