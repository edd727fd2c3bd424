"""One forward pass of a VLA-sized transformer, timed at batch 1 on one CPU core.

A transformer with SmolVLA's published dimensions (random weights): the size of model a
vision-language-action policy runs per action chunk, the reference that
``paper/fig_latency.py`` draws beside the deployed policies ``rsbench latency`` times. It is
timed as they are: the process pinned to one CPU, torch held to one thread, batch 1.

Usage: python -m benchmark.studies.vla_latency [--calls 3] [--out results/latency/vla.json]
"""

from __future__ import annotations

import argparse
import json
import time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import numpy as np
import torch
from torch import nn

from benchmark.harness import provenance
from benchmark.harness.latency import pin_to_one_core, summarise

# SmolVLA (Shukor et al., "SmolVLA: A Vision-Language-Action Model for Affordable and
# Efficient Robotics", 2025, arXiv 2506.01844) as we read its published dimensions: the
# SmolVLM2-500M backbone, i.e. a SigLIP encoder (12 layers, width 768, 12 heads, MLP 3072)
# on 512x512 images in 16x16 patches, pixel-shuffled to 64 visual tokens; the first 16 of
# SmolLM2's 32 layers (width 960, 15 heads, MLP 2560) over the visual, language (up to 48)
# and state tokens; an action expert at 0.75 of the width (720) with 16 layers, attending
# to the cached prefix, that denoises a chunk of 50 actions in 10 flow-matching steps.
VLA_DIMS = {
    "image": 512, "patch": 16, "vision_layers": 12, "vision_width": 768, "vision_heads": 12,
    "vision_mlp": 3072, "visual_tokens": 64, "text_tokens": 48, "lm_layers": 16,
    "lm_width": 960, "lm_heads": 15, "lm_mlp": 2560, "expert_layers": 16,
    "expert_width": 720, "expert_heads": 12, "expert_mlp": 1920, "chunk": 50,
    "flow_steps": 10,
}
ACTION_DIM = 32
"""Width of an action token (the padded action vector the expert denoises)."""
DEFAULT_OUT = Path("results/latency/vla.json")


def _stack(layers: int, width: int, heads: int, mlp: int) -> nn.TransformerEncoder:
    """A pre-norm GELU transformer encoder of ``layers`` layers."""
    layer = nn.TransformerEncoderLayer(width, heads, mlp, dropout=0.0, batch_first=True,
                                       norm_first=True, activation="gelu")
    return nn.TransformerEncoder(layer, layers, enable_nested_tensor=False)


class _Expert(nn.Module):
    """Action tokens attend to themselves and to the cached prefix."""

    def __init__(self) -> None:
        super().__init__()
        d, w = VLA_DIMS, VLA_DIMS["expert_width"]
        self.attn = nn.ModuleList(nn.MultiheadAttention(w, d["expert_heads"], batch_first=True)
                                  for _ in range(d["expert_layers"]))
        self.mlp = nn.ModuleList(nn.Sequential(nn.LayerNorm(w), nn.Linear(w, d["expert_mlp"]),
                                               nn.GELU(), nn.Linear(d["expert_mlp"], w))
                                 for _ in range(d["expert_layers"]))
        self.norm = nn.ModuleList(nn.LayerNorm(w) for _ in range(d["expert_layers"]))

    def forward(self, x: torch.Tensor, prefix: torch.Tensor) -> torch.Tensor:
        """Returns the action tokens after every layer of self- and prefix attention."""
        for attn, mlp, norm in zip(self.attn, self.mlp, self.norm):
            h = norm(x)
            kv = torch.cat([prefix, h], 1)
            x = x + attn(h, kv, kv, need_weights=False)[0]
            x = x + mlp(x)
        return x


def vla_model() -> tuple[Callable[[torch.Tensor, torch.Tensor], torch.Tensor], int]:
    """A randomly initialised transformer of VLA_DIMS; returns (forward callable, params)."""
    d = VLA_DIMS
    torch.manual_seed(0)
    patches = (d["image"] // d["patch"]) ** 2
    model = nn.ModuleDict({
        "patchify": nn.Conv2d(3, d["vision_width"], d["patch"], d["patch"]),
        "vision": _stack(d["vision_layers"], d["vision_width"], d["vision_heads"],
                         d["vision_mlp"]),
        # pixel shuffle: 16 neighbouring patches become one token of 16x the width
        "connector": nn.Linear(d["vision_width"] * patches // d["visual_tokens"],
                               d["lm_width"]),
        "lm": _stack(d["lm_layers"], d["lm_width"], d["lm_heads"], d["lm_mlp"]),
        "to_expert": nn.Linear(d["lm_width"], d["expert_width"]),
        "expert": _Expert(),
        "action_in": nn.Linear(ACTION_DIM, d["expert_width"]),
        "action_out": nn.Linear(d["expert_width"], ACTION_DIM),
    }).eval()
    params = sum(p.numel() for p in model.parameters())

    @torch.inference_mode()
    def forward(image: torch.Tensor, text: torch.Tensor) -> torch.Tensor:
        m = model
        x = m["patchify"](image).flatten(2).transpose(1, 2)
        x = m["vision"](x)
        x = m["connector"](x.reshape(1, d["visual_tokens"], -1))
        prefix = m["to_expert"](m["lm"](torch.cat([x, text], 1)))
        actions = torch.zeros(1, d["chunk"], ACTION_DIM)
        for _ in range(d["flow_steps"]):
            velocity = m["action_out"](m["expert"](m["action_in"](actions), prefix))
            actions = actions + velocity / d["flow_steps"]
        return actions

    return forward, params


def measure_vla(calls: int = 3) -> dict[str, Any]:
    """Times forward passes (one action chunk each) of the VLA-sized model at batch 1."""
    d = VLA_DIMS
    forward, params = vla_model()
    image = torch.randn(1, 3, d["image"], d["image"])
    text = torch.randn(1, d["text_tokens"] + 1, d["lm_width"])  # language + state tokens
    forward(image, text)  # warm-up
    durations = []
    for _ in range(calls):
        start = time.perf_counter()
        forward(image, text)
        durations.append(time.perf_counter() - start)
    out: dict[str, Any] = dict(summarise(np.array(durations)))
    out.update({"parameters": params, "dims": d, "chunk_actions": d["chunk"],
                "machine": provenance.machine()})
    return out


def main(argv: list[str] | None = None) -> int:
    """Pins to one core, times the model, writes the record to ``--out`` and says so."""
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--calls", type=int, default=3,
                        help="timed forward passes (a few seconds each; default: 3)")
    parser.add_argument("--out", type=Path, default=DEFAULT_OUT,
                        help=f"where the timing is written (default: {DEFAULT_OUT})")
    args = parser.parse_args(argv)
    if args.calls < 1:
        parser.error(f"--calls must be >= 1, got {args.calls}")
    cpu = pin_to_one_core()
    print(f"pinned to CPU {cpu}; torch threads 1; batch 1")
    vla = measure_vla(args.calls)
    args.out.parent.mkdir(parents=True, exist_ok=True)
    args.out.write_text(json.dumps(vla, indent=1) + "\n")
    print(f"VLA-sized transformer ({vla['parameters'] / 1e6:.0f}M parameters, random "
          f"weights): median {vla['median_us'] / 1e6:.2f} s per forward "
          f"({vla['median_hz']:.2f} Hz; one forward = a chunk of {vla['chunk_actions']} "
          f"actions) -> {args.out}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
