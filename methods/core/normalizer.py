"""Running mean/std normaliser with clipping (the HER baselines' convention).

Inputs are clipped to ``obs_clip`` before statistics are taken, normalised with a std floored
at ``eps``, and the result clipped to ``norm_clip`` (paper table: obs clip 200, norm clip 5,
norm eps 0.01).
"""

from __future__ import annotations

from typing import Any

import numpy as np


class Normalizer:
    """Per-dimension running statistics, updated in batches."""

    def __init__(self, dim: int, obs_clip: float = 200.0, norm_clip: float = 5.0,
                 eps: float = 0.01) -> None:
        self.obs_clip, self.norm_clip, self.eps = obs_clip, norm_clip, eps
        self.sum = np.zeros(dim)
        self.sumsq = np.zeros(dim)
        self.count = 0
        self.mean = np.zeros(dim, dtype=np.float32)
        self.std = np.ones(dim, dtype=np.float32)

    def update(self, x: np.ndarray) -> None:
        """Adds a batch (..., dim) to the statistics."""
        x = np.clip(np.asarray(x, dtype=np.float64), -self.obs_clip, self.obs_clip)
        x = x.reshape(-1, x.shape[-1])
        self.sum += x.sum(0)
        self.sumsq += np.square(x).sum(0)
        self.count += len(x)
        mean = self.sum / self.count
        var = np.maximum(self.eps**2, self.sumsq / self.count - np.square(mean))
        self.mean, self.std = mean.astype(np.float32), np.sqrt(var).astype(np.float32)

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Returns the normalised, clipped input."""
        x = np.clip(x, -self.obs_clip, self.obs_clip)
        return np.clip((x - self.mean) / self.std, -self.norm_clip, self.norm_clip)

    def state_dict(self) -> dict[str, Any]:
        return {"sum": self.sum.copy(), "sumsq": self.sumsq.copy(), "count": self.count,
                "mean": self.mean.copy(), "std": self.std.copy()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.sum, self.sumsq = state["sum"].copy(), state["sumsq"].copy()
        self.count = int(state["count"])
        self.mean, self.std = state["mean"].copy(), state["std"].copy()
