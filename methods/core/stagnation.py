"""The event trigger of DESIGN.md section 1, step 4: stagnation of training success.

A moving average ``eta_w`` of per-episode training success over a window of ``window``
episodes is tracked; the detector fires when the window is full, the slope of ``eta_w`` over
the last ``window`` values is within ``slope_eps`` of zero, and ``eta_w`` is below ``level``.
After it fires, the history is cleared, so the next trigger needs a full new window.
"""

from __future__ import annotations

from collections import deque
from typing import Any

import numpy as np


class StagnationDetector:
    """Moving-average success with slope and level thresholds; resets after it fires."""

    def __init__(self, window: int, slope_eps: float, level: float) -> None:
        self.window, self.slope_eps, self.level = window, slope_eps, level
        self.successes: deque[float] = deque(maxlen=window)
        self.averages: deque[float] = deque(maxlen=window)
        self.fired_eta = 0.0
        """eta_w when the detector last fired, read before its reset (what events report)."""

    @property
    def eta(self) -> float:
        """The current moving average of success (0 before any episode)."""
        return float(np.mean(self.successes)) if self.successes else 0.0

    def slope(self) -> float:
        """Least-squares slope of eta_w per episode over the stored averages."""
        if len(self.averages) < 2:
            return float("nan")
        y = np.asarray(self.averages)
        return float(np.polyfit(np.arange(len(y)), y, 1)[0])

    def update(self, success: float) -> bool:
        """Adds one episode's success; returns True when stagnation is detected (and resets)."""
        self.successes.append(float(success))
        self.averages.append(self.eta)
        if len(self.averages) < self.window:
            return False
        if abs(self.slope()) <= self.slope_eps and self.eta < self.level:
            self.fired_eta = self.eta
            self.reset()
            return True
        return False

    def reset(self) -> None:
        """Clears the history (eta_w resets after a refinement)."""
        self.successes.clear()
        self.averages.clear()

    def state_dict(self) -> dict[str, Any]:
        return {"successes": list(self.successes), "averages": list(self.averages)}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.successes = deque(state["successes"], maxlen=self.window)
        self.averages = deque(state["averages"], maxlen=self.window)
