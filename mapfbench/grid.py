"""The 4-connected grid world: static map, cell ids, distance maps and connected components."""

from __future__ import annotations

from functools import cached_property

import numpy as np
import scipy.ndimage
import scipy.sparse
import scipy.sparse.csgraph

from mapfbench.actions import ACTION_NAMES, ACTIONS, IDLE, MOVES

__all__ = [
    "ACTIONS",
    "ACTION_NAMES",
    "IDLE",
    "MOVES",
    "UNREACHABLE",
    "Grid",
    "Position",
]

Position = tuple[int, int]
"""A cell as ``(row, col)``."""

UNREACHABLE = -1
"""Value of a distance map at blocked or unreachable cells."""


class Grid:
    """A static 4-connected grid map.

    Parameters
    ----------
    blocked : array_like of bool, shape (H, W)
        ``blocked[row, col]`` is True where a static obstacle stands.

    Notes
    -----
    Cells have integer ids ``row * W + col``; search code works on ids and flat arrays.
    The array is copied and made read-only, so a grid can be shared between solvers.
    """

    __slots__ = ("__dict__", "blocked")

    def __init__(self, blocked: np.ndarray) -> None:
        arr = np.array(blocked, dtype=bool, copy=True)
        if arr.ndim != 2 or arr.shape[0] < 1 or arr.shape[1] < 1:
            raise ValueError(f"a grid needs a non-empty 2-D array, got shape {arr.shape}")
        arr.setflags(write=False)
        self.blocked: np.ndarray = arr

    # -- shape and cells -------------------------------------------------------------
    @property
    def height(self) -> int:
        return int(self.blocked.shape[0])

    @property
    def width(self) -> int:
        return int(self.blocked.shape[1])

    @property
    def shape(self) -> tuple[int, int]:
        return (self.height, self.width)

    @property
    def size(self) -> int:
        """Number of cells, free or blocked."""
        return self.height * self.width

    @cached_property
    def free_count(self) -> int:
        return int((~self.blocked).sum())

    def in_bounds(self, pos: Position) -> bool:
        r, c = pos
        return 0 <= r < self.height and 0 <= c < self.width

    def is_free(self, pos: Position) -> bool:
        """True if ``pos`` is on the map and not a static obstacle."""
        return self.in_bounds(pos) and not bool(self.blocked[pos[0], pos[1]])

    def cell(self, pos: Position) -> int:
        """Integer id of ``pos``."""
        return int(pos[0]) * self.width + int(pos[1])

    def pos(self, cell: int) -> Position:
        """``(row, col)`` of cell id ``cell``."""
        r, c = divmod(int(cell), self.width)
        return (r, c)

    def free_cells(self) -> np.ndarray:
        """Positions of all free cells, shape (N_f, 2), row-major order."""
        return np.argwhere(~self.blocked)

    # -- adjacency -------------------------------------------------------------------
    @cached_property
    def neighbor_table(self) -> np.ndarray:
        """``table[cell, a]`` = cell reached by move action ``a`` (0..3), or -1.

        -1 where the move leaves the map or enters a static obstacle, and for every action
        of a blocked cell.
        """
        h, w = self.shape
        ids = np.arange(h * w).reshape(h, w)
        table = np.full((h * w, 4), -1, dtype=np.int64)
        free = ~self.blocked
        for a in range(4):
            dr, dc = MOVES[a]
            rows = np.arange(h)[:, None] + dr
            cols = np.arange(w)[None, :] + dc
            ok = (rows >= 0) & (rows < h) & (cols >= 0) & (cols < w)
            rr = np.clip(rows, 0, h - 1)
            cc = np.clip(cols, 0, w - 1)
            ok = ok & free[rr, cc] & free
            table[:, a] = np.where(ok, ids[rr, cc], -1).ravel()
        table.setflags(write=False)
        return table

    @cached_property
    def neighbor_lists(self) -> list[list[int]]:
        """Free neighbours of each cell as plain lists, in action order (fast in Python loops)."""
        # tolist() first: iterating numpy rows element by element costs ~10x more
        return [[n for n in row if n >= 0] for row in self.neighbor_table.tolist()]

    @cached_property
    def adjacency(self) -> scipy.sparse.csr_matrix:
        """Sparse adjacency matrix of the free cells (unit weights), for batched searches."""
        table = self.neighbor_table
        src = np.repeat(np.arange(self.size), 4)
        dst = table.ravel()
        keep = dst >= 0
        data = np.ones(int(keep.sum()), dtype=np.float64)
        return scipy.sparse.csr_matrix((data, (src[keep], dst[keep])), shape=(self.size,) * 2)

    # -- distances -------------------------------------------------------------------
    def distance_map(self, source: Position) -> np.ndarray:
        """4-connected shortest-path distances from ``source`` to every cell.

        Parameters
        ----------
        source : (row, col)
            A free cell.

        Returns
        -------
        numpy.ndarray of int64, shape (H, W)
            Steps from ``source``; ``UNREACHABLE`` (-1) at blocked or unreachable cells.
            The map is symmetric, so it is also the distance *to* ``source`` (a goal's
            distance map is the true-distance heuristic toward it).

        Raises
        ------
        ValueError
            If ``source`` is off the map or blocked.
        """
        return self.distance_maps([source])[0]

    def distance_maps(self, sources: list[Position] | np.ndarray) -> np.ndarray:
        """Distance maps of several sources at once, shape (len(sources), H, W)."""
        src = np.asarray(sources, dtype=np.int64).reshape(-1, 2)
        for r, c in src:
            if not self.is_free((int(r), int(c))):
                raise ValueError(f"distance map source {(int(r), int(c))} is not a free cell")
        ids = src[:, 0] * self.width + src[:, 1]
        if len(ids) == 0:
            return np.zeros((0, *self.shape), dtype=np.int64)
        dist = scipy.sparse.csgraph.shortest_path(
            self.adjacency, method="D", directed=True, unweighted=True, indices=ids
        )
        dist = np.atleast_2d(dist)
        out = np.where(np.isfinite(dist), dist, UNREACHABLE).astype(np.int64)
        return out.reshape(len(ids), self.height, self.width)

    def shortest_length(self, start: Position, goal: Position) -> int:
        """Length of a 4-connected shortest path, or ``UNREACHABLE``."""
        return int(self.distance_map(goal)[start[0], start[1]])

    # -- components ------------------------------------------------------------------
    @cached_property
    def components(self) -> np.ndarray:
        """Label of each cell's 4-connected free component (0, 1, ...); -1 at blocked cells.

        Labels are ordered by decreasing component size, so label 0 is the largest.
        """
        labels, n = scipy.ndimage.label(~self.blocked)
        out = np.full(self.shape, -1, dtype=np.int64)
        if n == 0:
            return out
        sizes = np.bincount(labels.ravel(), minlength=n + 1)[1:]
        order = np.argsort(-sizes, kind="stable")
        rank = np.empty(n, dtype=np.int64)
        rank[order] = np.arange(n)
        free = labels > 0
        out[free] = rank[labels[free] - 1]
        out.setflags(write=False)
        return out

    def connected(self, a: Position, b: Position) -> bool:
        """True if both cells are free and in one component."""
        if not (self.is_free(a) and self.is_free(b)):
            return False
        comp = self.components
        return bool(comp[a[0], a[1]] == comp[b[0], b[1]])

    def largest_component(self) -> np.ndarray:
        """Bool mask of the largest free component (all False on a fully blocked map)."""
        return self.components == 0

    # -- misc --------------------------------------------------------------------------
    def __eq__(self, other: object) -> bool:
        return isinstance(other, Grid) and np.array_equal(self.blocked, other.blocked)

    def __hash__(self) -> int:
        return hash((self.shape, self.blocked.tobytes()))

    def __repr__(self) -> str:
        return f"Grid({self.height}x{self.width}, {self.free_count} free)"
