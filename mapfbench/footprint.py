"""Memory estimates of maps and runs, checked before anything of that size is allocated."""

from __future__ import annotations

import os

from mapfbench.errors import MapfbenchError

__all__ = [
    "BYTES_PER_AGENT_CELL",
    "BYTES_PER_CELL",
    "BYTES_PER_ENTITY_STEP",
    "BYTES_PER_JOB",
    "FootprintError",
    "check_fits",
    "grid_bytes",
    "machine_bytes",
    "run_bytes",
]

BYTES_PER_CELL = 60
"""A map's cost per cell: the blocked mask, cell ids, neighbour table, components and the
generators' scratch arrays (peak 59 bytes a cell generating 1000 x 1000 maps of every family,
``tracemalloc``)."""

BYTES_PER_AGENT_CELL = 4
"""One ``int32`` distance map per agent goal, which the re-planners and G2RL keep."""

BYTES_PER_ENTITY_STEP = 18
"""Per agent or dynamic obstacle and time step: a recorded cell (two int64) and actions."""


BYTES_PER_JOB = 150
"""A planned job (the runner lists every job up front): 140 bytes each, measured with
``tracemalloc`` on a million jobs of the smoke suite."""


class FootprintError(MapfbenchError, ValueError):
    """A map or run that would need more memory than this machine has."""


def machine_bytes() -> int:
    """Physical memory of this machine in bytes (``2**63`` where the OS does not say)."""
    try:
        return int(os.sysconf("SC_PAGE_SIZE")) * int(os.sysconf("SC_PHYS_PAGES"))
    except (AttributeError, OSError, ValueError):
        return 2**63


def grid_bytes(height: int, width: int) -> int:
    """Estimated bytes to hold and generate a ``height`` x ``width`` map.

    Examples
    --------
    >>> grid_bytes(100, 100)
    600000
    """
    return int(height) * int(width) * BYTES_PER_CELL


def run_bytes(height: int, width: int, agents: int, dynamic: int, max_steps: int) -> int:
    """Estimated bytes of one run: the map, per-goal distance maps and the recorded steps.

    Examples
    --------
    >>> run_bytes(40, 40, 64, 0, 100) // 1000
    620
    """
    cells = int(height) * int(width)
    steps = (int(agents) + int(dynamic)) * max(int(max_steps), 1) * BYTES_PER_ENTITY_STEP
    return grid_bytes(height, width) + int(agents) * cells * BYTES_PER_AGENT_CELL + steps


def _gib(n: int) -> str:
    return f"{n / 2**30:,.1f} GiB" if n >= 2**30 else f"{n / 2**20:,.0f} MiB"


def check_fits(what: str, nbytes: int, available: int | None = None) -> None:
    """Refuse ``what`` if it needs more than the machine's memory, saying the estimate.

    Raises
    ------
    FootprintError
        One line: ``what``, the estimate and this machine's memory.

    Examples
    --------
    >>> check_fits("a 10 x 10 map", grid_bytes(10, 10))
    >>> try:
    ...     check_fits("a map", grid_bytes(10**5, 10**5), available=24 * 2**30)
    ... except FootprintError as exc:
    ...     print(exc)
    a map would need about 558.8 GiB of memory; this machine has 24.0 GiB
    """
    have = machine_bytes() if available is None else available
    if nbytes > have:
        raise FootprintError(
            f"{what} would need about {_gib(nbytes)} of memory; this machine has {_gib(have)}"
        )
