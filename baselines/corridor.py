"""Corridor reasoning for CBS: one split, not one per time step, for agents meeting in a corridor.

A *corridor* is a maximal chain of cells ``c_1 .. c_m`` with exactly two free neighbours
each, between two *endpoints* ``e1`` (next to ``c_1``) and ``e2`` (next to ``c_m``): ``k = m + 1``
steps from one endpoint to the other. Two agents that must cross it in opposite directions
conflict at every time one of them could wait inside; the plain CBS split resolves that one
time step at a time, each child costing nothing more (Li et al. 2020, "New techniques for
pairwise symmetry breaking in multi-agent path finding": corridor symmetry).

The split here is derived as follows (it is our own argument; only the idea is the
paper's). Let agent ``a1`` start outside the corridor and reach ``e2`` for the first time at
``τ1``, and ``a2`` start outside and reach ``e1`` for the first time at ``τ2``. Let ``t1`` be
a lower bound on any time ``a1`` can be at ``e2``, ``t1'`` a lower bound on its arrival there
without the move ``c_m -> e2`` (the distance with ``c_m`` removed), and ``t2``, ``t2'`` the same
for ``a2`` and ``e1``. If ``τ1 < t1'`` then ``a1`` entered ``e2`` from ``c_m``; since it had never
been at ``e2`` and started outside, it went through the whole corridor from ``e1`` during the
``k`` steps before ``τ1`` at least. Likewise for ``a2`` if ``τ2 < t2'``. Two agents on one
chain whose stays overlap in time while they go from opposite ends to opposite ends must
meet in a cell or swap (their positions along the chain cross), so one went first:
``τ2 >= τ1 + k + 1`` or ``τ1 >= τ2 + k + 1``. Hence no plan has both

- ``a1`` at ``e2`` at some time ``<= B1 = min(t1' - 1, t2 + k)``, and
- ``a2`` at ``e1`` at some time ``<= B2 = min(t2' - 1, t1 + k)``,

and forbidding the first in one child and the second in the other is a sound split: every
plan survives in a child, so CBS stays optimal. Each child is a set of vertex constraints
(the cell at every time ``0 .. B``), which the low level and the MDDs already know. The split
is taken only when both agents' current paths break their child's constraints (else a child
would repeat its parent).
"""

from __future__ import annotations

from collections import deque

from baselines.conflicts import EDGE, TARGET, Conflict
from baselines.env import Env
from baselines.mdd import PerAgent
from baselines.treesearch import Child

__all__ = ["Corridor", "Corridors"]

_FAR = 1 << 30
"""A distance no path reaches (an endpoint unreachable without the corridor)."""


class Corridor:
    """One corridor: its cells from ``e1``'s side to ``e2``'s, and its two endpoints.

    Attributes
    ----------
    cells : tuple of int
        ``c_1 .. c_m``.
    inside : frozenset of int
        The same cells, for membership tests.
    e1, e2 : int
        The endpoints next to ``c_1`` and ``c_m``.
    """

    __slots__ = ("cells", "e1", "e2", "inside")

    def __init__(self, cells: tuple[int, ...], e1: int, e2: int) -> None:
        self.cells = cells
        self.inside = frozenset(cells)
        self.e1 = e1
        self.e2 = e2

    @property
    def length(self) -> int:
        """``k``: steps from one endpoint to the other through the corridor."""
        return len(self.cells) + 1


class Corridors:
    """The corridors of a map, and the corridor split of a conflict in them.

    Parameters
    ----------
    env : Env

    Examples
    --------
    A wall with one gap: the gap (cell 7) is a corridor of one cell between cells 6 and 8
    (the map's corners are corridors too, each two cells between its neighbours).

    >>> import numpy as np
    >>> from mapfbench.grid import Grid
    >>> from mapfbench.problem import Problem
    >>> grid = Grid(np.array([[c == "@" for c in row] for row in ["..@..", ".....", "..@.."]]))
    >>> env = Env(Problem(grid, np.array([(1, 0)]), np.array([(1, 4)]), 20))
    >>> gap = Corridors(env).of[7]
    >>> gap.cells, gap.length, sorted((gap.e1, gap.e2))
    ((7,), 2, [6, 8])
    """

    def __init__(self, env: Env) -> None:
        self.env = env
        self.of: dict[int, Corridor] = {}
        """Each corridor cell's corridor."""
        self._dist: dict[tuple[int, int], list[int]] = {}
        moves = env.moves
        degree = [len(m) - 1 for m in moves]  # moves end with the wait
        for c in range(env.cells):
            if degree[c] != 2 or c in self.of:
                continue
            chain = self._chain(c, degree)
            if chain is not None:
                corridor = Corridor(*chain)
                for x in corridor.cells:
                    self.of[x] = corridor

    def _chain(self, c: int, degree: list[int]) -> tuple[tuple[int, ...], int, int] | None:
        """The corridor through cell ``c`` (of degree 2), or None for a closed loop."""
        moves = self.env.moves
        ends: list[int] = []
        sides: list[list[int]] = []
        for first in moves[c][:2]:
            prev, cur = c, first
            side: list[int] = []
            while degree[cur] == 2:
                if cur == c:
                    return None  # a cycle of degree-2 cells has no endpoints
                side.append(cur)
                a, b = moves[cur][0], moves[cur][1]
                prev, cur = cur, (b if a == prev else a)
            sides.append(side)
            ends.append(cur)
        if ends[0] == ends[1]:
            return None  # both ends at one cell: a loop through it
        cells = (*reversed(sides[0]), c, *sides[1])
        return cells, ends[0], ends[1]

    def distance(self, target: int, without: int) -> list[int]:
        """Distances to ``target`` on the map without cell ``without`` (-1: none; ``without``
        = -1 removes nothing). Cached."""
        key = (target, without)
        hit = self._dist.get(key)
        if hit is not None:
            return hit
        moves = self.env.moves
        dist = [-1] * self.env.cells
        dist[target] = 0
        queue = deque([target])
        while queue:
            u = queue.popleft()
            du = dist[u] + 1
            for v in moves[u]:
                if dist[v] < 0 and v != without:
                    dist[v] = du
                    queue.append(v)
        self._dist[key] = dist
        return dist

    def split(self, paths: PerAgent, cons: PerAgent, conflict: Conflict) -> list[Child] | None:
        """The corridor split of ``conflict`` (see the module), or None where it does not
        apply: not a vertex or swap conflict in a corridor, an agent that starts inside it,
        two agents that did not enter it from opposite ends, or a split that would leave a
        current path as it is."""
        t, kind, a, b, x, y = conflict
        if kind == TARGET:
            return None
        corridor = self.of.get(x)
        if corridor is None and kind == EDGE:
            corridor = self.of.get(y)
        if corridor is None:
            return None
        env = self.env
        inside = corridor.inside
        ends = (corridor.e1, corridor.e2)
        came_a = _entered_from(paths[a], t, inside, ends)
        came_b = _entered_from(paths[b], t, inside, ends)
        if came_a < 0 or came_b < 0 or came_a == came_b:
            return None
        a1, a2 = (a, b) if came_a == corridor.e1 else (b, a)
        e1, e2 = corridor.e1, corridor.e2
        k = corridor.length
        s1, s2 = env.starts[a1], env.starts[a2]
        if s1 in inside or s2 in inside:
            return None
        t1 = self.distance(e2, -1)[s1]
        t2 = self.distance(e1, -1)[s2]
        t1b = self.distance(e2, corridor.cells[-1])[s1]
        t2b = self.distance(e1, corridor.cells[0])[s2]
        b1 = min((t1b if t1b >= 0 else _FAR) - 1, t2 + k)
        b2 = min((t2b if t2b >= 0 else _FAR) - 1, t1 + k)
        p1, p2 = paths[a1], paths[a2]
        if e2 not in p1[: b1 + 1] or e1 not in p2[: b2 + 1]:
            return None
        N = env.cells
        return [
            (a1, {a1: cons[a1].with_range(N, e2, b1)}),
            (a2, {a2: cons[a2].with_range(N, e1, b2)}),
        ]


def _entered_from(
    path: tuple[int, ...], t: int, inside: frozenset[int], ends: tuple[int, ...]
) -> int:
    """The endpoint through which the path entered the corridor for its last stay there by
    time ``t`` (-1: none by then, or it has been inside since it started)."""
    s = min(t, len(path) - 1)
    while s >= 0 and path[s] not in inside:
        s -= 1
    while s >= 0 and path[s] in inside:
        s -= 1
    if s < 0:
        return -1
    return path[s] if path[s] in ends else -1
