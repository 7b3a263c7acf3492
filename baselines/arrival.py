"""Lower bounds on when an agent can first be at a cell under its vertex constraints."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from baselines.constraints import Constraints
from baselines.env import Env

__all__ = ["Arrivals"]

FAR = 1 << 30
"""What :meth:`Arrivals.earliest` returns for a cell the agent can never be in."""


class Arrivals:
    """Earliest times at a cell, by a breadth-first search over time on bit sets of cells.

    The set of cells an agent can be in at time ``t + 1`` is the set at ``t``, moved one step
    (or not), less the cells its vertex constraints forbid at ``t + 1``. Its edge and rest
    constraints are left out, so the time is a lower bound on any path that satisfies all of
    them (corridor reasoning needs no more). Past the last vertex constraint the map's
    distances finish the count.

    Parameters
    ----------
    env : Env

    Examples
    --------
    >>> import numpy as np
    >>> from mapfbench.grid import Grid
    >>> from mapfbench.problem import Problem
    >>> grid = Grid(np.zeros((1, 4), dtype=bool))
    >>> env = Env(Problem(grid, np.array([(0, 0)]), np.array([(0, 3)]), 20))
    >>> arrivals = Arrivals(env)
    >>> free = Constraints(3, 4)
    >>> dist = [3, 2, 1, 0]  # to cell 3
    >>> arrivals.earliest(0, 3, free, dist)
    3
    >>> arrivals.earliest(0, 3, free.with_range(4, 1, 4), dist)  # cell 1 closed until t = 4
    7
    """

    def __init__(self, env: Env) -> None:
        self.env = env
        width, cells = env.width, env.cells
        blocked = np.asarray(env.problem.grid.blocked).ravel()
        columns = np.arange(cells) % width
        self._free = _bits(~blocked)
        self._not_first = _bits(columns != 0)
        self._not_last = _bits(columns != width - 1)
        self._width = width
        self._all = (1 << cells) - 1

    def _step(self, frontier: int) -> int:
        """The cells one move (or a wait) from ``frontier``."""
        w = self._width
        out = (
            frontier
            | ((frontier & self._not_last) << 1)
            | ((frontier & self._not_first) >> 1)
            | (frontier << w)
            | (frontier >> w)
        )
        return out & self._free & self._all

    def earliest(
        self,
        start: int,
        target: int,
        cons: Constraints,
        dist: Sequence[int],
        edge: int = -1,
    ) -> int:
        """A lower bound on the first time the agent of ``cons``, from ``start``, can be at
        ``target``; :data:`FAR` if never.

        ``dist`` are the map's distances to ``target`` (-1: none); with ``edge`` >= 0 the
        search may not cross the edge ``edge``-``target`` (either way) and ``dist`` must be
        the distances without it.
        """
        masks = _vertex_masks(cons, self.env.cells)
        if not masks or min(masks) > max(dist[start], 0):
            return dist[start] if dist[start] >= 0 else FAR  # no constraint in time to delay
        last = max(masks)
        goal = 1 << target
        frontier = 1 << start
        cut = 1 << edge if edge >= 0 else 0
        for t in range(last):
            if frontier & goal:
                return t
            if cut and frontier & cut:
                nxt = self._step(frontier & ~cut) | (self._step(cut) & ~goal)
            else:
                nxt = self._step(frontier)
            frontier = nxt & ~masks.get(t + 1, 0)
            if not frontier:
                return FAR
        if frontier & goal:
            return last
        # past the constraints: the nearest cell of the frontier by the map's distances
        cells = np.flatnonzero(_unbits(frontier, self.env.cells))
        d = np.asarray(dist)[cells]
        d = d[d >= 0]
        return last + int(d.min()) if d.size else FAR


def _bits(mask: np.ndarray) -> int:
    """A boolean array over the cells as an int, bit ``c`` for cell ``c``."""
    return int.from_bytes(np.packbits(mask, bitorder="little").tobytes(), "little")


def _unbits(value: int, cells: int) -> np.ndarray:
    """The inverse of :func:`_bits`."""
    raw = np.frombuffer(value.to_bytes((cells + 7) // 8, "little"), dtype=np.uint8)
    return np.unpackbits(raw, bitorder="little")[:cells].astype(bool)


def _vertex_masks(cons: Constraints, cells: int) -> dict[int, int]:
    """``t -> `` the cells ``cons`` forbids at ``t``, as bits (cached on ``cons``)."""
    cache = cons._mdd
    hit = cache.get("vertex masks")
    if hit is None:
        hit = {}
        for key in cons.vertex:
            t, c = divmod(key, cells)
            hit[t] = hit.get(t, 0) | (1 << c)
        cache["vertex masks"] = hit
    masks: dict[int, int] = hit
    return masks
