"""The one client every foundation-model call goes through (DESIGN.md section 4).

``complete(role, messages, images=(), context=None)`` keys the request, answers from the
local store or a cassette when it can, and otherwise calls the role's model (litellm, or an
offline stand-in) and stores the answer. Modes: ``auto`` (hit, else call and store),
``replay`` (a miss is an error naming the nearest recorded request and what differs),
``record`` (always call, overwrite), ``off`` (no cache at all).
"""

from __future__ import annotations

import json
import warnings
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from benchmark.floor.fm.backends import Answer, call_litellm, call_standin, is_standin
from benchmark.floor.fm.config import FMConfig
from benchmark.floor.fm.diff import describe_nearest
from benchmark.floor.fm.errors import FMBudgetExceeded, FMDamagedEntry, FMReplayMiss
from benchmark.floor.fm.request import (
    Image,
    attach_images,
    cache_key,
    image_key,
    key_request,
    to_png,
)
from benchmark.floor.fm.stages import answers_code
from benchmark.floor.fm.standins import standin_version
from benchmark.floor.fm.store import (
    CassetteLayer,
    Store,
    check_entry,
    make_entry,
    open_store,
    parse_line,
)


@dataclass(frozen=True)
class FMResponse:
    """One answer: text, provider model id, usage, the original call's latency, whether it
    came from the cache (its key identifies it in cassettes and events), and why the model
    stopped (entries recorded before finish reasons were kept have None)."""

    text: str
    model: str
    usage: dict[str, int]
    latency_s: float
    cached: bool
    key: str
    cost_usd: float | None = None
    finish_reason: str | None = None

    @property
    def cut_off(self) -> bool:
        """True when the model stopped at the length limit: the answer is incomplete and is
        never used as a complete one (a program, a diagnosis, an action, a plan)."""
        return self.finish_reason == "length"


def _response_dict(answer: Answer) -> dict[str, Any]:
    response = {"text": answer.text, "model": answer.model, "usage": answer.usage,
                "latency_s": answer.latency_s, "cost_usd": answer.cost_usd}
    if answer.finish_reason is not None:
        response["finish_reason"] = answer.finish_reason
    return response


_WARNED_UNREADABLE: set[str] = set()
"""Cassette lines (file:line) this process has already warned about."""


def unreadable_note(lines: Sequence[str], then: str = "", show: int = 5) -> str:
    """Says which cassette lines could not be read and may have held the answer missed."""
    named = ", ".join(lines[:show]) + (f" and {len(lines) - show} more" if len(lines) > show
                                       else "")
    verb, held = ("is", "it") if len(lines) == 1 else ("are", "one of them")
    return (f"{named} {verb} not JSON and could not be read; {held} may have held this "
            f"answer{then} (rsbench cache verify lists every damaged line)")


class FMGateway:
    """The foundation-model client of one process (or one run).

    Args:
        cfg: models, sampling, retries and budget.
        mode: ``auto``, ``replay``, ``record`` or ``off``.
        store: the writable store, or the folder or redis:// URL of one (default:
            ``RSBENCH_FM_CACHE`` or ``.rsbench/fm-cache``).
        cassettes: read-only layers (default: ``results/cassettes``).
        on_call: called with a dict for every completed call (the runner logs it as an event).
    """

    def __init__(self, cfg: FMConfig | None = None, mode: str = "auto",
                 store: Store | Path | str | None = None,
                 cassettes: CassetteLayer | Path | str | None = None,
                 on_call: Callable[[dict[str, Any]], None] | None = None) -> None:
        self.cfg = cfg or FMConfig()
        self.mode = mode
        self._store_arg = store
        self._store: Store | None = None
        self.cassettes = cassettes if isinstance(cassettes, CassetteLayer) else CassetteLayer(
            cassettes)
        self.on_call = on_call
        self.live_calls = 0
        self.live_tokens = 0

    @property
    def store(self) -> Store:
        """The writable store (diskcache folder or Redis), opened on first use."""
        if self._store is None:
            self._store = open_store(self._store_arg)
        return self._store

    def complete(self, role: str, messages: Sequence[dict[str, Any]],
                 images: Sequence[Image] = (), context: Any = None,
                 sample: int = 0, meta: dict[str, Any] | None = None) -> FMResponse:
        """Answers one request for ``role`` (coder, critic, policy, planner).

        Args:
            role: which model answers.
            messages: OpenAI-shaped chat messages.
            images: frames (PNG bytes, uint8 arrays or ``Frame``s keyed by what rendered them)
                attached to the last user message.
            context: privileged data only offline stand-ins read (hashed into the key).
            sample: index of the sample, for several answers to one prompt.
            meta: labels stored with the entry (task, stage) for filtering exports.
        """
        model = self.cfg.model_for(role)
        pngs = [to_png(i) for i in images]
        image_keys = [image_key(i, png) for i, png in zip(images, pngs)]
        params: dict[str, Any] = {"temperature": self.cfg.temperature,
                                  "max_tokens": self.cfg.max_tokens}
        if is_standin(model) and isinstance(context, dict) and "task" in context:
            params["standin_version"] = standin_version(context["task"])
            if self.cfg.standin_error_rate and answers_code(context.get("stage")):
                params["standin_error_rate"] = self.cfg.standin_error_rate
        request = key_request(model, messages, params, sample, context, image_keys)
        key = cache_key(request)
        if self.mode == "off":
            full = attach_images(messages, pngs)
            answer = self._call(model, role, full, context, key, params)
            return self._respond(role, key, answer, False, image_keys, meta)
        if self.mode in ("auto", "replay"):
            hit = self._lookup(key)
            if hit is not None:
                self.store.incr("hits")
                return self._respond(role, key, hit, True, image_keys, meta)
            self.store.incr("misses")
            if self.mode == "replay":
                unreadable = self.cassettes.unreadable()
                note = f"\nnote: {unreadable_note(unreadable)}" if unreadable else ""
                raise FMReplayMiss(describe_nearest(request, self._all_requests()) + note)
            self._warn_unreadable(model)
        with self.store.single_flight(key):
            # Another worker may have answered this key while we waited for the lock.
            hit = self._lookup(key) if self.mode == "auto" else None
            if hit is not None:
                return self._respond(role, key, hit, True, image_keys, meta)
            answer = self._call(model, role, attach_images(messages, pngs), context, key, params)
            response = _response_dict(answer)
            self.store.put(make_entry(key, request, response, {"role": role, **(meta or {})}))
        return self._respond(role, key, response, False, image_keys, meta)

    def _lookup(self, key: str) -> dict[str, Any] | None:
        """Returns the stored response of ``key`` (local store, then cassettes), or None."""
        raw = self.store.get_raw(key)
        sources = [(raw, f"local store {self.store.path}")] if raw is not None else []
        # Every cassette copy of the key, first first: a damaged copy falls back to the next.
        sources += self.cassettes.get_all(key)
        for text, where in sources:
            try:
                return check_entry(parse_line(text, where), where)["response"]
            except FMDamagedEntry as exc:
                self.store.incr("damaged")
                if self.mode == "replay":
                    raise
                warnings.warn(str(exc), stacklevel=3)
        return None

    def _warn_unreadable(self, model: str) -> None:
        """Warns, once per process and line, of cassette lines that are not JSON: one of them
        may have held the answer that auto mode is about to ask a model for."""
        lines = [w for w in self.cassettes.unreadable() if w not in _WARNED_UNREADABLE]
        if lines:
            _WARNED_UNREADABLE.update(lines)
            warnings.warn(unreadable_note(lines, f", so '{model}' is asked"), stacklevel=3)

    def _all_requests(self) -> list[dict[str, Any]]:
        requests = []
        texts = [t for k in self.store.iter_keys() if (t := self.store.get_raw(k)) is not None]
        texts += [line for _, line, _ in self.cassettes.items()]
        for text in texts:
            try:
                requests.append(json.loads(text)["request"])
            except (TypeError, KeyError, json.JSONDecodeError):
                continue
        return requests

    def _call(self, model: str, role: str, messages: list[dict], context: Any, key: str,
              params: dict[str, Any]) -> Answer:
        if is_standin(model):  # the keyed params say whether to write failures in
            return call_standin(model, role, messages, context, key,
                                params.get("standin_error_rate", 0.0))
        cfg = self.cfg
        if self.live_calls >= cfg.max_calls or self.live_tokens >= cfg.max_tokens_total:
            raise FMBudgetExceeded(
                f"FM budget spent: {self.live_calls} live calls (max_calls={cfg.max_calls}), "
                f"{self.live_tokens} tokens (max_tokens_total={cfg.max_tokens_total}); the run "
                "stops here. Raise the budget with --set fm.max_calls=... if this is intended.")
        answer = call_litellm(model, messages, cfg)
        self.live_calls += 1
        self.live_tokens += answer.usage.get("total_tokens", 0)
        return answer

    def _respond(self, role: str, key: str, response: dict[str, Any] | Answer,
                 cached: bool, image_keys: Sequence[dict[str, str]] = (),
                 meta: dict[str, Any] | None = None) -> FMResponse:
        if isinstance(response, Answer):
            response = _response_dict(response)
        out = FMResponse(response["text"], response["model"], dict(response["usage"]),
                         float(response["latency_s"]), cached, key, response.get("cost_usd"),
                         response.get("finish_reason"))
        if self.on_call:
            event = {"role": role, "model": out.model, "key": key, "cached": cached,
                     "latency_s": out.latency_s, "tokens": out.usage.get("total_tokens", 0),
                     "cost_usd": out.cost_usd}
            if meta and meta.get("stage"):  # the prompt stage, for the run's report
                event["stage"] = meta["stage"]
            if image_keys:  # what the frames were keyed by (a replay names one that differs)
                event["images"] = [next(iter(k.values()))[:16] for k in image_keys]
            if out.cut_off:  # only then, so the events of complete answers keep their bytes
                event["cut_off"] = True
            self.on_call(event)
        return out

    def state_dict(self) -> dict[str, int]:
        """Returns the budget counters (saved in checkpoints so a resume keeps its budget)."""
        return {"live_calls": self.live_calls, "live_tokens": self.live_tokens}

    def load_state_dict(self, state: dict[str, int]) -> None:
        self.live_calls = int(state.get("live_calls", 0))
        self.live_tokens = int(state.get("live_tokens", 0))
