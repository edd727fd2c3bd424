"""Networks: MLPs, a tanh-squashed Gaussian actor, and twin Q critics fused into one pass.

The SAC update (methods/core/sac.py) takes its gradients from autograd through these
modules; the deployed forms (methods/core/deploy.py) read their parameters.
"""

from __future__ import annotations

import math
from typing import NamedTuple

import torch
from torch import nn

ACTIVATIONS = {"relu": nn.ReLU, "tanh": nn.Tanh, "elu": nn.ELU}
LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


def mlp(in_dim: int, out_dim: int, hidden: int, layers: int, activation: str) -> nn.Sequential:
    """Returns ``layers`` hidden layers of ``hidden`` units with ``activation``, then a linear."""
    act = ACTIVATIONS[activation]
    mods: list[nn.Module] = []
    dim = in_dim
    for _ in range(layers):
        mods += [nn.Linear(dim, hidden), act()]
        dim = hidden
    mods.append(nn.Linear(dim, out_dim))
    return nn.Sequential(*mods)


class EnsembleLinear(nn.Module):
    """``n`` independent linear layers evaluated in one batched matmul.

    Fusing the twin critics this way halves the number of kernel launches per update, which
    dominates the cost of small networks on a CPU.
    """

    def __init__(self, n: int, in_dim: int, out_dim: int) -> None:
        super().__init__()
        self.weight = nn.Parameter(torch.empty(n, in_dim, out_dim))
        self.bias = nn.Parameter(torch.empty(n, 1, out_dim))
        bound = 1.0 / math.sqrt(in_dim)  # nn.Linear's default init, per member
        nn.init.uniform_(self.weight, -bound, bound)
        nn.init.uniform_(self.bias, -bound, bound)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Maps (n, B, in) -> (n, B, out)."""
        return torch.baddbmm(self.bias, x, self.weight)


class TwinQ(nn.Module):
    """Two Q networks Q(s, a) sharing nothing but the batched evaluation."""

    def __init__(self, in_dim: int, hidden: int, layers: int, activation: str) -> None:
        super().__init__()
        act = ACTIVATIONS[activation]
        mods: list[nn.Module] = []
        dim = in_dim
        for _ in range(layers):
            mods += [EnsembleLinear(2, dim, hidden), act()]
            dim = hidden
        mods.append(EnsembleLinear(2, dim, 1))
        self.net = nn.Sequential(*mods)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        """Returns both critics' values, shape (2, B), for inputs (B, in) = [state, action]."""
        return self.net(x.unsqueeze(0).expand(2, -1, -1)).squeeze(-1)


class SquashedGaussianActor(nn.Module):
    """pi(a|s): a Gaussian squashed by tanh into [-1, 1] (Haarnoja et al. 2018, appendix C)."""

    def __init__(self, in_dim: int, act_dim: int, hidden: int, layers: int,
                 activation: str) -> None:
        super().__init__()
        self.body = mlp(in_dim, 2 * act_dim, hidden, layers, activation)
        self.act_dim = act_dim

    def forward(self, x: torch.Tensor, deterministic: bool = False,
                with_log_prob: bool = True) -> tuple[torch.Tensor, torch.Tensor | None]:
        """Returns (action in [-1, 1], log-probability or None)."""
        mean, log_std = self.body(x).split(self.act_dim, dim=-1)
        if deterministic:
            return torch.tanh(mean), None
        if not with_log_prob:  # acting: the action alone (the log-density doubles its cost)
            _, _, _, pre = _reparameterised(mean, log_std)
            return torch.tanh(pre), None
        sample = squash(mean, log_std)
        return sample.action, sample.log_prob


class SquashedSample(NamedTuple):
    """A sampled action, its log-density and how it was drawn."""

    action: torch.Tensor
    """tanh(mean + std * noise), (B, A)."""
    log_prob: torch.Tensor
    """Its log-density, (B,)."""
    std: torch.Tensor
    noise: torch.Tensor


def _reparameterised(mean: torch.Tensor, raw_log_std: torch.Tensor
                     ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor, torch.Tensor]:
    """Returns (clamped log-std, std, noise, pre = mean + std * noise), noise ~ N(0, 1)."""
    log_std = raw_log_std.clamp(LOG_STD_MIN, LOG_STD_MAX)
    std = log_std.exp()
    noise = torch.randn_like(mean)
    return log_std, std, noise, mean + std * noise


def squash(mean: torch.Tensor, raw_log_std: torch.Tensor) -> SquashedSample:
    """Samples tanh(N(mean, exp(log_std))) by reparameterisation, with its log-probability:
    log N(pre) - log|d tanh/d pre|, the latter in the numerically stable softplus form
    (Haarnoja et al. 2018, appendix C)."""
    log_std, std, noise, pre = _reparameterised(mean, raw_log_std)
    action = torch.tanh(pre)
    log_prob = (-0.5 * noise.pow(2) - log_std - 0.5 * math.log(2 * math.pi)).sum(-1)
    log_prob = log_prob - (2 * (math.log(2) - pre - nn.functional.softplus(-2 * pre))).sum(-1)
    return SquashedSample(action, log_prob, std, noise)
