"""The compiled search core ``baselines._core``: whether it is used, the switch to Python.

The planners' hot loops have two implementations that give identical results: the Python
one in their modules (the reference) and a C++ port in ``baselines._core``, built by
``pip install`` when a C++ compiler is present. The environment variable ``MAPFBENCH_CORE``
chooses, read once at import:

- ``auto`` (default): the compiled core if it was built, else Python (said once, as a
  warning on the first search);
- ``python``: always the Python reference;
- ``compiled``: the compiled core, and an ``ImportError`` naming the cause if it is missing.
"""

from __future__ import annotations

import contextlib
import os
import warnings
import weakref
from collections.abc import Iterator
from types import ModuleType
from typing import Any

__all__ = ["CORE", "MODES", "core", "fits", "load", "python_reference", "search_env"]

MODES = ("auto", "python", "compiled")
"""The values of ``MAPFBENCH_CORE``."""


def load(mode: str) -> ModuleType | None:
    """The compiled module to use under ``mode`` (one of :data:`MODES`), or None.

    Raises
    ------
    ValueError
        If ``mode`` is not one of :data:`MODES`.
    ImportError
        If ``mode`` is ``"compiled"`` and the module is not built.
    """
    if mode not in MODES:
        raise ValueError(f"MAPFBENCH_CORE={mode!r}: expected one of {', '.join(MODES)}")
    if mode == "python":
        return None
    try:
        from baselines import _core
    except ImportError as exc:
        if mode == "compiled":
            raise ImportError(
                f"MAPFBENCH_CORE=compiled but baselines._core is not built ({exc}); "
                "reinstall with a C++ compiler: pip install --no-deps -e ."
            ) from exc
        return None
    module: ModuleType = _core
    return module


CORE: ModuleType | None = load(os.environ.get("MAPFBENCH_CORE", "auto").strip() or "auto")
"""The compiled core in use, None for the Python reference (tests may swap it)."""

_warned = False


def core() -> ModuleType | None:
    """:data:`CORE`; the first call without it warns once that Python runs the searches
    (unless ``MAPFBENCH_CORE=python`` asked for it)."""
    global _warned
    if CORE is None and not _warned:
        _warned = True
        if os.environ.get("MAPFBENCH_CORE", "auto").strip() not in ("python",):
            warnings.warn(
                "baselines._core (the compiled search core) is not built: the planners run "
                "their Python implementation, several times slower; install with a C++ "
                "compiler to build it (docs/architecture.md, 'Compiled core')",
                RuntimeWarning,
                stacklevel=3,
            )
    return CORE


@contextlib.contextmanager
def python_reference() -> Iterator[None]:
    """Within the block, the searches run on the Python reference (and say nothing).

    Examples
    --------
    >>> with python_reference():
    ...     core() is None
    True
    """
    global CORE, _warned
    saved = CORE, _warned
    CORE, _warned = None, True
    try:
        yield
    finally:
        CORE, _warned = saved


_SEARCH_ENVS: weakref.WeakKeyDictionary[Any, Any] = weakref.WeakKeyDictionary()
"""Each live ``baselines.env.Env``'s mirror in the compiled core (successors, distance maps)."""


def fits(env: Any) -> bool:
    """Whether the compiled core's 64-bit move keys ``(t * N + u) * N + v`` hold the
    problem ``env`` (a ``baselines.env.Env``); else its searches run on Python."""
    return bool(env.cells**2 * (env.horizon + 2) < 1 << 62)


def search_env(compiled: ModuleType, env: Any, agent: int) -> Any:
    """The compiled core's copy of ``env`` (a ``baselines.env.Env``: successors, the
    distance maps), with ``agent``'s distance map in it."""
    mirror = _SEARCH_ENVS.get(env)
    if mirror is None:
        mirror = compiled.SearchEnv.from_table(env.problem.grid.neighbor_table, env.n)
        _SEARCH_ENVS[env] = mirror
    if not mirror.has_h(agent):
        mirror.set_h(agent, env.dist[agent])
    return mirror
