"""``eureka``: the VGRS loop refined from training statistics instead of a critic's diagnosis.

Reference: Ma et al. 2023, "Eureka: Human-Level Reward Design via Coding Large Language
Models" (ICLR 2024). An LLM writes reward code from the environment's description; a policy is
trained with it; then "reward reflection" (section 3.3): the LLM is shown the task's success
rate and the values each reward component took in training, and rewrites the program. No
frames. Here everything else is VGRS (methods/vgrs.py): the same two-level learner, the same
version 1 (the ``initial`` stage), the same trigger (the moving average of training success
stagnates below ``level``); at the trigger the coder gets the statistics of the current
program (methods/eureka/reward_stats.py) in the ``eureka`` prompt. With ``llm_static`` (no
refinement) and ``vgrs`` (visual refinement) it separates "refinement" from "visual
refinement".
Deviations: one sample per iteration, not Eureka's K = 16 programs per iteration with the
best kept (a run's model spending stays that of VGRS); refinement at stagnation, the suite's
trigger, not after each full training run; the two-level learner instead of PPO; the
components are the program's ``term_<name>`` variables (Eureka's programs return a dict of
components), summarised as mean, std, min and max over a sample of recent high-level
windows, where Eureka lists each component's value at training checkpoints.
"""

from __future__ import annotations

import math
import re
from collections import deque
from dataclasses import dataclass, field
from typing import Annotated, Any

import numpy as np

from benchmark.floor.context import RunContext
from benchmark.floor.fm.stages import Example, ExampleInputs, declare_stage
from benchmark.floor.fm.standins import TERM_MARK, DenseTerm, compose_program
from benchmark.floor.ranges import Range, check_ranges
from benchmark.floor.reward_code import RewardCodeError, compile_reward, extract_code
from envs.base import TaskSpec
from methods.base import Method, register_method
from methods.core.demos import DemoConfig
from methods.core.deploy import TwoLevelPolicy
from methods.core.hierarchy import (
    EpisodeLog,
    TwoLevelConfig,
    TwoLevelLearner,
    load_two_level_state,
    two_level_state,
)
from methods.core.reward_synthesis import (
    FeedbackConfig,
    FeedbackLoop,
    Refinement,
    RewardSynthesizer,
)
from methods.core.sac import AgentConfig
from methods.eureka.reward_stats import (
    TOTAL,
    Reflection,
    TermStats,
    parse_table,
    recent_inputs,
    render_table,
    term_statistics,
)

_FLAT = 1e-4
"""A component whose std is under this times max(1, |mean|) barely varies (the stand-in)."""
_DOMINANT = 10.0
"""A component whose |mean| exceeds this many times every other varying one's dominates."""
_STOP = frozenset(["the", "and", "then", "only", "its", "with", "from", "for", "into", "onto"])


def _prompt_text(messages: list[dict[str, Any]]) -> str:
    """Returns the text of the user messages (the parts a text model reads)."""
    parts = []
    for m in messages:
        if m.get("role") != "user":
            continue
        content = m.get("content", "")
        if isinstance(content, list):
            parts += [str(p.get("text", "")) for p in content if p.get("type") == "text"]
        else:
            parts.append(str(content))
    return "\n".join(parts)


def _words(text: str) -> set[str]:
    return {w for w in re.findall(r"[a-z]+", text.lower()) if len(w) > 2 and w not in _STOP}


def _related_term(terms: tuple[DenseTerm, ...], used: list[str], text: str) -> str | None:
    """Returns the unused stand-in term most related to the instruction: the most words
    shared between the instruction and the term's name and the prompt's descriptions of the
    API members its expression calls, plus one where the expression reads ``goal`` (the
    episode's final goal, the instruction's target); ties go to the task's preference order.
    None when no unused term shares anything with the instruction."""
    instruction = re.search(r"^Instruction: (.*)$", text, re.M)
    wanted = _words(instruction.group(1) if instruction else "")
    docs = dict(re.findall(r"^- api\.(\w+)(.*)$", text, re.M))
    best, best_score = None, 0
    for term in terms:
        if term.name in used:
            continue
        calls = re.findall(r"api\.(\w+)", term.expression)
        words = _words(" ".join([term.name, *calls, *(docs.get(c, "") for c in calls)]))
        score = len(words & wanted) + bool(re.search(r"\bgoal\b", term.expression))
        if score > best_score:
            best, best_score = term.name, score
    return best


def _varying(stats: Reflection) -> dict[str, TermStats]:
    """The components (not the total) whose values vary over the sample."""
    return {t.name: t for t in stats.terms if t.name != TOTAL and t.std is not None
            and t.mean is not None and t.std > _FLAT * max(1.0, abs(t.mean))}


def _dominant(stats: Reflection) -> tuple[str, float] | None:
    """Returns a varying component more than ``_DOMINANT`` times larger than every other
    varying one, and the power of ten that brings it back within that factor."""
    varying = {n: abs(t.mean or 0.0) for n, t in _varying(stats).items()}
    if len(varying) < 2:
        return None
    big = max(varying, key=lambda n: varying[n])
    rest = max(v for n, v in varying.items() if n != big)
    if rest <= 0 or varying[big] <= _DOMINANT * rest:
        return None
    return big, 10.0 ** -math.floor(math.log10(varying[big] / rest))


def _carry_lines(program: str, new: str, scale: tuple[str, float] | None) -> str:
    """Keeps the current program's assignment of every term ``new`` shares with it (so an
    earlier scaling stays), and scales the dominant one."""
    lines = {m.group(1): m.group(0) for m in re.finditer(r"^ *term_(\w+) = .*$", program, re.M)}
    if scale is not None and scale[0].removeprefix("term_") in lines:
        name, factor = scale[0].removeprefix("term_"), scale[1]
        head, rhs = lines[name].split(" = ", 1)
        lines[name] = f"{head} = {factor:g} * ({rhs})"
    return re.sub(r"^ *term_(\w+) = .*$", lambda m: lines.get(m.group(1), m.group(0)), new,
                  flags=re.M)


def standin_reflection(task: TaskSpec, context: dict[str, Any],
                       messages: list[dict[str, Any]]) -> str:
    """The offline stand-in coder's answer to reward reflection, from the prompt alone.

    It reads the statistics table, the program and the instruction out of the prompt. A
    component more than 10 times larger than every other varying one is scaled down; else,
    when success is zero or no component varies (the sparse term is constant while nothing
    succeeds), the unused stand-in term most related to the instruction is added; else the
    program is returned unchanged, and the answer says so.
    """
    text = _prompt_text(messages)
    try:
        program = extract_code(text, task.reward_signature.function).strip() + "\n"
    except RewardCodeError:  # a prompt without the program: nothing to carry over
        program = ""
    nxt = re.search(r"write version (\d+)", text, re.I)
    version = int(nxt.group(1)) if nxt else 2
    stats = parse_table(text)
    used = TERM_MARK.findall(program)
    if stats is None:
        return _answer("the prompt holds no statistics table; program kept", program)
    scale = _dominant(stats)
    if scale is not None:
        why = (f"{scale[0]} is more than {_DOMINANT:g} times every other varying component; "
               f"scaled by {scale[1]:g}")
        if scale[0].removeprefix("term_") in used or scale[0] == "term_success":
            return _answer(why, _carry_lines(program, compose_program(
                task, used, version, f"reward reflection: {why}"), scale))
    varying = _varying(stats)
    if stats.success_rate > 0 and varying:
        return _answer(f"success is {stats.success_rate:.2f} and no component dominates: "
                       "nothing in the statistics calls for a change; program kept", program)
    term = _related_term(task.standin.dense_terms if task.standin else (), used, text)
    if term is None:
        return _answer(f"success is {stats.success_rate:.2f} and no unused term relates to the "
                       "instruction; program kept", program)
    flat = [t.name for t in stats.terms if t.name != TOTAL and t.name not in varying]
    why = (f"success is {stats.success_rate:.2f}"
           + (f" and {', '.join(flat)} barely {'varies' if len(flat) == 1 else 'vary'}"
              if flat else "")
           + f"; added term '{term}', the unused term most related to the instruction")
    return _answer(why, _carry_lines(program, compose_program(
        task, [*used, term], version, f"reward reflection: {why}"), None))


def _answer(why: str, program: str) -> str:
    return f"Stand-in coder (reward reflection): {why}.\n\n```python\n{program}```\n"


def example_statistics(inputs: ExampleInputs) -> Example:
    """The statistics ``rsbench fm ask`` shows: the current program's terms on states the task
    samples (a run shows those of its recent training windows; without training, success 0)."""
    task, version = inputs.task, inputs.version
    compiled = compile_reward(inputs.program().strip(), task)
    rows = task.sample_reward_inputs(256, np.random.default_rng(0))
    states = tuple(rows[k] for k in task.reward_signature.array_args)
    terms = term_statistics(compiled, task, states)
    return Example({"statistics": render_table(Reflection(version, 0.0, 20, 0, 256, terms))})


REFLECTION = declare_stage("eureka", "coder", standin_reflection, code=True, program=True,
                           values=("statistics",), example=example_statistics)
"""Version m+1 from the current program and its training statistics (reward reflection)."""


@dataclass(frozen=True)
class EurekaConfig:
    """Config of eureka: VGRS's, with refinement from training statistics, not frames."""

    agent: AgentConfig = field(default_factory=AgentConfig)
    """SAC at both levels (methods/core/sac.py)."""
    two_level: TwoLevelConfig = field(default_factory=TwoLevelConfig)
    """The two-level learner (methods/core/hierarchy.py)."""
    demos: DemoConfig = field(default_factory=DemoConfig)
    """Scripted demonstrations and what the learner does with them (methods/core/demos.py)."""
    feedback: FeedbackConfig = field(default_factory=FeedbackConfig)
    """The trigger and refinement (methods/core/reward_synthesis.py)."""
    # The synthesized program.
    max_repairs: Annotated[int, Range(ge=0)] = 2
    """Repairs asked for after a refused program before the previous version stays."""

    # Reward reflection.
    reflection_samples: Annotated[int, Range(ge=1)] = 256
    """High-level windows of the latest ``window`` episodes the component statistics are
    computed on (a fixed number, drawn with the method's own seeded stream)."""

    def __post_init__(self) -> None:
        check_ranges(self)


@register_method("eureka")
class Eureka(Method):
    """VGRS whose refinement reads the program's training statistics (Eureka's reflection)."""

    Config = EurekaConfig
    fm_roles = ("coder",)

    def __init__(self, task: TaskSpec, cfg: EurekaConfig, ctx: RunContext) -> None:
        super().__init__(task, cfg, ctx)
        self.reward = RewardSynthesizer(task, ctx, cfg.max_repairs,
                                        space=task.subgoals(cfg.two_level.subgoals))
        self.learner = TwoLevelLearner(task, cfg.agent, cfg.two_level, ctx, self.reward,
                                       demos=cfg.demos)
        self.feedback = FeedbackLoop(cfg.feedback, ctx, self.reward, self._reflect)
        # Success of the latest episodes trained with the version in force, for the table.
        self.successes: deque[float] = deque(maxlen=cfg.feedback.window)
        self.version_episodes = 0
        self.stats_rng = ctx.child_rng(3)  # its own stream: the learner's draws stay as they are

    def _after_episode(self, episode: EpisodeLog) -> None:
        self.successes.append(float(episode.success))
        self.version_episodes += 1
        self.feedback.after_episode(episode)

    def reflection(self) -> Reflection:
        """Returns the statistics of the current program on the latest episodes."""
        n = self.cfg.reflection_samples
        inputs = recent_inputs(self.learner, len(self.successes), n, self.stats_rng)
        return Reflection(self.reward.version, float(np.mean(self.successes)),
                          len(self.successes), self.version_episodes, n,
                          term_statistics(self.reward.program, self.task, inputs))

    def _reflect(self, failure: EpisodeLog) -> Refinement:
        """Reward reflection: the coder rewrites the program from its statistics (no frames:
        the failed episode is not shown)."""
        stats = self.reflection()
        self.ctx.event("reward_reflection", version=stats.version,
                       success_rate=stats.success_rate, episodes=stats.episodes,
                       terms=[[t.name, t.mean, t.std, t.min, t.max] for t in stats.terms])
        accepted = self.reward.refine("", stage=REFLECTION, statistics=render_table(stats))
        if accepted:  # the next table covers the new version's episodes only
            self.successes.clear()
            self.version_episodes = 0
        return Refinement(accepted)

    def learn(self, env_steps: int) -> None:
        if self.reward.program is None:
            self.reward.initial()
        self.learner.learn_chunk(env_steps, self._after_episode)
        self.ctx.log("train/reward_version", self.reward.version)

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Deployment: the two MLPs only, a new subgoal every k calls."""
        return self.learner.act(obs)

    def reset_episode(self) -> None:
        self.learner.reset_episode()

    def deployed(self) -> TwoLevelPolicy | None:
        return self.learner.deployed()

    def state_dict(self) -> dict[str, Any]:
        return {**two_level_state(self.learner), "reward": self.reward.state_dict(),
                **self.feedback.state_dict(),
                "reflection": {"successes": list(self.successes),
                               "episodes": self.version_episodes,
                               "rng": self.stats_rng.bit_generator.state}}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        load_two_level_state(self.learner, state)
        self.reward.load_state_dict(state["reward"])
        self.feedback.load_state_dict(state)
        reflection = state["reflection"]
        self.successes = deque(reflection["successes"], maxlen=self.cfg.feedback.window)
        self.version_episodes = int(reflection["episodes"])
        self.stats_rng.bit_generator.state = reflection["rng"]
