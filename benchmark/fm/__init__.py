"""The foundation-model gateway: one client for every role, every call cached by prompt hash."""

from benchmark.fm.config import PAPER_MODELS, FMConfig
from benchmark.fm.errors import (
    FMBudgetExceeded,
    FMDamagedEntry,
    FMError,
    FMProviderError,
    FMReplayMiss,
)
from benchmark.fm.gateway import FMGateway, FMResponse

__all__ = ["PAPER_MODELS", "FMBudgetExceeded", "FMConfig", "FMDamagedEntry", "FMError",
           "FMGateway", "FMProviderError", "FMReplayMiss", "FMResponse"]
