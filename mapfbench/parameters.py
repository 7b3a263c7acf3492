"""Domain checks of solver constructor parameters, one message format for every solver."""

from __future__ import annotations

import math
from collections.abc import Sequence
from numbers import Integral, Real

import numpy as np

from mapfbench.footprint import check_fits

__all__ = [
    "BYTES_PER_VIEW_CELL",
    "check_choice",
    "check_flag",
    "check_float",
    "check_int",
    "check_seed",
    "check_view",
]

BYTES_PER_VIEW_CELL = 8
"""A local view costs at least one ``int64`` window cell per cell of its square."""


def _fail(name: str, domain: str, meaning: str, value: object) -> ValueError:
    why = f" ({meaning})" if meaning else ""
    return ValueError(f"{name} must be {domain}{why}, got {value!r}")


def _num(x: float) -> str:
    return f"{x:g}"


def check_int(name: str, value: object, *, at_least: int, meaning: str = "") -> int:
    """``value`` as an ``int`` if it is an integer (not a bool) of at least ``at_least``.

    Raises
    ------
    ValueError
        One line naming the parameter, its domain and the value.

    Examples
    --------
    >>> check_int("window", 4, at_least=0)
    4
    >>> check_int("window", -1, at_least=0)
    Traceback (most recent call last):
    ...
    ValueError: window must be an integer of at least 0, got -1
    """
    ok = isinstance(value, Integral) and not isinstance(value, bool | np.bool_)
    if not ok or int(value) < at_least:  # type: ignore[call-overload]
        raise _fail(name, f"an integer of at least {at_least}", meaning, value)
    return int(value)  # type: ignore[call-overload]


def check_float(
    name: str,
    value: object,
    *,
    at_least: float | None = None,
    above: float | None = None,
    below: float | None = None,
    at_most: float | None = None,
    meaning: str = "",
) -> float:
    """``value`` as a ``float`` if it is a finite real number within the given bounds.

    At most one lower bound (``at_least`` or ``above``) and one upper bound (``below`` or
    ``at_most``). NaN and infinities are always refused; so are bools and strings.

    Raises
    ------
    ValueError
        One line naming the parameter, its domain and the value.

    Examples
    --------
    >>> check_float("w", 1.5, at_least=1.0)
    1.5
    >>> check_float("backoff", float("nan"), at_least=0.0, below=1.0, meaning="a probability")
    Traceback (most recent call last):
    ...
    ValueError: backoff must be a finite number in [0, 1) (a probability), got nan
    """
    lo, lo_open = (above, True) if above is not None else (at_least, False)
    hi, hi_open = (below, True) if below is not None else (at_most, False)
    if lo is not None and hi is not None:
        domain = f"in {'(' if lo_open else '['}{_num(lo)}, {_num(hi)}{')' if hi_open else ']'}"
    elif lo is not None:
        domain = f"{'greater than' if lo_open else 'at least'} {_num(lo)}"
    elif hi is not None:
        domain = f"{'less than' if hi_open else 'at most'} {_num(hi)}"
    else:
        domain = ""
    domain = f"a finite number {domain}".rstrip()
    if not isinstance(value, Real) or isinstance(value, bool | np.bool_):
        raise _fail(name, domain, meaning, value)
    x = float(value)
    inside = (
        math.isfinite(x)
        and (lo is None or (x > lo if lo_open else x >= lo))
        and (hi is None or (x < hi if hi_open else x <= hi))
    )
    if not inside:
        raise _fail(name, domain, meaning, value)
    return x


def check_choice(name: str, value: object, choices: Sequence[str], *, meaning: str = "") -> str:
    """``value`` if it is one of ``choices`` (exactly, case included).

    Raises
    ------
    ValueError
        One line naming the parameter, the supported names and the value.

    Examples
    --------
    >>> check_choice("heuristic", "fast", ("dg", "none"))
    Traceback (most recent call last):
    ...
    ValueError: heuristic must be one of 'dg', 'none', got 'fast'
    """
    if not isinstance(value, str) or value not in choices:
        names = ", ".join(repr(c) for c in choices)
        raise _fail(name, f"one of {names}", meaning, value)
    return value


def check_flag(name: str, value: object) -> bool:
    """``value`` as a ``bool``: a bool, or the integers 0 and 1.

    A string such as ``"false"`` is refused rather than read as true (specs are parsed into
    bools by the registry before they get here).

    Raises
    ------
    ValueError
        One line naming the parameter and the value.
    """
    if isinstance(value, bool | np.bool_):
        return bool(value)
    if isinstance(value, Integral) and int(value) in (0, 1):
        return bool(value)
    raise _fail(name, "true or false", "", value)


def check_seed(seed: object) -> int:
    """A solver ``seed`` parameter: a non-negative integer (numpy refuses negative seeds).

    Raises
    ------
    ValueError
        One line naming ``seed``, its domain and the value.
    """
    return check_int("seed", seed, at_least=0, meaning="numpy seeds are non-negative")


def check_view(name: str, value: object, side: int) -> None:
    """Refuse a view of ``side`` x ``side`` cells (set by ``name=value``) that cannot fit.

    Every step allocates at least one such window per agent, so a view larger than this
    machine's memory would fail in every run.

    Raises
    ------
    ValueError
        A :class:`mapfbench.footprint.FootprintError`, one line with the estimate.
    """
    check_fits(
        f"{name}={value!r} (a {side} x {side} view per agent)",
        side * side * BYTES_PER_VIEW_CELL,
    )
