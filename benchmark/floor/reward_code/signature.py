"""What a reward program must define, and what the sandbox needs of a task."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np


@dataclass(frozen=True)
class RewardSignature:
    """The function a task's synthesized reward programs must define (DESIGN.md section 4).

    Programs receive batches: every array argument has a leading dimension N, and the
    program returns rewards of shape (N,). The last argument is the task's reward API object.
    """

    function: str = "compute_reward"
    """Name of the function the program defines."""
    args: tuple[str, ...] = ("achieved", "subgoal", "goal", "api")
    """Positional argument names, in order; the last one is the reward API object."""
    doc: str = (
        "achieved: (N, D) achieved state after k steps; subgoal: (N, D) the proposed subgoal; "
        "goal: (N, D) the episode's final goal; api: the task's reward API."
    )
    """What each argument holds, shown to the coder in prompts."""

    @property
    def array_args(self) -> tuple[str, ...]:
        """Returns the argument names that carry arrays (all but the API object)."""
        return self.args[:-1]


class RewardTask(Protocol):
    """What the sandbox reads of a task (``envs.base.TaskSpec`` is one): the floor never
    imports ``envs``, so it names the fields it uses here."""

    @property
    def name(self) -> str: ...

    @property
    def reward_signature(self) -> RewardSignature: ...

    @property
    def reward_api(self) -> Callable[[], Any]: ...

    @property
    def sample_reward_inputs(
        self) -> Callable[[int, np.random.Generator], dict[str, np.ndarray]] | None: ...
