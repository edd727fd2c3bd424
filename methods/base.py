"""The method contract (DESIGN.md section 4, "Method") and the method registry."""

from __future__ import annotations

import abc
import dataclasses
from typing import TYPE_CHECKING, Any, ClassVar

import numpy as np

from benchmark.floor.errors import RsbenchError
from benchmark.floor.registry import Registry

if TYPE_CHECKING:
    from benchmark.floor.context import RunContext
    from envs.base import TaskSpec
    from methods.core.model_in_loop import HeldAnswers, LatencyClock

METHODS: Registry[type[Method]] = Registry("method")


class Method(abc.ABC):
    """A learning method. The harness owns the schedule; the method owns its learning.

    The harness calls ``learn`` in chunks, evaluates ``act`` with the same protocol for every
    method, and checkpoints ``state_dict()`` after every evaluation. ``state_dict`` must hold
    everything needed to continue exactly (networks, optimisers, buffers, normalisers, the
    method's own RNGs and counters); the harness saves the global RNGs itself.
    """

    Config: ClassVar[type]
    """The method's frozen config dataclass; profiles and ``--set`` are checked against it."""
    name: ClassVar[str]
    """Registered name, set by ``register_method``."""
    fm_roles: ClassVar[tuple[str, ...]] = ()
    """FM roles the method calls through ``ctx.fm`` (recorded in the manifest, and their
    models are part of the run id)."""

    model_in_loop: ClassVar[bool] = False
    """True for a method that asks a model while it acts (cap's policy, direct_vlm's
    planner): with ``run.latency_aware`` the harness evaluates it a second time through
    ``hold_for_latency``. Every other method's evaluation is the same with it on or off."""

    def __init__(self, task: TaskSpec, cfg: Any, ctx: RunContext) -> None:
        self.task = task
        self.cfg = cfg
        self.ctx = ctx

    @abc.abstractmethod
    def learn(self, env_steps: int) -> None:
        """Trains for at least ``env_steps`` environment steps, counted with ``ctx.count_steps``."""

    @abc.abstractmethod
    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        """Returns the deployment action for one observation (no exploration noise)."""

    def reset_episode(self) -> None:  # noqa: B027 (an optional hook, not abstract)
        """Called by the evaluation before each episode; methods with memory (a hierarchical
        policy's current subgoal) clear it here. The default does nothing."""

    def eval_render_size(self) -> int:
        """Returns the frame size (pixels) the method renders while it acts; 0 (the default)
        for none. A VLM in the loop (direct_vlm) returns its frame size: the harness then
        creates the evaluation env with off-screen rendering and hands it to ``watch``."""
        return 0

    def watch(self, env: Any) -> None:  # noqa: B027 (an optional hook, not abstract)
        """Receives the env ``act`` is about to be evaluated on, before each evaluation (a
        method that looks at the scene renders it). The default does nothing."""

    def hold_for_latency(self, clock: LatencyClock | None) -> HeldAnswers | None:
        """Switches latency-aware acting on (``clock``) or off (None) for the evaluations that
        follow: ``act`` then holds the model's last answer while a call is in flight
        (methods/core/model_in_loop.py ``HeldAnswers``, which it returns so that the harness
        can report its calls). Only a ``model_in_loop`` method overrides it; the default
        returns None and changes nothing."""
        return None

    def deployed(self) -> Any:
        """Returns the deployment policy without PyTorch (an object with ``act(obs)`` and
        ``reset()``, see methods/core/deploy.py), or None where the method has no such form;
        ``rsbench latency`` times it next to ``act``. The default is None."""
        return None

    @abc.abstractmethod
    def state_dict(self) -> dict[str, Any]:
        """Returns everything needed to resume training exactly."""

    @abc.abstractmethod
    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores what ``state_dict`` returned."""

    @classmethod
    def supports(cls, task: TaskSpec) -> str | None:
        """Returns None when the method runs on ``task``, else why not (one phrase).

        The harness refuses other (task, method) pairs with that reason before any folder is
        made, a sweep over ``all`` methods leaves them out, and the contract tests run a
        method only on the tasks it supports. The default is every task; a method written
        for goal-dict Fetch tasks would return, e.g., "needs a Fetch arm" unless
        ``"fetch" in task.tags``.
        """
        return None

    @classmethod
    def summary(cls) -> str:
        """Returns the first line of the class docstring (shown by ``rsbench list``)."""
        return (cls.__doc__ or "").strip().splitlines()[0] if cls.__doc__ else ""


def register_method(name: str):
    """Class decorator: registers a Method subclass under ``name``.

    Checks the contract that can be checked statically: a frozen ``Config`` dataclass.
    """

    def decorator(cls: type[Method]) -> type[Method]:
        config = getattr(cls, "Config", None)
        if config is None or not dataclasses.is_dataclass(config):
            raise RsbenchError(f"method '{name}': Config must be a dataclass")
        if not config.__dataclass_params__.frozen:  # type: ignore[attr-defined]
            raise RsbenchError(f"method '{name}': Config must be a frozen dataclass")
        cls.name = name
        METHODS.add(name, cls)
        return cls

    return decorator


def get_method(name: str) -> type[Method]:
    """Returns the registered method class ``name`` (importing the methods package first)."""
    import methods  # noqa: F401  (importing the package registers every method)

    return METHODS.get(name)
