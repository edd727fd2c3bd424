"""Reward-program sandbox (DESIGN.md section 4, "Reward programs").

Generated reward code never runs unchecked: ``compile_reward`` extracts it from the model's
answer, checks its AST against an allowlist, compiles it against numpy/math facades and
restricted builtins, probes it in a confined child process, and returns a guarded
``RewardProgram``; ``check_file`` serves ``rsbench reward check``. The sandbox never calls a
model: the bounded repair conversation is ``methods/core/reward_repair.py``.
"""

from benchmark.floor.reward_code.extract import CATEGORIES, RewardCodeError, extract_code
from benchmark.floor.reward_code.probe import Limits, ProbeReport
from benchmark.floor.reward_code.program import RewardProgram, check_file, compile_reward

__all__ = [
    "CATEGORIES",
    "Limits",
    "ProbeReport",
    "RewardCodeError",
    "RewardProgram",
    "check_file",
    "compile_reward",
    "extract_code",
]
