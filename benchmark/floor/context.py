"""RunContext: what the harness hands a method (seeded RNGs, env seeds, logging, device)."""

from __future__ import annotations

from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch

from benchmark.floor.fm.gateway import FMGateway
from benchmark.floor.runlog import REWARD_VERSIONS, RunLog


class RunContext:
    """Per-run services for a method.

    Attributes:
        seed: the run seed.
        rng: a NumPy Generator seeded from the run seed; saved in every checkpoint.
        device: the torch device the method should train on.
        run_dir: the run folder (a method may write artefacts such as reward versions here).
        env_steps: environment steps taken so far, advanced by ``count_steps``.
        fm: the foundation-model gateway (opened on first use; every call is logged as an
            ``fm_call`` event with its cache key).
    """

    def __init__(self, seed: int, run_dir: Path, log: RunLog, device: str = "cpu",
                 fm_factory: Callable[[Callable[[dict], None]], Any] | None = None) -> None:
        self.seed = seed
        self.run_dir = Path(run_dir)
        self.device = torch.device(device)
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 0]))
        self.env_steps = 0
        self._log = log
        self._fm_factory = fm_factory
        self._fm: Any = None
        self._fm_state: dict[str, int] = {}

    @property
    def fm(self) -> Any:
        """The run's FMGateway; calls are logged as events and count against the budget."""
        if self._fm is None:
            if self._fm_factory is None:
                self._fm = FMGateway(on_call=lambda d: self.event("fm_call", **d))
            else:
                self._fm = self._fm_factory(lambda d: self.event("fm_call", **d))
            self._fm.load_state_dict(self._fm_state)
        return self._fm

    @property
    def reward_dir(self) -> Path:
        """Returns the run's folder of reward-program attempts (``reward_versions/``)."""
        return self.run_dir / REWARD_VERSIONS

    def episode_seed(self, episode: int) -> int:
        """Returns the env seed of training episode ``episode``, derived from the run seed.

        Seeding every episode from (run seed, episode index) makes each episode reproducible
        on its own, so a resumed run meets exactly the start states it would have met.
        """
        return int(np.random.SeedSequence([self.seed, 1, episode]).generate_state(1)[0])

    def demo_seed(self, episode: int) -> int:
        """Returns the env seed of demonstration episode ``episode`` (a stream of its own, so
        demonstrations never replay a training episode's start state)."""
        return int(np.random.SeedSequence([self.seed, 3, episode]).generate_state(1)[0])

    def child_rng(self, stream: int) -> np.random.Generator:
        """Returns an independent Generator for a method's own purpose ``stream`` (any int;
        each stream is independent of the others and of ``rng``)."""
        return np.random.default_rng(np.random.SeedSequence([self.seed, 2, stream]))

    def count_steps(self, n: int = 1) -> None:
        """Advances the environment step counter by ``n``."""
        self.env_steps += n

    def log(self, name: str, value: float) -> None:
        """Records a training scalar at the current step (train.csv)."""
        self._log.train_row(self.env_steps, name, value)

    def event(self, kind: str, **data: Any) -> None:
        """Records an event at the current step (events.jsonl)."""
        self._log.event(self.env_steps, kind, data)

    def state_dict(self) -> dict[str, Any]:
        """Returns the context's own resumable state."""
        fm_state = self._fm.state_dict() if self._fm is not None else self._fm_state
        return {"env_steps": self.env_steps, "rng": self.rng.bit_generator.state, "fm": fm_state}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        """Restores the state returned by ``state_dict``."""
        self.env_steps = int(state["env_steps"])
        self.rng.bit_generator.state = state["rng"]
        self._fm_state = dict(state.get("fm", {}))
        if self._fm is not None:
            self._fm.load_state_dict(self._fm_state)
