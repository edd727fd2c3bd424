"""FM configuration: the model of each role, sampling, retries and the per-run budget."""

from __future__ import annotations

import dataclasses
import os
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Annotated, Any

from benchmark.floor.errors import ConfigError
from benchmark.floor.fm.request import ROLES
from benchmark.floor.ranges import Range, check_ranges

MODES = ("auto", "replay", "record", "off")

# The paper's live models (VGRS, IROS 2026), used with --paper-models.
PAPER_MODELS = {
    "coder": "groq/llama-3.3-70b-versatile",
    "critic": "groq/meta-llama/llama-4-scout-17b-16e-instruct",
}


@dataclass(frozen=True)
class FMConfig:
    """Foundation-model settings of a run (profile section ``[fm]``)."""

    coder_model: str = "surrogate/coder"
    """Model that writes reward programs (litellm model string or an offline stand-in)."""
    critic_model: str = "surrogate/critic"
    """VLM that diagnoses failed episodes from their frames."""
    policy_model: str = "surrogate/policy"
    """Model queried at every step by code-as-policies."""
    planner_model: str = "surrogate/planner"
    """VLM that proposes waypoints (direct VLM planner)."""
    temperature: Annotated[float, Range(ge=0)] = 0.0
    """Sampling temperature sent to live models (part of the cache key)."""
    max_tokens: Annotated[int, Range(ge=1)] = 1024
    """Answer length limit sent to live models (part of the cache key)."""
    api_base: str = ""
    """Base URL of an OpenAI-compatible server; empty: litellm's provider default/env vars."""
    timeout_s: Annotated[float, Range(gt=0)] = 60.0
    """Timeout of one live request."""
    retries: Annotated[int, Range(ge=0)] = 3
    """Retries after a rate limit (429) or a timeout, with exponential backoff."""
    backoff_s: Annotated[float, Range(ge=0)] = 1.0
    """First backoff delay; doubled after each retry."""
    max_calls: Annotated[int, Range(ge=0)] = 500
    """Live (uncached, non-stand-in) calls a run may make before it stops."""
    max_tokens_total: Annotated[int, Range(ge=0)] = 2_000_000
    """Tokens (prompt + completion) of live calls a run may spend before it stops."""
    standin_latency_s: Annotated[float, Range(ge=0)] = 1.0
    """Seconds an offline stand-in's call in the control loop is taken to last in
    latency-aware evaluation (``run.latency_aware``); its recorded latency is a Python
    function's. Default: the VGRS paper (IROS 2026) reports code-as-policies with a 70B model
    at about 1 Hz, i.e. about 1 s a call. A live model's own recorded latency is used instead."""

    standin_error_rate: Annotated[float, Range(ge=0, le=1)] = 0.0
    """Fraction of the coder stand-in's program answers (version 1, refinements, repairs)
    into which it writes one failure of the kinds the VGRS paper reports for generated reward
    code: a syntax error, an API name that does not exist, a wrong output shape, or an
    unstable coefficient. Which answers, and which kind, follow from the request's cache key,
    so replay is exact. 0: none. Results made with it are labelled."""

    def __post_init__(self) -> None:
        for role in ROLES:
            if not getattr(self, f"{role}_model"):
                raise ValueError(f"{role}_model must not be empty")
        check_ranges(self)

    def model_for(self, role: str) -> str:
        """Returns the model string of ``role``."""
        if role not in ROLES:
            raise ConfigError(f"unknown FM role '{role}'; roles: {', '.join(ROLES)}")
        return getattr(self, f"{role}_model")

    def identity(self, roles: tuple[str, ...]) -> dict[str, Any]:
        """Returns what changes the answers of ``roles`` (hashed into a run id)."""
        if not roles:
            return {}
        out: dict[str, Any] = {"models": {r: self.model_for(r) for r in roles},
                               "temperature": self.temperature, "max_tokens": self.max_tokens}
        # Each stand-in setting counts only for the roles it acts on.
        default = FMConfig.__dataclass_fields__["standin_latency_s"].default
        if self.standin_latency_s != default and {"policy", "planner"} & set(roles):
            out["standin_latency_s"] = self.standin_latency_s
        if self.standin_error_rate and {"coder", "critic"} & set(roles):  # critic: vlm_only
            out["standin_error_rate"] = self.standin_error_rate
        return out


def with_model_overrides(cfg: FMConfig, cli: Mapping[str, str | None]) -> FMConfig:
    """Applies ``RSBENCH_<ROLE>_MODEL`` and then command-line models (which win)."""
    changes: dict[str, Any] = {}
    for role in ROLES:
        env = os.environ.get(f"RSBENCH_{role.upper()}_MODEL")
        if env:
            changes[f"{role}_model"] = env
        chosen = cli.get(role)
        if chosen:
            changes[f"{role}_model"] = chosen
    return dataclasses.replace(cfg, **changes)


def fm_mode(cli: str | None = None) -> str:
    """Returns the cache mode: ``--fm-mode``, else ``RSBENCH_FM_MODE``, else ``auto``."""
    mode = cli or os.environ.get("RSBENCH_FM_MODE") or "auto"
    if mode not in MODES:
        raise ConfigError(f"unknown FM mode '{mode}'; modes: {', '.join(MODES)}")
    return mode
