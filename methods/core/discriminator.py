"""A binary discriminator D(x) -> logit, trained with logistic loss and a gradient penalty.

Shared by the adversarial methods: one tells expert from policy transitions (adversarial
imitation, Kostrikov et al. 2019), another reachable (relabelled) subgoals from a high level's
proposals (Wang et al. 2023). "Positive" is the class the learner should imitate (expert,
reachable).
"""

from __future__ import annotations

from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from methods.core.nets import mlp


class Discriminator:
    """An MLP logit D(x) with Adam; ``update`` takes one step on a positive and a negative batch.

    Args:
        in_dim: input size.
        hidden, layers, activation: the MLP (methods/core/nets.py).
        lr: Adam learning rate.
        grad_penalty: weight of the gradient penalty on inputs interpolated between the two
            batches, (||grad D|| - 1)^2 (Gulrajani et al. 2017, as Kostrikov et al. 2019 use
            it; 0: none).
        device: torch device.
    """

    def __init__(self, in_dim: int, hidden: int, layers: int, activation: str, lr: float,
                 grad_penalty: float, device: torch.device | str = "cpu") -> None:
        self.device = torch.device(device)
        self.net = mlp(in_dim, 1, hidden, layers, activation).to(self.device)
        self.opt = torch.optim.Adam(self.net.parameters(), lr=lr)
        self.grad_penalty = grad_penalty

    def _t(self, x: np.ndarray | torch.Tensor) -> torch.Tensor:
        return torch.as_tensor(x, dtype=torch.float32, device=self.device)

    def logits(self, x: np.ndarray | torch.Tensor) -> torch.Tensor:
        """Returns D's logits, shape (B,), differentiable in ``x`` (for an adversarial term)."""
        return self.net(self._t(x)).squeeze(-1)

    @torch.no_grad()
    def prob_positive(self, x: np.ndarray) -> np.ndarray:
        """Returns sigmoid(D(x)), the probability that ``x`` is of the positive class, (B,)."""
        return torch.sigmoid(self.logits(x)).cpu().numpy()

    @torch.no_grad()
    def log_ratio(self, x: np.ndarray) -> np.ndarray:
        """Returns log D - log(1 - D) = the logit, the imitation reward of Kostrikov et al. 2019
        (eq. 3)."""
        return self.logits(x).cpu().numpy()

    def update(self, positive: np.ndarray, negative: np.ndarray,
               rng: np.random.Generator) -> dict[str, float]:
        """One logistic-regression step: positive -> 1, negative -> 0, plus the penalty.

        ``rng`` draws the interpolation weights, so the step is reproducible from the
        method's own generator.
        """
        pos, neg = self._t(positive), self._t(negative)
        pos_logit, neg_logit = self.logits(pos), self.logits(neg)
        loss = (F.binary_cross_entropy_with_logits(pos_logit, torch.ones_like(pos_logit))
                + F.binary_cross_entropy_with_logits(neg_logit, torch.zeros_like(neg_logit)))
        out = {"disc_loss": loss.item()}
        if self.grad_penalty > 0:
            n = min(len(pos), len(neg))
            eps = self._t(rng.random((n, 1)))
            mixed = (eps * pos[:n] + (1 - eps) * neg[:n]).requires_grad_(True)
            grad, = torch.autograd.grad(self.logits(mixed).sum(), mixed, create_graph=True)
            penalty = (grad.norm(dim=-1) - 1.0).pow(2).mean()
            loss = loss + self.grad_penalty * penalty
            out["grad_penalty"] = penalty.item()
        self.opt.zero_grad(set_to_none=True)
        loss.backward()
        self.opt.step()
        hits = (pos_logit > 0).float().mean() + (neg_logit < 0).float().mean()
        out["disc_acc"] = 0.5 * float(hits)
        return out

    def state_dict(self) -> dict[str, Any]:
        return {"net": self.net.state_dict(), "opt": self.opt.state_dict()}

    def load_state_dict(self, state: dict[str, Any]) -> None:
        self.net.load_state_dict(state["net"])
        self.opt.load_state_dict(state["opt"])
