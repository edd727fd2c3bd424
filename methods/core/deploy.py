"""Deployment without PyTorch: a trained policy as a few NumPy matrix products.

DESIGN.md section 1, step 5: a deployed two-level policy is only its two MLPs. At batch 1 a
PyTorch forward pass spends most of its time in per-operator dispatch, not in arithmetic,
so the deployed form keeps the arithmetic and drops the framework:

- the deterministic action of the squashed-Gaussian actor is ``tanh`` of the mean head, so
  the log-std half of the last layer is dropped;
- the input normaliser ``clip((clip(x, -c_obs, c_obs) - mean) / std, -c_norm, c_norm)`` is
  one clip of the raw input to ``[max(-c_obs, mean - c_norm std), min(c_obs, mean + c_norm
  std)]`` followed by an affine map, and the affine map is folded into the first layer;
- every weight is a contiguous float32 array, and activations are applied in place.

The result equals the PyTorch policy's action up to float32 rounding (``rsbench latency``
checks the largest difference on the observations it times). ``SubgoalMap``, the two-level
learner's map between high-level actions and subgoals (methods/core/hierarchy.py), is NumPy
only and lives here, where both the learner and its deployed form find it.
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
import torch

from envs.base import SubgoalSpace
from methods.core.nets import SquashedGaussianActor
from methods.core.normalizer import Normalizer

_ACTIVATIONS = {
    torch.nn.Tanh: lambda h: np.tanh(h, out=h),
    torch.nn.ReLU: lambda h: np.maximum(h, 0.0, out=h),
    torch.nn.ELU: lambda h: np.where(h > 0, h, np.expm1(np.minimum(h, 0.0))),
}


class NumpyActor:
    """The deterministic action of a SquashedGaussianActor on normalised, concatenated inputs.

    Args:
        actor: the trained actor.
        norms: the normalisers of the input's parts, in concatenation order.
    """

    def __init__(self, actor: SquashedGaussianActor, norms: Sequence[Normalizer]) -> None:
        linears = [m for m in actor.body if isinstance(m, torch.nn.Linear)]
        acts = [m for m in actor.body if not isinstance(m, torch.nn.Linear)]
        self.activations = [_ACTIVATIONS[type(m)] for m in acts]
        weights = [lin.weight.detach().double().numpy().T for lin in linears]
        biases = [lin.bias.detach().double().numpy() for lin in linears]
        weights[-1] = weights[-1][:, : actor.act_dim]  # the mean head only
        biases[-1] = biases[-1][: actor.act_dim]
        mean = np.concatenate([n.mean for n in norms]).astype(np.float64)
        std = np.concatenate([n.std for n in norms]).astype(np.float64)
        obs_clip = np.concatenate([np.full(len(n.mean), n.obs_clip) for n in norms])
        norm_clip = np.concatenate([np.full(len(n.mean), n.norm_clip) for n in norms])
        self.lo = np.maximum(-obs_clip, mean - norm_clip * std).astype(np.float32)
        self.hi = np.minimum(obs_clip, mean + norm_clip * std).astype(np.float32)
        # (x - mean) / std @ W + b  ==  x @ (W / std) + (b - (mean / std) @ W)
        biases[0] = biases[0] - (mean / std) @ weights[0]
        weights[0] = weights[0] / std[:, None]
        self.weights = [np.ascontiguousarray(w, dtype=np.float32) for w in weights]
        self.biases = [b.astype(np.float32) for b in biases]

    def __call__(self, x: np.ndarray) -> np.ndarray:
        """Returns the action in [-1, 1] for one raw (unnormalised) input vector."""
        h = np.clip(x.astype(np.float32), self.lo, self.hi)
        for w, b, activation in zip(self.weights, self.biases, self.activations):
            h = np.dot(h, w)
            h += b
            h = activation(h)
        out = np.dot(h, self.weights[-1])
        out += self.biases[-1]
        return np.tanh(out, out=out)


class FlatPolicy:
    """A deployed goal-conditioned flat policy: action = actor([observation, goal])."""

    def __init__(self, actor: SquashedGaussianActor, obs_norm: Normalizer,
                 goal_norm: Normalizer) -> None:
        self.actor = NumpyActor(actor, (obs_norm, goal_norm))

    def reset(self) -> None:
        """A flat policy has no memory."""

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        return self.actor(np.concatenate((obs["observation"], obs["desired_goal"])))


class SubgoalMap:
    """Maps high-level actions in [-1, 1] to subgoals and subgoals into achieved-goal vectors,
    and tells whether an achieved state reached a subgoal.

    With ``reach`` 0 an action addresses the whole subgoal space; with ``reach`` f > 0 it is
    an offset from ``origin`` (the subgoal-space state where the window starts) of at most
    f times each entry's range. Either way the subgoal is a point of the space, clipped to
    its bounds. The reach test is per entry, ``|s'[i] - g[i]| <= tolerance[i]`` in each
    entry's units, or, with ``eps`` > 0, one Euclidean threshold over all entries (the
    paper's ``||s' - g|| <= eps``).
    """

    def __init__(self, space: SubgoalSpace, reach: float = 0.0, eps: float = 0.0) -> None:
        self.space = space
        self.idx = np.asarray(space.indices)
        self.low, self.high = np.asarray(space.low), np.asarray(space.high)
        self.relative = reach > 0
        self.radius = reach * (self.high - self.low)
        self.eps = eps
        self.tolerance = np.asarray(space.tolerances, dtype=np.float64)

    def gap(self, achieved: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        """Returns how far subgoal-space states are from subgoals, in units of the reach
        test (a gap of at most 1 has reached): the largest per-entry error over its
        tolerance, or, with ``eps`` > 0, the Euclidean distance over ``eps``."""
        err = np.asarray(achieved, dtype=np.float64) - np.asarray(subgoal, dtype=np.float64)
        if self.eps > 0:
            return np.linalg.norm(err, axis=-1) / self.eps
        return np.max(np.abs(err) / self.tolerance, axis=-1)

    def reached(self, achieved: np.ndarray, subgoal: np.ndarray) -> np.ndarray:
        """Returns whether subgoal-space states reached subgoals (the low level's reward is
        ``reached - 1``)."""
        return self.gap(achieved, subgoal) <= 1.0

    @property
    def dim(self) -> int:
        """Number of subgoal entries (the high level's action size)."""
        return len(self.idx)

    def from_action(self, action: np.ndarray, origin: np.ndarray | None = None) -> np.ndarray:
        """Returns the subgoals of high-level actions (relative ones offset from ``origin``)."""
        action = np.asarray(action)
        if self.relative:
            return np.clip(np.asarray(origin) + self.radius * action, self.low, self.high)
        return self.low + (action + 1.0) * 0.5 * (self.high - self.low)

    def to_action(self, subgoal: np.ndarray, origin: np.ndarray | None = None) -> np.ndarray:
        """Returns the high-level actions that propose ``subgoal``, clipped to [-1, 1]."""
        if self.relative:
            scaled = (np.asarray(subgoal) - np.asarray(origin)) / self.radius
        else:
            scaled = 2.0 * (np.asarray(subgoal) - self.low) / (self.high - self.low) - 1.0
        return np.clip(scaled, -1.0, 1.0)

    def project(self, achieved: np.ndarray) -> np.ndarray:
        """Returns the subgoal-space entries of achieved-goal vectors."""
        return np.asarray(achieved)[..., self.idx]

    def embed(self, subgoal: np.ndarray, achieved: np.ndarray) -> np.ndarray:
        """Returns achieved-goal vectors with the subgoal's entries written in."""
        full = np.array(achieved, dtype=np.float64, copy=True)
        full[..., self.idx] = subgoal
        return full


class TwoLevelPolicy:
    """A deployed two-level policy: a new subgoal every ``k`` calls, then the low level.

    Args:
        high, low: the trained actors; norms: (observation, goal, subgoal) normalisers.
        subgoal_map: the learner's SubgoalMap (absolute or relative subgoals); k: its window.
    """

    def __init__(self, high: SquashedGaussianActor, low: SquashedGaussianActor,
                 norms: tuple[Normalizer, Normalizer, Normalizer], subgoal_map: SubgoalMap,
                 k: int) -> None:
        obs_norm, goal_norm, sub_norm = norms
        self.high = NumpyActor(high, (obs_norm, goal_norm))
        self.low = NumpyActor(low, (obs_norm, sub_norm))
        self.sub, self.k = subgoal_map, k
        self.t = 0
        self.subgoal: np.ndarray | None = None

    def reset(self) -> None:
        """Forgets the current subgoal (a new episode starts)."""
        self.t, self.subgoal = 0, None

    def act(self, obs: dict[str, np.ndarray]) -> np.ndarray:
        observation = obs["observation"]
        if self.t % self.k == 0:
            high_a = self.high(np.concatenate((observation, obs["desired_goal"])))
            self.subgoal = self.sub.from_action(high_a, self.sub.project(obs["achieved_goal"]))
        self.t += 1
        assert self.subgoal is not None  # set at the first call of every episode
        return self.low(np.concatenate((observation, self.subgoal)))
