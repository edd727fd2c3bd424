"""Reward-program sandbox (DESIGN.md section 4, "Reward programs").

Generated reward code never runs unchecked: ``compile_reward`` extracts it from the model's
answer, checks its AST against an allowlist, compiles it against numpy/math facades and
restricted builtins, probes it in a confined child process, and returns a guarded
``RewardProgram``. ``synthesize`` adds the bounded repair loop; ``check_file`` serves
``rsbench reward check``.
"""

from benchmark.reward_code.extract import CATEGORIES, RewardCodeError, extract_code
from benchmark.reward_code.probe import Limits, ProbeReport
from benchmark.reward_code.program import RewardProgram, check_file, compile_reward
from benchmark.reward_code.repair import Attempt, SynthesisResult, synthesize

__all__ = [
    "CATEGORIES",
    "Attempt",
    "Limits",
    "ProbeReport",
    "RewardCodeError",
    "RewardProgram",
    "SynthesisResult",
    "check_file",
    "compile_reward",
    "extract_code",
    "synthesize",
]
