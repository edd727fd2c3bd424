"""First stage of the reward pipeline: take the code out of a model's answer.

This module also defines the failure type every stage raises (``RewardCodeError``) and its
categories, since extraction is where a program's life begins.

Extraction rule (what a coder model's answer usually looks like, and what we take):

1. Fenced blocks (```` ``` ```` or ``~~~``, closed or cut off at the end of the answer).
   Blocks tagged ``python``/``py``/``python3`` are the candidates; if there are none, the
   untagged blocks are; blocks in any other language (``json``, ``bash``) are never code.
2. Among the candidates, the **last block that defines the required function** is taken
   (models often show a draft and then "the improved version"), preceded by every earlier
   candidate block that holds only imports, assignments and definitions of *other* functions
   (helpers the model split out; earlier drafts of the function are not helpers). Later
   blocks are dropped: they are usage examples or tests.
   When no block defines the function, all candidates are joined in order, so the signature
   check can say what is missing.
3. No fences: the answer is bare code, possibly wrapped in prose. It is taken from the
   first line that looks like code (``import``, ``from``, ``def``, ``#``, ``@``, ``name =``)
   and trailing lines are dropped until it parses (a closing sentence after the code).
4. Nothing found: ``RewardCodeError("extract", ...)``.

An unclosed block is kept on purpose, now that each answer says why the model stopped: an
answer cut off at the length limit never gets here (methods/core/reward_repair.py refuses it
as ``cut_off`` before extraction), so an unclosed block is one from an answer that finished,
whose model left the closing fence out, and its code is checked like any other. Entries
recorded before finish reasons were kept count as finished; for them the parse and the probe
are the guard.
"""

from __future__ import annotations

import ast
import re
import textwrap

CATEGORIES: tuple[str, ...] = (
    "extract",  # no code in the answer
    "syntax",  # the code does not parse
    "forbidden",  # the static checks refused it (imports, names, attributes, constructs)
    "signature",  # the required function is missing or takes the wrong arguments
    "runtime",  # it raised (or crashed the probe process)
    "non_finite",  # NaN/inf, or a magnitude above the bound ("too large")
    "shape",  # the output is not a float array of shape (N,)
    "timeout",  # the probe did not finish within its wall-clock limit
    "memory",  # it ran out of its memory budget
    "too_slow",  # a realistic batch takes longer than the time budget
    "nondeterministic",  # two calls differ, or a row's reward depends on the other rows
    "cut_off",  # the model stopped at its length limit: never compiled, even if what came
    # before the cut parses (methods/core/reward_repair.py); no checker of a file raises it
)
"""Failure categories; ``RewardCodeError.category`` is always one of these."""


class RewardCodeError(Exception):
    """A reward program that cannot be used, with a message written for the model that wrote it.

    Attributes:
        category: one of ``CATEGORIES``.
        message: what was wrong and where (line numbers refer to the extracted code).
        code: the extracted code, when extraction got that far (the repair prompt shows it).
    """

    def __init__(self, category: str, message: str, *, code: str | None = None) -> None:
        if category not in CATEGORIES:
            raise ValueError(f"unknown reward error category {category!r}; known: {CATEGORIES}")
        super().__init__(f"[{category}] {message}")
        self.category = category
        self.message = message
        self.code = code


PYTHON_TAGS = frozenset({"python", "py", "python3", "py3"})

# A fence opens a line, may carry a language tag, and runs to a matching closing fence or to
# the end of the answer (models get cut off mid-block).
_FENCE = re.compile(
    r"^[ \t]*(?P<fence>```|~~~)[ \t]*(?P<tag>[\w+#.-]*)[^\n]*\n(?P<body>.*?)"
    r"(?:^[ \t]*(?P=fence)[ \t]*$|\Z)",
    re.DOTALL | re.MULTILINE,
)
_CODE_START = re.compile(r"^(import\s|from\s+\w|def\s|#|@|[A-Za-z_]\w*\s*(:[^=]+)?=[^=])")
_MAX_TRIMS = 50  # trailing prose lines we are willing to try dropping from bare code


def fenced_blocks(text: str) -> list[tuple[str, str]]:
    """Returns ``(tag, body)`` of every fenced block in order; tags are lower-cased."""
    return [
        (m.group("tag").lower(), textwrap.dedent(m.group("body")))
        for m in _FENCE.finditer(text)
    ]


def _defines(body: str, function: str) -> bool:
    # A regex, not ast: the block that defines the function may not parse, and then we still
    # want to take it so the syntax error is reported on it.
    return re.search(rf"^[ \t]*def\s+{re.escape(function)}\s*\(", body, re.MULTILINE) is not None


def _is_helper_block(body: str) -> bool:
    try:
        tree = ast.parse(body)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return False
    allowed = (ast.Import, ast.ImportFrom, ast.FunctionDef, ast.Assign, ast.AnnAssign)
    return all(
        isinstance(stmt, allowed)
        or (isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant))
        for stmt in tree.body
    )


def _from_blocks(blocks: list[str], function: str) -> str:
    chosen = max((i for i, body in enumerate(blocks) if _defines(body, function)), default=None)
    if chosen is None:
        return "\n\n".join(blocks)
    helpers = [
        body for body in blocks[:chosen]
        if _is_helper_block(body) and not _defines(body, function)  # drafts are not helpers
    ]
    return "\n\n".join([*helpers, blocks[chosen]])


def _parses(code: str) -> bool:
    try:
        ast.parse(code)
    except (SyntaxError, ValueError, RecursionError, MemoryError):
        return False
    return True


def _bare_code(text: str) -> str:
    lines = text.splitlines()
    start = next((i for i, line in enumerate(lines) if _CODE_START.match(line)), None)
    if start is None:
        return ""
    body = lines[start:]
    for trim in range(min(_MAX_TRIMS, len(body) - 1) + 1):
        candidate = "\n".join(body[: len(body) - trim])
        if _parses(candidate):
            return candidate
    return "\n".join(body)  # nothing parses: keep it all so the syntax error names a line


def extract_code(text: str, function: str) -> str:
    """Returns the reward code in a model's answer (the rule is in the module docstring).

    Args:
        text: the model's whole answer.
        function: the name of the function the program must define (``compute_reward``).

    Raises:
        RewardCodeError: category ``extract`` when the answer holds no code.
    """
    blocks = fenced_blocks(text)
    if blocks:
        python = [body for tag, body in blocks if tag in PYTHON_TAGS]
        untagged = [body for tag, body in blocks if not tag]
        candidates = python or untagged
        if not candidates:
            tags = ", ".join(sorted({tag for tag, _ in blocks}))
            raise RewardCodeError(
                "extract",
                f"the answer has code blocks only in other languages ({tags}); put the reward "
                f"function `{function}` in a ```python block.",
            )
        code = _from_blocks(candidates, function)
    else:
        code = _bare_code(text)
    if not code.strip():
        raise RewardCodeError(
            "extract",
            f"the answer contains no code; reply with a ```python block that defines "
            f"`{function}`.",
        )
    return code.strip("\n") + "\n"
