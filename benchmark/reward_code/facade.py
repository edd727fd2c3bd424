"""What reward programs can reach: a numpy facade, a math facade and restricted builtins.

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
import math
import types
from collections.abc import Mapping
from typing import Any

import numpy as np

NUMPY_NAMES: tuple[str, ...] = tuple(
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
    """.split()
)
"""Members of ``np`` (besides ``linalg``): numerical functions, constants and scalar types."""

LINALG_NAMES: tuple[str, ...] = ("norm",)
"""Members of ``np.linalg``: only the norm; reward programs need distances, not solvers."""

MATH_NAMES: tuple[str, ...] = tuple(
    """
    acos acosh asin asinh atan atan2 atanh ceil copysign cos cosh degrees dist e erf erfc exp
    expm1 fabs floor fmod fsum hypot inf isclose isfinite isinf isnan log log10 log1p log2
    nan pi pow prod radians remainder sin sinh sqrt tan tanh tau trunc
    """.split()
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
) -> Facade:
    """Stands in for ``__import__``: resolves ``numpy``, ``numpy.linalg`` and ``math`` only.

    The interpreter passes (name, globals, locals, fromlist, level) positionally. The static
    checks already refuse every other import; this refusal is the fallback.
    ``import numpy.linalg`` (no ``fromlist``) binds the top package, as CPython does.
    """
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
