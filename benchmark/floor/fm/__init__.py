"""The foundation-model gateway: one client for every role, every call cached by prompt hash."""

from benchmark.floor.fm.config import PAPER_MODELS, FMConfig
from benchmark.floor.fm.errors import (
    FMBudgetExceeded,
    FMCutOff,
    FMDamagedEntry,
    FMError,
    FMProviderError,
    FMReplayMiss,
    FMStoreError,
)
from benchmark.floor.fm.gateway import FMGateway, FMResponse

__all__ = ["PAPER_MODELS", "FMBudgetExceeded", "FMConfig", "FMCutOff", "FMDamagedEntry",
           "FMError", "FMGateway", "FMProviderError", "FMReplayMiss", "FMResponse",
           "FMStoreError"]
