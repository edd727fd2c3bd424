"""The update schedule shared by every learner: gradient steps owed per environment step."""

from __future__ import annotations


def due_updates(debt: float, steps: int, ratio: float, ready: bool) -> tuple[int, float]:
    """Returns (gradient steps to take now, the debt left) after ``steps`` env steps.

    Each env step adds ``ratio`` gradient steps to the debt; whole steps are paid once the
    learner is ``ready`` (its warm-up episodes are over), the fraction carries over. The
    float arithmetic is the one the learners always did (add, then subtract 1.0 per step),
    so stored runs replay unchanged.
    """
    debt += steps * ratio
    due = 0
    while ready and debt >= 1.0:
        debt -= 1.0
        due += 1
    return due, debt
