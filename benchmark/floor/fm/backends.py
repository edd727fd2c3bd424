"""Backends that answer a request: litellm for live models, the offline stand-ins otherwise."""

from __future__ import annotations

import json
import os
import time
from dataclasses import dataclass
from typing import Any

from benchmark.floor.fm.config import FMConfig
from benchmark.floor.fm.errors import FMProviderError
from benchmark.floor.fm.standins import answer, inject_failure

STANDIN_PREFIX = "surrogate/"
"""How a model string names an offline stand-in ("surrogate/coder", ...). The prefix is part
of every cache key, so it changes only with the stand-ins' redesign, which re-records the
committed cassettes; everywhere else the suite calls them stand-ins."""

PLACEHOLDER_API_KEY = "rsbench-local-no-key"
"""The key sent to the server at ``fm.api_base`` when the model's provider key variable
(OPENAI_API_KEY for ``openai/<model>``, ...) is unset. Local OpenAI-compatible servers (vLLM,
llama.cpp's server, Ollama's /v1) take any key, but litellm refuses to call one without a key.
Never sent without an api_base, so a hosted provider still says that its key is missing; a
server that answers 401 to it wants a real key, given in the provider's variable."""


@dataclass(frozen=True)
class Answer:
    """What a backend returned."""

    text: str
    model: str
    usage: dict[str, int]
    latency_s: float
    cost_usd: float | None
    finish_reason: str | None = None
    """Why the model stopped: "stop" (it finished), "length" (cut off at max_tokens), or
    what the provider said; None when it said nothing."""


def is_standin(model: str) -> bool:
    """Returns whether ``model`` names an offline stand-in."""
    return str(model).startswith(STANDIN_PREFIX)


def _litellm():
    # litellm takes seconds to import and fetches a price table unless told not to; import
    # it only for live calls, with the bundled table.
    os.environ.setdefault("LITELLM_LOCAL_MODEL_COST_MAP", "True")
    import litellm

    litellm.suppress_debug_info = True
    return litellm


def call_litellm(model: str, messages: list[dict], cfg: FMConfig, sleep=time.sleep) -> Answer:
    """Calls a live model through litellm with bounded retries on 429s and timeouts."""
    litellm = _litellm()
    provider = model.split("/", 1)[0]
    kwargs = _request_options(litellm, model, cfg)
    retryable = (litellm.RateLimitError, litellm.Timeout, litellm.APIConnectionError)
    for attempt in range(cfg.retries + 1):
        start = time.perf_counter()
        try:
            response = litellm.completion(model=model, messages=messages, **kwargs)
            latency = time.perf_counter() - start
            choice = response.choices[0]
            text = choice.message.content
            finish = getattr(choice, "finish_reason", None)
            if not isinstance(text, str):
                raise FMProviderError(provider, model, 200, "the answer has no text content")
            break
        except retryable as exc:
            if attempt == cfg.retries:
                raise _gave_up(provider, model, cfg, exc, attempt + 1,
                               isinstance(exc, litellm.Timeout)) from None
            sleep(cfg.backoff_s * 2**attempt)
        except FMProviderError:
            raise
        except Exception as exc:  # every other provider failure becomes one error type
            raise _failed(provider, model, cfg, exc, kwargs.get("api_key")) from None
    usage = getattr(response, "usage", None)
    tokens = {k: int(getattr(usage, k, 0) or 0)
              for k in ("prompt_tokens", "completion_tokens", "total_tokens")}
    try:
        cost = float(litellm.completion_cost(completion_response=response))
    except Exception:  # unknown price (local or self-hosted model): recorded as None
        cost = None
    return Answer(text, str(getattr(response, "model", model)), tokens, latency, cost,
                  str(finish) if finish is not None else None)


def _request_options(litellm: Any, model: str, cfg: FMConfig) -> dict[str, Any]:
    """Returns the keyword arguments of ``litellm.completion`` other than model and messages:
    sampling, timeout, retries left to ``call_litellm``, and with ``fm.api_base`` that base
    and, when the provider's key variable is unset, PLACEHOLDER_API_KEY."""
    kwargs: dict[str, Any] = {"temperature": cfg.temperature, "max_tokens": cfg.max_tokens,
                              "timeout": cfg.timeout_s, "num_retries": 0, "max_retries": 0}
    if cfg.api_base:
        kwargs["api_base"] = cfg.api_base
        # litellm's validate_environment names the key variables the provider reads
        # (OPENAI_API_KEY for openai/...); providers that need none (ollama/, hosted_vllm/)
        # miss none, so they get no key, as before.
        if litellm.validate_environment(model=model, api_base=cfg.api_base)["missing_keys"]:
            kwargs["api_key"] = PLACEHOLDER_API_KEY
    return kwargs


def _failed(provider: str, model: str, cfg: FMConfig, exc: Exception,
            api_key: str | None) -> FMProviderError:
    """Returns the error of a provider failure other than a rate limit or a timeout, saying
    what to check when it is a known misconfiguration (``api_key``: the key sent, if any)."""
    if _not_json(exc):
        where = cfg.api_base or f"{provider}'s default endpoint"
        return FMProviderError(
            provider, model, 200,
            f"the server at {where} answered 200 with a body that is not JSON, so it is not an "
            "OpenAI-compatible chat-completions endpoint; check api_base (it usually ends in "
            "/v1)")
    status = getattr(exc, "status_code", None)
    detail = str(exc).splitlines()[0][:300]
    if status == 401 and api_key == PLACEHOLDER_API_KEY:
        detail = (f"the server at {cfg.api_base} wants an API key, and none is set (it refused "
                  f"the placeholder {PLACEHOLDER_API_KEY!r}); set the provider's key variable, "
                  f"e.g. OPENAI_API_KEY for openai/... ({detail})")
    return FMProviderError(provider, model, status, detail)


def _gave_up(provider: str, model: str, cfg: FMConfig, exc: Exception, tries: int,
             timed_out: bool) -> FMProviderError:
    if timed_out:  # litellm reports a timeout as status 408, which no server sent
        return FMProviderError(
            provider, model, "timeout",
            f"gave up after {tries} tries: no answer within fm.timeout_s={cfg.timeout_s:g} s "
            f"each (fm.retries={cfg.retries}, backoff from fm.backoff_s={cfg.backoff_s:g} s)")
    return FMProviderError(provider, model, getattr(exc, "status_code", None),
                           f"gave up after {tries} tries: {exc}")


def _not_json(exc: BaseException) -> bool:
    """Whether a provider failure was a 2xx answer whose body is not chat-completion JSON.

    litellm reports both as status 500 (InternalServerError): a body that fails to parse
    leaves a JSONDecodeError in the exception chain; one that is not JSON at all (an HTML
    page) is reported as an "invalid response from LLM endpoint".
    """
    seen: set[int] = set()
    cause: BaseException | None = exc
    while cause is not None and id(cause) not in seen:
        if isinstance(cause, json.JSONDecodeError):
            return True
        seen.add(id(cause))
        cause = cause.__cause__ or cause.__context__
    return "invalid response from LLM endpoint" in str(exc)


def call_standin(model: str, role: str, messages: list[dict], context: Any, key: str = "",
                 error_rate: float = 0.0) -> Answer:
    """Answers with an offline stand-in (deterministic, no network); with ``error_rate``
    (``fm.standin_error_rate``), ``key`` decides whether a program answer gets a failure."""
    start = time.perf_counter()
    text = answer(model, role, messages, context)
    if error_rate:
        text = inject_failure(text, key, error_rate)
    words = sum(len(str(m.get("content", "")).split()) for m in messages)
    usage = {"prompt_tokens": words, "completion_tokens": len(text.split()),
             "total_tokens": words + len(text.split())}
    return Answer(text, model, usage, time.perf_counter() - start, 0.0, "stop")
