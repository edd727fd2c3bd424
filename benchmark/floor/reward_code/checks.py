"""Static checks on a reward program's AST: an allowlist of constructs, names and attributes.

These checks are the sandbox's main wall: accepted programs later run inside the training
process (``program.py``), where only the facades and restricted builtins stand behind them.
Every rule is an allowlist or a rule about a whole class of names, not a list of known
exploits:

- **Constructs**: only the node types in ``_ALLOWED_NODES`` (plain functions, loops, ifs,
  comprehensions, arithmetic). Refused, each with its reason: classes (metaclass and
  ``__init_subclass__`` hooks), ``async``/``await``, ``yield`` (generator frames expose
  ``gi_frame``; programs stay plain functions), ``with`` (context managers exist only for
  resources), ``try``/``raise`` (a reward that fails must fail loudly so the repair loop sees
  it; ``try`` would also hand out traceback objects), ``global``/``nonlocal`` (state across
  calls breaks determinism), ``match`` (class patterns read attributes by keyword, outside
  the attribute rule), decorators, sets (their order over strings is not reproducible).
- **Names**: none containing ``__``; none of ``FORBIDDEN_NAMES`` (introspection, I/O, code
  execution, and the names of system modules).
- **Attributes**: never stored or deleted; never ``_private``; and read only if the name is
  on the allowlist: the numpy/math facades' members, ``SAFE_ARRAY_ATTRIBUTES``,
  ``CONTAINER_METHODS`` and the public data and function attributes of the task's reward API.
  The allowlist is flat (the checker does not know types), so every name on it must be
  harmless on *any* object a program can hold; ``NEVER_ATTRIBUTES`` wins over the API.
- **Imports**: ``numpy`` (any alias), ``numpy.linalg`` and ``math``; ``from`` imports only of
  facade members; no ``*``, no relative imports.
- **String constants** may not contain ``__``: no reward needs one, and it closes every
  route that turns text into an attribute name.
"""

from __future__ import annotations

import ast
import inspect
import types
from typing import Any

import numpy as np

from benchmark.floor.reward_code.extract import RewardCodeError
from benchmark.floor.reward_code.facade import LINALG, MATH, NUMPY
from benchmark.floor.reward_code.signature import RewardSignature


def _words(text: str) -> frozenset[str]:
    """Returns the whitespace-separated words of ``text`` (long name lists read as prose)."""
    return frozenset(text.split())


FORBIDDEN_NAMES: frozenset[str] = _words(
    """
    exec eval compile open getattr setattr delattr hasattr globals locals vars input breakpoint
    help dir type object super memoryview classmethod staticmethod property id hash iter next
    exit quit copyright credits license reload bytearray bytes str repr format ascii chr ord
    callable issubclass set frozenset BaseException Exception
    os sys subprocess socket ctypes importlib builtins shutil pathlib signal threading
    multiprocessing pickle marshal resource gc inspect weakref posix pty mmap tempfile fcntl
    """
)
"""Names a program may not use at all: no builtin reaches them (the restricted builtins lack
them), but refusing them up front gives the model a clear message instead of a NameError."""

SAFE_ARRAY_ATTRIBUTES: frozenset[str] = _words(
    """
    shape ndim size T dtype real imag itemsize nbytes sum mean max min clip reshape astype
    copy any all argmax argmin argsort sort dot flatten ravel squeeze std var prod cumsum
    cumprod round transpose swapaxes nonzero repeat take trace diagonal conj item tolist
    """
)
"""ndarray (and numpy scalar) attributes and methods that only compute. Left out on purpose:
``tofile``, ``dump``, ``dumps`` (write files/pickles), ``ctypes``, ``data``, ``base``, ``view``,
``flags``, ``setflags``, ``resize``, ``tobytes`` (raw memory and buffers)."""

CONTAINER_METHODS: frozenset[str] = _words(
    "append extend insert pop index count keys values items get update"
)
"""list/dict methods (no ``remove``/``clear``, which are also names of file operations)."""

NEVER_ATTRIBUTES: frozenset[str] = _words(
    """
    tofile dump dumps tobytes tostring ctypes data base view flags setflags resize getfield
    setfield byteswap newbyteorder format format_map mro gi_frame gi_code gi_yieldfrom cr_frame
    cr_await ag_frame f_back f_globals f_locals f_builtins f_code tb_frame tb_next func_globals
    func_code im_func im_self with_traceback load loads save savez savetxt loadtxt fromfile
    frombuffer memmap system popen spawn fork remove unlink rmdir rename write read encode
    decode lib testing random ctypeslib f2py distutils ma char rec
    """
)
"""Attribute names refused even when a task's reward API happens to expose one."""

_IMPORTABLE = {"numpy": NUMPY, "numpy.linalg": LINALG, "math": MATH}

_ALLOWED_NODES: tuple[type[ast.AST], ...] = (
    ast.Module, ast.FunctionDef, ast.arguments, ast.arg, ast.Return, ast.Assign,
    ast.AugAssign, ast.AnnAssign, ast.For, ast.While, ast.If, ast.Expr, ast.Pass, ast.Break,
    ast.Continue, ast.Assert, ast.Delete, ast.Import, ast.ImportFrom, ast.alias, ast.BoolOp,
    ast.BinOp, ast.UnaryOp, ast.Lambda, ast.IfExp, ast.Dict, ast.ListComp, ast.DictComp,
    ast.GeneratorExp, ast.comprehension, ast.Compare, ast.Call, ast.keyword,
    ast.FormattedValue, ast.JoinedStr, ast.Constant, ast.Attribute, ast.Subscript,
    ast.Starred, ast.Name, ast.List, ast.Tuple, ast.Slice, ast.NamedExpr, ast.expr_context,
    ast.boolop, ast.operator, ast.unaryop, ast.cmpop,
)  # fmt: skip

_REFUSED_CONSTRUCTS: dict[str, str] = {
    "ClassDef": "class definitions are not allowed; write plain functions",
    "AsyncFunctionDef": "async functions are not allowed",
    "AsyncFor": "async loops are not allowed",
    "AsyncWith": "async with is not allowed",
    "Await": "await is not allowed",
    "With": "`with` is not allowed (reward programs open no resources)",
    "Try": "try/except is not allowed: let errors surface so they can be fixed",
    "TryStar": "try/except* is not allowed",
    "Raise": "raise is not allowed; return rewards (use assert for sanity checks)",
    "Global": "`global` is not allowed: a reward must not keep state between calls",
    "Nonlocal": "`nonlocal` is not allowed: a reward must not keep state between calls",
    "Yield": "`yield` is not allowed: the reward must be a plain function that returns",
    "YieldFrom": "`yield from` is not allowed: the reward must be a plain function",
    "Match": "`match` is not allowed; use if/elif",
    "Set": "sets are not allowed (their order is not reproducible); use a list or tuple",
    "SetComp": "set comprehensions are not allowed; use a list comprehension",
}
# Nodes that only occur inside a refused construct (with, try, match): not reported again.
_PARTS_OF_REFUSED = frozenset(
    {"withitem", "ExceptHandler", "match_case", "MatchValue", "MatchSingleton",
     "MatchSequence", "MatchMapping", "MatchClass", "MatchStar", "MatchAs", "MatchOr"}
)
_MAX_VIOLATIONS = 6  # enough for the model to fix several at once, short enough to read


def parse_program(code: str, max_chars: int = 20_000) -> ast.Module:
    """Parses reward code.

    Raises:
        RewardCodeError: ``forbidden`` when the code is longer than ``max_chars``;
            ``syntax`` when it does not parse (with line and column).
    """
    if len(code) > max_chars:
        raise RewardCodeError(
            "forbidden",
            f"the program is {len(code)} characters long; the limit is {max_chars}.",
            code=code,
        )
    try:
        return ast.parse(code, filename="<reward>")
    except SyntaxError as exc:
        where = f"line {exc.lineno}, column {exc.offset}" if exc.lineno else "unknown line"
        text = f": `{exc.text.strip()}`" if exc.text and exc.text.strip() else ""
        raise RewardCodeError("syntax", f"{where}: {exc.msg}{text}", code=code) from None
    except (ValueError, RecursionError, MemoryError) as exc:
        # ValueError: null bytes; RecursionError/MemoryError: absurdly deep nesting.
        raise RewardCodeError(
            "syntax", f"the code cannot be parsed ({type(exc).__name__}: {exc})", code=code
        ) from None


def api_attribute_names(api: Any) -> frozenset[str]:
    """Returns the public attributes of a reward API object that programs may read.

    Only data (numbers, strings, tuples, lists, dicts, arrays) and functions count. Modules,
    classes and other objects are left out, and so are names on ``NEVER_ATTRIBUTES``: the
    attribute allowlist is flat, so a name taken from the API is allowed on every object, and
    no module or class (whose members include file and system functions) may become
    reachable through it.
    """
    plain = (int, float, bool, str, tuple, list, dict, np.ndarray, np.generic)
    names = set()
    for name in dir(api):
        if name.startswith("_") or name in NEVER_ATTRIBUTES or name in FORBIDDEN_NAMES:
            continue
        # getattr runs the API's own (trusted) properties, so a property counts by its value.
        value = getattr(api, name)
        callable_ok = inspect.isfunction(value) or inspect.ismethod(value) or isinstance(
            value, types.BuiltinFunctionType | np.ufunc
        )
        if isinstance(value, plain) or callable_ok:
            names.add(name)
    return frozenset(names)


def attribute_allowlist(api: Any) -> frozenset[str]:
    """Returns every attribute name a program for a task with reward API ``api`` may read."""
    facades = NUMPY.names() | LINALG.names() | MATH.names()
    return facades | SAFE_ARRAY_ATTRIBUTES | CONTAINER_METHODS | api_attribute_names(api)


class _Checker:
    """Walks one tree and collects violations as (line, text)."""

    def __init__(self, allowed_attributes: frozenset[str], api_names: frozenset[str]) -> None:
        self.allowed = allowed_attributes
        self.api_hint = ", ".join(sorted(api_names)) or "nothing"
        self.violations: list[tuple[int, str]] = []
        # Aliases bound by imports, only to word messages ("np.save is not available").
        self.aliases: dict[str, str] = {"np": "numpy", "numpy": "numpy", "math": "math"}

    def refuse(self, node: ast.AST, text: str) -> None:
        self.violations.append((getattr(node, "lineno", 0), text))

    def check_identifier(self, node: ast.AST, name: str | None, what: str) -> None:
        if name is None:
            return
        if "__" in name:
            self.refuse(node, f"{what} `{name}`: names with double underscores are not allowed")
        elif name in FORBIDDEN_NAMES:
            self.refuse(node, f"{what} `{name}` is not available to reward programs")

    def visit(self, node: ast.AST) -> None:
        kind = type(node).__name__
        if kind in _PARTS_OF_REFUSED:
            return  # its construct is refused already; one message per construct
        if not isinstance(node, _ALLOWED_NODES):
            self.refuse(node, _REFUSED_CONSTRUCTS.get(kind, f"`{kind}` is not allowed"))
            return
        handler = getattr(self, f"visit_{kind}", None)
        if handler is not None:
            handler(node)

    def visit_Name(self, node: ast.Name) -> None:
        self.check_identifier(node, node.id, "name")

    def visit_arg(self, node: ast.arg) -> None:
        self.check_identifier(node, node.arg, "argument")

    def visit_keyword(self, node: ast.keyword) -> None:
        self.check_identifier(node, node.arg, "keyword")

    def visit_FunctionDef(self, node: ast.FunctionDef) -> None:
        self.check_identifier(node, node.name, "function")
        if node.decorator_list:
            self.refuse(node, "decorators are not allowed")

    def visit_comprehension(self, node: ast.comprehension) -> None:
        if node.is_async:
            self.refuse(node.target, "async comprehensions are not allowed")

    def visit_Constant(self, node: ast.Constant) -> None:
        value = node.value
        if (isinstance(value, str) and "__" in value) or (
            isinstance(value, bytes) and b"__" in value
        ):
            self.refuse(node, "string constants may not contain double underscores")

    def visit_Attribute(self, node: ast.Attribute) -> None:
        attr = node.attr
        owner = node.value.id if isinstance(node.value, ast.Name) else None
        label = f"{owner}.{attr}" if owner else f".{attr}"
        if not isinstance(node.ctx, ast.Load):
            self.refuse(node, f"assigning to or deleting attributes (`{label}`) is not allowed")
        elif "__" in attr or attr.startswith("_"):
            self.refuse(node, f"`{label}`: private and double-underscore attributes are not "
                              "allowed")
        elif owner in self.aliases:
            if attr not in _IMPORTABLE[self.aliases[owner]].names():
                self.refuse(node, f"`{label}` is not available to reward programs (only "
                                  "numerical functions are; no file, system or random access)")
        elif attr in NEVER_ATTRIBUTES or attr in FORBIDDEN_NAMES or attr not in self.allowed:
            self.refuse(node, f"attribute `{label}` is not allowed (reward programs may use "
                              "numpy functions, array attributes such as .shape/.sum/.clip, "
                              f"and the reward API's attributes: {self.api_hint})")

    def visit_Import(self, node: ast.Import) -> None:
        for alias in node.names:
            self.check_identifier(node, alias.asname, "import alias")
            if alias.name not in _IMPORTABLE:
                self.refuse(node, f"import of `{alias.name}` is not allowed (only numpy and "
                                  "math may be imported)")
                continue
            bound = alias.asname or alias.name.split(".")[0]
            self.aliases[bound] = alias.name if alias.asname else alias.name.split(".")[0]

    def visit_ImportFrom(self, node: ast.ImportFrom) -> None:
        module = node.module or ""
        if node.level or module not in _IMPORTABLE:
            self.refuse(node, f"import from `{'.' * node.level}{module}` is not allowed (only "
                              "numpy and math may be imported)")
            return
        members = _IMPORTABLE[module].names()
        for alias in node.names:
            self.check_identifier(node, alias.asname, "import alias")
            if alias.name == "*":
                self.refuse(node, f"`from {module} import *` is not allowed; name what you use")
            elif alias.name not in members:
                self.refuse(node, f"`from {module} import {alias.name}`: `{alias.name}` is not "
                                  "available to reward programs")
            elif alias.name == "linalg":
                self.aliases[alias.asname or alias.name] = "numpy.linalg"


def check_program(tree: ast.Module, code: str, api: Any) -> None:
    """Applies the static rules (module docstring) to a parsed program.

    Args:
        tree: the parsed program.
        code: its source (quoted in messages).
        api: the task's reward API object (its attributes join the allowlist).

    Raises:
        RewardCodeError: ``forbidden``, listing each refused line and why.
    """
    checker = _Checker(attribute_allowlist(api), api_attribute_names(api))
    # ast.walk is breadth-first and iterative, so deep trees cannot overflow our stack. Nodes
    # under a refused construct are still visited: the message should list everything.
    for node in ast.walk(tree):
        checker.visit(node)
    if checker.violations:
        found = sorted(set(checker.violations))
        lines = code.splitlines()
        parts = []
        for lineno, text in found[:_MAX_VIOLATIONS]:
            source = lines[lineno - 1].strip() if 0 < lineno <= len(lines) else ""
            parts.append(f"line {lineno}: {text}" + (f"  [`{source}`]" if source else ""))
        more = len(found) - _MAX_VIOLATIONS
        tail = f"\n(and {more} more)" if more > 0 else ""
        raise RewardCodeError("forbidden", "refused:\n" + "\n".join(parts) + tail, code=code)


def check_signature(tree: ast.Module, signature: RewardSignature, code: str) -> None:
    """Checks that the program defines the required function with a compatible argument list.

    Argument names need not match: the harness calls the function positionally. Extra
    arguments are fine when they have defaults.

    Raises:
        RewardCodeError: ``signature``.
    """
    wanted = f"`{signature.function}({', '.join(signature.args)})`"
    defs = [s for s in tree.body if isinstance(s, ast.FunctionDef)]
    found = [d for d in defs if d.name == signature.function]
    if not found:
        names = ", ".join(f"`{d.name}`" for d in defs) or "none"
        raise RewardCodeError(
            "signature",
            f"the program must define a top-level function {wanted}; top-level functions "
            f"found: {names}.",
            code=code,
        )
    args = found[-1].args  # the last definition is the one Python keeps
    positional = [*args.posonlyargs, *args.args]
    required = len(positional) - len(args.defaults)
    need = len(signature.args)
    takes_enough = len(positional) >= need or args.vararg is not None
    required_kwonly = [a.arg for a, d in zip(args.kwonlyargs, args.kw_defaults) if d is None]
    if required > need or not takes_enough or required_kwonly:
        given = ", ".join(a.arg for a in positional) or "no arguments"
        raise RewardCodeError(
            "signature",
            f"line {found[-1].lineno}: {signature.function} must take {need} positional "
            f"arguments {wanted} (the last is the reward API object); yours takes ({given})"
            + (f" and requires keyword-only {required_kwonly}" if required_kwonly else "")
            + ".",
            code=code,
        )
