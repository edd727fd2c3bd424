"""``direct_vlm``: a VLM planner in the loop proposes each waypoint; the low level is learned.

Reference: the direct VLM-planner baseline of "Training Fast Robot Policies with Slow
Foundation Models" (VGRS), IROS 2026: instead of learning a high level from a synthesized
reward, the planner model (FM role ``planner``) reads a frame of the scene and the state
every ``k`` steps and returns the next waypoint, which the goal-conditioned low level (SAC
with HER, rewarded ``-1[||s' - g|| > eps]``, the same low level as every two-level method in
methods/core/hierarchy.py) is asked to reach. The model stays in the loop at deployment.

Deviations and decisions:

- The low level is trained on the planner's own waypoints: every training episode queries
  the planner every ``k`` steps, as deployment does, so the low level learns the subgoals
  it will be given. No high-level network is used or trained (the planner is the learner's
  ``TwoLevelHooks.propose``).
- A waypoint is an absolute point of the task's subgoal space, clipped to its bounds; a
  planner that answers a full achieved-goal vector (the kitchen prompt asks for door, knob
  and hand) has its subgoal entries taken. Each call sends one ``frame_size`` frame of the
  current scene (0: none); in evaluation the harness renders its own env for it (``watch``).
- An unreadable answer, or one cut off at the length limit (never read as complete), is
  counted and logged with the reason (``bad_answer`` events, the first ``max_logged_errors``)
  and the previous waypoint is kept (the current position at an episode's start), so the run
  goes on.
- With the offline stand-in (``surrogate/planner``) the waypoints come from the task's
  scripted planner reading the rounded state; its results are a stand-in's, and every table
  and figure names the model.
- Latency-aware evaluation (``run.latency_aware``): the planner is asked through
  ``HeldAnswers`` (methods/core/model_in_loop.py) every k steps, or when its previous call
  returns if that took longer; while a call is in flight (ceil(latency / control period)
  steps) the low level keeps reaching the previous waypoint (the current position before the
  first answer), and each waypoint is applied late, for the state at which it was asked.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.fm.request import Frame
from benchmark.floor.fm.stages import declare_stage
from benchmark.floor.fm.standins import scripted_planner
from benchmark.floor.ranges import Range, check_ranges
from envs.base import TaskSpec, frame_source, render_frame
from methods.base import Method, register_method
from methods.core.demos import DemoConfig
from methods.core.hierarchy import (
    TwoLevelConfig,
    TwoLevelHooks,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.model_in_loop import (
    ControlAnswer,
    HeldAnswers,
    LatencyClock,
    ModelAnswerError,
    ask_vector,
)
from methods.core.sac import AgentConfig

PLANNER = declare_stage("planner", "planner", scripted_planner, state=True)
"""The planner model's next waypoint, from a frame and the state, every k steps."""


@dataclass(frozen=True)
class DirectVLMConfig:
    """A planner model proposes every k-step waypoint; the low level is goal-conditioned SAC."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """SAC at both levels (methods/core/sac.py)."""
    two_level: TwoLevelConfig = field(default_factory=TwoLevelConfig)
    """The two-level learner (methods/core/hierarchy.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    # The planner in the loop.
    frame_size: Annotated[int, Range(ge=0)] = 128
    """Width and height (pixels) of the frame sent with each planner call; 0: no frame."""
    state_decimals: Annotated[int, Range(ge=0, le=8)] = 4
    """Digits each state entry keeps in the prompt (4: 0.1 mm)."""
    max_logged_errors: Annotated[int, Range(ge=0)] = 20
    """Unreadable answers logged as events, at most (all of them are counted)."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("direct_vlm")
class DirectVLM(Method):
    """A VLM planner returns the next waypoint every k steps; a learned low level reaches it."""

    Config = DirectVLMConfig
    fm_roles = ("planner",)
    model_in_loop = True

    def __init__(self, task: TaskSpec, cfg: DirectVLMConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        env = task.make_env("rgb_array", cfg.frame_size) if cfg.frame_size else None
        # The planner replaces the high level, which is never trained: no high-level reward.
        hooks = TwoLevelHooks(propose=self._waypoint)
        self.learner = TwoLevelLearner(task, cfg.agent, cfg.two_level, ctx,
                                       lambda *batch: batch[3], hooks, env, demos=cfg.demos)
        self.sub = self.learner.sub
        self.goal_dim = self.learner.goal_dim
        self.scene: Any = None  # the env whose frames the planner sees
        self.last_waypoint: np.ndarray | None = None
        self.calls, self.bad_answers = 0, 0
        self.held: HeldAnswers | None = None  # latency-aware acting, while the harness asks

    def _waypoint(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Asks the planner for the next waypoint (a point of the subgoal space)."""
        return self._ask(obs).vector

    def _ask(self, obs: dict[str, np.ndarray]) -> ControlAnswer:
        """One planner call: its waypoint, or the previous one for an unreadable answer."""
        frames = [self._frame(obs)] if self.cfg.frame_size and self.scene is not None else []
        self.calls += 1
        fallback = self.last_waypoint if self.last_waypoint is not None else \
            self.sub.project(obs["achieved_goal"])
        try:
            answer = ask_vector(self.ctx, self.task, PLANNER, obs,
                                (self.sub.dim, self.goal_dim), self.cfg.state_decimals, frames,
                                  space=self.sub.space)
        except ModelAnswerError as exc:
            self.bad_answers += 1
            if self.bad_answers <= self.cfg.max_logged_errors:
                self.ctx.event("bad_answer", role="planner", error=str(exc))
            return ControlAnswer(fallback, exc.latency_s, False, exc.standin)
        vector = answer.vector
        if len(vector) != self.sub.dim:  # a full achieved-goal vector: its subgoal entries
            vector = self.sub.project(vector)
        self.last_waypoint = vector
        return ControlAnswer(vector, answer.latency_s, answer.cached, answer.standin)

    def _frame(self, obs: dict[str, np.ndarray]) -> Frame:
        """The scene as the planner sees it, keyed by the observation it shows (not by its
        pixels, which a renderer on another CPU may draw differently)."""
        source = frame_source(self.task, self.cfg.frame_size, **obs)
        return Frame(render_frame(self.scene), source)

    def learn(self, env_steps: int) -> None:
        self.scene = self.learner.env
        self.learner.learn_chunk(env_steps)
        self.ctx.log("train/planner_calls", self.calls)
        self.ctx.log("train/bad_answers", self.bad_answers)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deployment: the planner's waypoint every k calls, the low level's MLP between; in
        latency-aware mode, the last waypoint that has arrived."""
        if self.held is None:
            return self.learner.act(obs)
        subgoal = np.clip(self.held.step(obs, self._ask), self.sub.low, self.sub.high)
        return self.learner.low.act(self.learner.low_input(obs["observation"], subgoal), True)

    def reset_episode(self) -> None:
        self.learner.reset_episode()
        self.last_waypoint = None
        if self.held is not None:
            self.held.reset()

    def hold_for_latency(self, clock: LatencyClock | None) -> HeldAnswers | None:
        self.held = None if clock is None else HeldAnswers(
            clock, self.cfg.two_level.k, lambda obs: self.sub.project(obs["achieved_goal"]))
        return self.held

    def eval_render_size(self) -> int:
        return self.cfg.frame_size

    def watch(self, env: Any) -> None:
        self.scene = env

    def deployed(self) -> None:
        return None  # the planner model stays in the loop: there is no model-free form

    def state_dict(self) -> dict[str, Any]:
        return {**two_level_state(self.learner), "calls": self.calls,
                "bad_answers": self.bad_answers}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_two_level_state(self.learner, state)
        self.calls, self.bad_answers = int(state["calls"]), int(state["bad_answers"])
