"""The foundation-model gateway: one client for every role, every call cached by prompt hash."""

from benchmark.fm.config import PAPER_MODELS, FMConfig
from benchmark.fm.errors import (
    FMBudgetExceeded,
    FMCutOff,
    FMDamagedEntry,
    FMError,
    FMProviderError,
    FMReplayMiss,
    FMStoreError,
)
from benchmark.fm.gateway import FMGateway, FMResponse

__all__ = ["PAPER_MODELS", "FMBudgetExceeded", "FMConfig", "FMCutOff", "FMDamagedEntry",
           "FMError", "FMGateway", "FMProviderError", "FMReplayMiss", "FMResponse",
           "FMStoreError"]
