"""Errors of the foundation-model gateway."""

from __future__ import annotations

from benchmark.floor.errors import RsbenchError


class FMError(RsbenchError):
    """Any gateway error."""


class FMProviderError(FMError):
    """A live provider failed; names the provider, model and HTTP status."""

    def __init__(self, provider: str, model: str, status: int | str | None, message: str):
        self.provider, self.model, self.status = provider, model, status
        super().__init__(f"provider '{provider}', model '{model}', status {status}: {message}")


class FMReplayMiss(FMError):
    """Replay mode met a request that was never recorded."""


class FMBudgetExceeded(FMError):
    """The run's budget of live calls or tokens is spent."""


class FMDamagedEntry(FMError):
    """A cache entry whose checksum or key does not match its content."""


class FMStoreError(FMError):
    """The local store cannot be used: its SQLite file is damaged or cannot be opened."""


class FMCutOff(FMError):
    """An answer the model stopped at the length limit, where a complete one is needed."""
