"""Goal distance maps for the planners, from the compiled core when it is built."""

from __future__ import annotations

import numpy as np

from baselines import native
from mapfbench.grid import Grid

__all__ = ["distance_maps"]


def distance_maps(grid: Grid, sources: np.ndarray) -> np.ndarray:
    """Steps from each source to every cell, flat: shape ``(len(sources), grid.size)``.

    The compiled core's breadth-first search when it is in use, else
    :meth:`Grid.distance_maps` (the reference; distances on a unit grid are unique, so both
    give the same array).

    Parameters
    ----------
    grid : Grid
    sources : numpy.ndarray of int, shape (k, 2)
        ``(row, col)`` of free cells.

    Returns
    -------
    numpy.ndarray of int64, shape (k, grid.size)
        ``UNREACHABLE`` (-1) at blocked cells and cells in other components.

    Raises
    ------
    ValueError
        If a source is off the map or blocked.

    Examples
    --------
    >>> grid = Grid(np.zeros((1, 3), dtype=bool))
    >>> distance_maps(grid, np.array([[0, 0]])).tolist()
    [[0, 1, 2]]
    """
    src = np.asarray(sources, dtype=np.int64).reshape(-1, 2)
    compiled = native.core()
    if compiled is None or len(src) == 0:
        return grid.distance_maps(src).reshape(len(src), grid.size)
    for r, c in src.tolist():
        if not grid.is_free((r, c)):
            raise ValueError(f"distance map source {(r, c)} is not a free cell")
    blocked = np.ascontiguousarray(grid.blocked, dtype=bool)
    found: np.ndarray = compiled.distance_maps(blocked, src[:, 0] * grid.width + src[:, 1])
    return found
