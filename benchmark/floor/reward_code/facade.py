"""What reward programs can reach (numpy/math facades, restricted builtins) and how they run.

The second half of this module holds the calling conventions shared by the probe child and
the in-process guard: loading a program, calling it batched or row by row (and finding out
which of the two a program needs), and describing its exceptions for the model.

Generated code never sees the real ``numpy`` or ``math`` modules. It sees frozen facade
objects that hold only numerical functions and constants, so nothing that touches files,
the process or the interpreter (``save``, ``load``, ``fromfile``, ``memmap``, ``ctypeslib``,
``lib``, ``testing``, ``f2py``, ``seterr``, ...) can be named. Deliberate exclusions:

- ``random``: randomness would make rewards (and so relabelled replay) irreproducible.
- ``empty`` / ``empty_like``: uninitialised memory makes the output depend on the heap.
- ``vectorize``, ``frompyfunc``, ``apply_along_axis``, ``piecewise``: they only call Python
  callables per element; the harness vectorises per-sample programs itself, faster and with
  clearer errors.
- ``ndarray``, ``dtype``: classes whose constructors take raw buffers; not needed for rewards.

The facade's members are the real numpy functions (so arrays stay real ``ndarray``s and fast);
what stops a program from walking from them back to the real module (``__globals__``,
``__self__``, ``_implementation``) is the static check in ``checks.py``, which refuses every
attribute that is not on its allowlist. The facades are a second, independent wall: even an
attribute the allowlist let through could only reach the members listed here.
"""

from __future__ import annotations

import builtins
import importlib
import math
import traceback
import types
from collections.abc import Callable, Mapping, Sequence
from typing import Any

import numpy as np

# np.median imports numpy.ma on first use; the probe child cannot open files, so the lazy import
# must already have happened in the parent (a scan of every facade function found no other).
import numpy.ma  # noqa: F401

from benchmark.floor.reward_code.extract import RewardCodeError
from benchmark.floor.reward_code.signature import RewardSignature


def _words(text: str) -> tuple[str, ...]:
    """Returns the whitespace-separated words of ``text`` (long name lists read as prose)."""
    return tuple(text.split())


NUMPY_NAMES: tuple[str, ...] = _words(
    """
    array asarray zeros ones full zeros_like ones_like full_like arange linspace eye identity
    stack concatenate hstack vstack column_stack expand_dims squeeze reshape ravel broadcast_to
    broadcast_arrays tile repeat atleast_1d atleast_2d transpose swapaxes moveaxis flip take
    take_along_axis sort argsort diff where clip abs absolute fabs sqrt cbrt square exp exp2
    expm1 log log1p log2 log10 tanh sinh cosh sin cos tan arcsin arccos arctan arctan2 arcsinh
    arccosh arctanh hypot deg2rad rad2deg degrees radians minimum maximum fmin fmax sign floor
    ceil round rint trunc power mod fmod remainder isfinite isnan isinf nan_to_num isclose
    allclose array_equal logical_and logical_or logical_not logical_xor greater greater_equal
    less less_equal equal not_equal add subtract multiply divide true_divide floor_divide
    negative reciprocal heaviside sum mean median average min max amin amax prod std var any
    all argmin argmax cumsum cumprod count_nonzero ptp percentile quantile nansum nanmean
    nanmin nanmax dot vdot matmul einsum inner outer cross interp shape ndim size
    pi e inf nan newaxis float32 float64 int32 int64 bool_
    """
)
"""Members of ``np`` (besides ``linalg``): numerical functions, constants and scalar types."""

LINALG_NAMES: tuple[str, ...] = ("norm",)
"""Members of ``np.linalg``: only the norm; reward programs need distances, not solvers."""

MATH_NAMES: tuple[str, ...] = _words(
    """
    acos acosh asin asinh atan atan2 atanh ceil copysign cos cosh degrees dist e erf erfc exp
    expm1 fabs floor fmod fsum hypot inf isclose isfinite isinf isnan log log10 log1p log2
    nan pi pow prod radians remainder sin sinh sqrt tan tanh tau trunc
    """
)
"""Members of ``math``: pure float functions. ``factorial``/``comb``/``perm``/``isqrt`` work on
unbounded integers (a CPU bomb in one call) and are left out."""


class Facade:
    """A read-only namespace standing in for a module inside reward programs."""

    __slots__ = ("_label", "_members")

    def __init__(self, label: str, members: Mapping[str, Any]) -> None:
        # object.__setattr__ because our own __setattr__ refuses every assignment.
        object.__setattr__(self, "_label", label)
        object.__setattr__(self, "_members", types.MappingProxyType(dict(members)))

    def __getattr__(self, name: str) -> Any:
        members = object.__getattribute__(self, "_members")
        if name in members:
            return members[name]
        label = object.__getattribute__(self, "_label")
        raise AttributeError(
            f"{label}.{name} is not available to reward programs; "
            f"available: {', '.join(sorted(members))}"
        )

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError("the facades of reward programs are read-only")

    def __delattr__(self, name: str) -> None:
        raise AttributeError("the facades of reward programs are read-only")

    def __dir__(self) -> list[str]:
        return sorted(object.__getattribute__(self, "_members"))

    def __repr__(self) -> str:
        return f"<{object.__getattribute__(self, '_label')} (reward-program facade)>"

    def names(self) -> frozenset[str]:
        """Returns the member names (for the static attribute allowlist)."""
        return frozenset(object.__getattribute__(self, "_members"))


def _members(module: Any, names: tuple[str, ...]) -> dict[str, Any]:
    return {name: getattr(module, name) for name in names}


LINALG = Facade("np.linalg", _members(np.linalg, LINALG_NAMES))
NUMPY = Facade("np", {**_members(np, NUMPY_NAMES), "linalg": LINALG})
MATH = Facade("math", _members(math, MATH_NAMES))

MODULES: dict[str, Facade] = {"numpy": NUMPY, "numpy.linalg": LINALG, "math": MATH}
"""What each importable module name resolves to inside a reward program."""


def safe_import(
    name: str,
    _globals: Mapping[str, Any] | None = None,
    _locals: Mapping[str, Any] | None = None,
    fromlist: tuple[str, ...] | None = (),
    level: int = 0,
) -> Any:
    """Stands in for ``__import__``: resolves ``numpy``, ``numpy.linalg`` and ``math`` only.

    The interpreter passes (name, globals, locals, fromlist, level) positionally. The static
    checks already refuse every other import; this refusal is the fallback.
    ``import numpy.linalg`` (no ``fromlist``) binds the top package, as CPython does.

    numpy's C code imports its own helpers lazily (``ndarray.sum`` fetches
    ``numpy._core._methods``) through ``PyImport_Import``, which calls the ``__import__`` of
    the *calling Python frame's* builtins, i.e. this function when a program calls the
    method. ``PyImport_Import`` passes a fromlist *list* and then reads the module from
    ``sys.modules`` (CPython Python/import.c); import statements always pass a tuple or None.
    Those calls, for numpy's own modules, go to the real import.
    """
    if level == 0 and isinstance(fromlist, list) and name.startswith("numpy."):
        return importlib.import_module(name)
    if level != 0 or name not in MODULES:
        raise ImportError(f"reward programs can import only numpy and math, not {name!r}")
    if not fromlist and "." in name:
        return MODULES[name.split(".")[0]]
    return MODULES[name]


def _quiet_print(*args: Any, **kwargs: Any) -> None:
    """``print`` inside reward programs: accepted and discarded (programs have no output)."""


SAFE_BUILTIN_NAMES: tuple[str, ...] = (
    "abs", "all", "any", "bool", "dict", "divmod", "enumerate", "filter", "float", "int",
    "isinstance", "len", "list", "map", "max", "min", "pow", "range", "reversed", "round",
    "slice", "sorted", "sum", "tuple", "zip",
)  # fmt: skip
"""Builtins a reward program may call. ``set``/``frozenset`` are left out because iteration
order over strings changes with hash randomisation; ``str``, ``repr``, ``format`` because
rewards are numbers; ``iter``/``next`` because programs are plain straight-line functions."""


def safe_builtins() -> dict[str, Any]:
    """Returns a fresh builtins dict for one reward program (so none can alter another's)."""
    table: dict[str, Any] = {name: getattr(builtins, name) for name in SAFE_BUILTIN_NAMES}
    table["print"] = _quiet_print
    table["__import__"] = safe_import  # what the import statement calls (Python reference 7.11)
    return table


def program_globals() -> dict[str, Any]:
    """Returns the globals a reward program runs in: ``np``/``numpy``/``math`` are pre-bound,
    so a program that forgot its imports still runs."""
    return {
        "__builtins__": safe_builtins(),
        "__name__": "reward_program",
        "np": NUMPY,
        "numpy": NUMPY,
        "math": MATH,
    }


# ------------------------------------------------ loading and calling programs

FILENAME = "<reward>"
"""File name reward code is compiled under; traceback frames with it are the program's."""

_MAX_EXCEPTION_TEXT = 300  # characters of an exception message quoted back to the model


def compile_program(tree: Any, code: str) -> types.CodeType:
    """Compiles a checked AST under ``FILENAME`` (raises ``syntax`` if the compiler refuses)."""
    try:
        return compile(tree, FILENAME, "exec", dont_inherit=True)
    except (SyntaxError, ValueError, RecursionError, MemoryError) as exc:
        raise RewardCodeError("syntax", f"the code cannot be compiled: {exc}", code=code) from None


def load_function(code_obj: types.CodeType, signature: RewardSignature) -> Callable[..., Any]:
    """Runs the program's module body in fresh sandbox globals and returns its function.

    Exceptions from the module body propagate (callers classify them).
    """
    namespace = program_globals()
    exec(code_obj, namespace)  # the code passed checks.check_program; globals are sandboxed
    fn = namespace.get(signature.function)
    if not isinstance(fn, types.FunctionType):
        raise RewardCodeError(
            "signature", f"after running, `{signature.function}` is not a function ({fn!r:.60})"
        )
    return fn


def describe_exception(exc: BaseException, code: str) -> str:
    """Formats an exception for the model: type, message, and the program line it came from.

    Line numbers come from the traceback frames compiled under ``FILENAME`` (the innermost
    one); no source files are read, so this also works in the confined child.
    """
    lineno = None
    for frame, line in traceback.walk_tb(exc.__traceback__):
        if frame.f_code.co_filename == FILENAME:
            lineno = line
    lines = code.splitlines()
    if lineno and 0 < lineno <= len(lines):
        where = f"line {lineno} (`{lines[lineno - 1].strip()}`)"
    else:
        where = "at the program's top level or inside a library call"
    text = str(exc)
    if len(text) > _MAX_EXCEPTION_TEXT:
        text = text[:_MAX_EXCEPTION_TEXT] + "..."
    return f"{where}: {type(exc).__name__}: {text}"


def as_rewards(value: Any, shape: tuple[int, ...], what: str) -> np.ndarray:
    """Converts a program's output to a fresh float64 array of ``shape`` (else ``shape``)."""
    if value is None or isinstance(value, str | bytes) or np.iscomplexobj(value):
        raise RewardCodeError("shape", f"{what} returned {type(value).__name__}; it must return "
                                       "float rewards")
    # The shape is checked before anything is copied, so an enormous output costs nothing.
    found = np.shape(value)
    if found != shape and not (shape == () and found == (1,)):
        wanted = "shape (N,)" if shape else "one float"
        raise RewardCodeError("shape", f"{what} returned shape {found}; it must return {wanted}")
    try:
        return np.array(value, dtype=np.float64).reshape(shape)  # a copy: the guard edits it
    except (TypeError, ValueError) as exc:
        raise RewardCodeError("shape", f"{what} returned {type(value).__name__}, which is not "
                                       f"a float array ({exc})") from None


def call_per_row(fn: Callable[..., Any], arrays: Sequence[np.ndarray], api: Any) -> np.ndarray:
    """Calls a per-sample program on each row and stacks the scalar rewards into shape (N,)."""
    n = len(arrays[0])
    out = np.empty(n, dtype=np.float64)
    for i in range(n):
        out[i] = as_rewards(fn(*(a[i] for a in arrays), api), (), f"on sample {i} the program")
    return out


def evaluate(
    fn: Callable[..., Any], arrays: Sequence[np.ndarray], api: Any, batched: bool
) -> np.ndarray:
    """Returns the rewards of one batch, shape (N,), calling the program as ``batched`` says.

    Inputs are copied first, so a program that edits its arguments in place cannot touch the
    caller's arrays (in training: the replay buffer). Program exceptions propagate.
    """
    copies = [np.array(a, copy=True) for a in arrays]
    n = len(copies[0])
    if not batched:
        return call_per_row(fn, copies, api)
    return as_rewards(fn(*copies, api), (n,), f"called on a batch of N={n} the program")


def program_failure(exc: BaseException, code: str, context: str) -> RewardCodeError:
    """Classifies an exception the program raised: ``memory`` or ``runtime``, with its line."""
    category = "memory" if isinstance(exc, MemoryError) else "runtime"
    hint = " (the memory budget is exceeded)" if category == "memory" else ""
    return RewardCodeError(category, f"{context}, {describe_exception(exc, code)}{hint}", code=code)


def detect_mode(
    fn: Callable[..., Any], arrays: list[np.ndarray], api: Any, code: str
) -> tuple[bool, np.ndarray]:
    """Returns ``(batched, rewards)``: calls the program on the batch and, when that raises or
    gives no shape-(N,) output, on one sample and then row by row (a per-sample program).

    Raises:
        RewardCodeError: both ways fail; the message describes both.
    """
    n = len(arrays[0])
    batch_error: BaseException | None = None
    try:
        return True, evaluate(fn, arrays, api, batched=True)
    except RewardCodeError as exc:
        batch_problem = exc.message
    except Exception as exc:
        if isinstance(exc, MemoryError):
            raise program_failure(exc, code, f"called on a batch of N={n}") from None
        batch_error = exc
        batch_problem = f"called on a batch of N={n}, {describe_exception(exc, code)}"
    try:
        as_rewards(fn(*(np.array(a[0]) for a in arrays), api), (), "on one sample it")
    except RewardCodeError as exc:
        # The batch error is the more useful one when the batch call raised.
        category = "runtime" if batch_error is not None else exc.category
        raise RewardCodeError(
            category,
            f"{batch_problem}; {exc.message}. Rewards must have shape (N,) for inputs with N rows "
            "(or be one float when the program handles one sample).",
            code=code,
        ) from None
    except Exception as exc:
        failure = program_failure(exc, code, f"{batch_problem}; called on one sample")
        if batch_error is None and failure.category == "runtime":
            # The batch call returned, with the wrong shape: that is the program's answer,
            # and the per-sample call failing only confirms it is not a per-sample program.
            failure = RewardCodeError("shape", failure.message, code=code)
        raise failure from None
    try:
        return False, evaluate(fn, arrays, api, batched=False)
    except RewardCodeError:
        raise
    except Exception as exc:
        raise program_failure(exc, code, "called one sample at a time") from None
