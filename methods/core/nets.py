"""Networks: MLPs, a tanh-squashed Gaussian actor, and twin Q critics fused into one pass.

Besides the modules, this file holds their passes written out by hand (``traced`` and
``backward``): the SAC update (methods/core/sac.py) runs its forward and backward passes
through these instead of autograd, which drops autograd's bookkeeping and the per-module
calls (1.2x faster at quick's 2x128 units and batch 256 on one CPU core, no faster at the
paper's sizes, where the matrix products are the cost: ``python -m
benchmark.studies.sac_update``). The modules keep the parameters, so checkpoints and the
deployed forms read them as before.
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
    """A sampled action with what its backward pass needs."""

    action: torch.Tensor
    """tanh(mean + std * noise), (B, A)."""
    log_prob: torch.Tensor
    """Its log-density, (B,)."""
    std: torch.Tensor
    noise: torch.Tensor
    in_clamp: torch.Tensor
    """Where the raw log-std lay inside [LOG_STD_MIN, LOG_STD_MAX] (else its gradient is 0)."""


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
    in_clamp = (raw_log_std >= LOG_STD_MIN) & (raw_log_std <= LOG_STD_MAX)
    return SquashedSample(action, log_prob, std, noise, in_clamp)


def squash_backward(s: SquashedSample, d_action: torch.Tensor,
                    d_log_prob: torch.Tensor) -> torch.Tensor:
    """Returns the gradient on [mean, raw log-std] (B, 2A) of a loss whose gradients on the
    sample's action (B, A) and log-probability (B,) are given.

    With pre = mean + std * noise and a = tanh(pre): da/dpre = 1 - a^2, and the log-density's
    tanh correction -log(1 - a^2) has d/dpre = 2a, so dlogp/dpre = 2a; dlogp/dlog_std = -1
    directly, and dpre/dlog_std = std * noise.
    """
    a, c = s.action, d_log_prob.unsqueeze(-1)
    d_pre = d_action * (1 - a * a) + c * (2 * a)
    d_log_std = (d_pre * s.std * s.noise - c) * s.in_clamp
    return torch.cat([d_pre, d_log_std], -1)


class Dense(NamedTuple):
    """One affine layer's parameters: nn.Linear's (weight (out, in)) or EnsembleLinear's
    (weight (n, in, out), bias (n, 1, out))."""

    weight: torch.Tensor
    bias: torch.Tensor
    ensemble: bool


class Trace(NamedTuple):
    """A forward pass kept for its backward pass."""

    out: torch.Tensor
    inputs: list[torch.Tensor]
    """The input of every affine layer (after the previous layer's activation)."""


def dense_layers(net: nn.Module) -> list[Dense]:
    """Returns the affine layers of an ``mlp`` or a ``TwinQ``, in order, holding the parameter
    tensors themselves (an optimiser's in-place step shows in them)."""
    return [Dense(m.weight, m.bias, isinstance(m, EnsembleLinear)) for m in net.modules()
            if isinstance(m, (nn.Linear, EnsembleLinear))]


def _affine(layer: Dense, h: torch.Tensor) -> torch.Tensor:
    if layer.ensemble:
        return torch.baddbmm(layer.bias, h, layer.weight)
    return torch.addmm(layer.bias, h, layer.weight.t())


_FORWARD = {"relu": torch.relu, "tanh": torch.tanh, "elu": nn.functional.elu}


def _activation_backward(activation: str, out: torch.Tensor, d_out: torch.Tensor) -> torch.Tensor:
    """The gradient before an activation from its output and the gradient after it. These
    are the kernels autograd itself calls: on this CPU build an elementwise op with a
    boolean mask (masked_fill, where) costs 30x as much as these."""
    if activation == "relu":  # d_out where out > 0, else 0
        return torch.ops.aten.threshold_backward(d_out, out, 0.0)
    if activation == "tanh":  # d_out * (1 - out^2)
        return torch.ops.aten.tanh_backward(d_out, out)
    # elu (alpha 1): d_out where out > 0, else d_out * (out + 1) = d_out * e^z
    return torch.ops.aten.elu_backward(d_out, 1.0, 1.0, 1.0, True, out)


def traced(layers: list[Dense], activation: str, x: torch.Tensor) -> Trace:
    """The forward pass of ``layers`` (an activation after each but the last), kept."""
    inputs, h = [x], x
    for layer in layers[:-1]:
        h = _FORWARD[activation](_affine(layer, h))
        inputs.append(h)
    return Trace(_affine(layers[-1], h), inputs)


def backward(layers: list[Dense], activation: str, trace: Trace, d_out: torch.Tensor,
             weights: bool = True,
             input_grad: bool = False) -> tuple[list[torch.Tensor], torch.Tensor | None]:
    """Returns the gradients of a loss on the layers' parameters (weight, bias, per layer, in
    ``parameters()`` order; empty when ``weights`` is False) and on the input (when
    ``input_grad``), from the gradient ``d_out`` on the trace's output."""
    grads: list[torch.Tensor] = []
    d_z, d_input = d_out, None
    for i in range(len(layers) - 1, -1, -1):
        layer, h = layers[i], trace.inputs[i]
        if weights:
            if layer.ensemble:
                grads[:0] = [torch.bmm(h.transpose(1, 2), d_z), d_z.sum(1, keepdim=True)]
            else:
                grads[:0] = [d_z.t().mm(h), d_z.sum(0)]
        if i == 0 and not input_grad:
            break
        w = layer.weight.transpose(1, 2) if layer.ensemble else layer.weight
        d_h = torch.matmul(d_z, w)
        if i == 0:
            d_input = d_h
        else:
            d_z = _activation_backward(activation, h, d_h)
    return grads, d_input
