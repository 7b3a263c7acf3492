"""Rectangle reasoning for CBS: one split on two barriers for agents crossing in open space.

Two agents that cross a rectangle of free cells on shortest paths, one from its left side to
its right side and the other from top to bottom, each with many equally short routes, meet
somewhere inside whichever routes they take; the plain split forbids one cell and time, the
next node finds them meeting one cell along, and so on for every cell of the rectangle
(Li et al. 2019, "Symmetry-breaking constraints for grid-based multi-agent path finding":
rectangle symmetry). The *barrier* split forbids each agent, in one child, the whole exit
side of the rectangle at the times it would get there.

The split here is derived as follows (it is our own argument; only the idea is the
paper's). Orient the grid so that both agents move down and right (rows and columns grow;
a flip of either axis is allowed). Let ``R`` be a box of cells, top-left corner ``Rs``,
bottom-right ``Rg``, and ``τ(v) = D + row(v) + col(v)`` a *diagonal time*: one step per
anti-diagonal. Let ``E1(v)`` be a lower bound on any time agent ``a1`` can be at ``v`` (its
distance from its start) and ``E2`` the same for ``a2``. The *horizontal* agent ``a1`` has
the barrier ``B1``: the cells of ``R``'s right column at their diagonal times; the *vertical*
agent ``a2`` the barrier ``B2``: the cells of the bottom row at theirs. Assume

- for ``a1``: ``E1(v) >= τ(v)`` for every ``v`` in ``R``, and for every ``v`` of the right
  column, the bottom row, and the top row but ``Rs``, ``E1 >= τ(v)`` for the cell just
  outside ``R`` beyond that side;
- for ``a2``: the same with the left column instead of the top row.

Suppose ``a1`` is at a cell ``u`` of ``B1`` at ``τ(u)``. At ``τ(u) - 1`` it was in a cell it
can reach by then: not ``u`` (that is before ``E1(u)``), not a cell of ``R`` right of or below
``u`` (their diagonal times are later still), not a cell outside beyond the right, bottom or
top side (the assumption), so its left or upper neighbour in ``R``, or the cell left of ``R``'s
left column, or above ``Rs``. Repeating, ``a1`` went from ``R``'s left column to ``u`` one
diagonal per step without leaving ``R``, at rows between the top and bottom rows. Likewise a
visit of ``B2`` by ``a2`` means that ``a2`` went from the top row to the bottom row inside
``R``, one diagonal per step. A monotone path from the left to the right side of a box and one
from its top to its bottom share a cell (in the first column where the horizontal path is not
below the vertical one, it starts inside the vertical one's rows there), and both are in it at
its diagonal time: a vertex conflict. Hence no plan has ``a1`` visit ``B1`` and ``a2`` visit
``B2``, and forbidding ``B1`` in one child and ``B2`` in the other is a sound split: every plan
survives in a child, so CBS stays optimal. Each child is a set of vertex constraints, which
the low level and the MDDs already know.

The box comes from the two current paths: the longest stretch of each around the vertex
conflict that moves without waiting in one quadrant's two directions (both agents' in the
same quadrant); ``Rs`` is the corner the later of the stretches' starts reach, ``Rg`` the one
the earlier of their ends do, ``D`` the conflict's time less its row and column. The split is
taken only when the assumptions hold and both current paths visit their barrier (else a child
would repeat its parent); agents delayed on their way (``E`` below the diagonal times) get none.
"""

from __future__ import annotations

from baselines.conflicts import VERTEX, Conflict
from baselines.env import Env
from baselines.mdd import PerAgent, mdd_levels
from baselines.treesearch import Child

__all__ = ["Rectangle", "Rectangles"]

_FAR = 1 << 30
"""The lower bound of a cell no path reaches (blocked, off the map, unreachable)."""


class Rectangle:
    """The two barriers of one rectangle split.

    Attributes
    ----------
    horizontal, vertical : int
        The agents ``a1`` (left to right) and ``a2`` (top to bottom).
    barrier1, barrier2 : tuple of (int, int)
        Their barriers as ``(cell, time)`` pairs.
    """

    __slots__ = ("barrier1", "barrier2", "horizontal", "vertical")

    def __init__(
        self,
        horizontal: int,
        vertical: int,
        barrier1: tuple[tuple[int, int], ...],
        barrier2: tuple[tuple[int, int], ...],
    ) -> None:
        self.horizontal = horizontal
        self.vertical = vertical
        self.barrier1 = barrier1
        self.barrier2 = barrier2

    def children(self, cons: PerAgent, cells: int) -> list[Child]:
        """The split: each agent barred from its barrier, in one child each."""
        a1, a2 = self.horizontal, self.vertical
        return [
            (a1, {a1: cons[a1].with_vertices(cells, self.barrier1)}),
            (a2, {a2: cons[a2].with_vertices(cells, self.barrier2)}),
        ]


class Rectangles:
    """Rectangle splits of vertex conflicts on one map (see the module).

    Parameters
    ----------
    env : Env

    Examples
    --------
    Agent 0 crosses an open 4 x 4 room from its west side to its east side, agent 1 from
    north to south; their shortest paths meet at (1, 1) at time 1. The box is rows and
    columns 1-2; the barriers are its east column (cells 6 and 10) and its south row (9 and
    10) at their diagonal times.

    >>> import numpy as np
    >>> from mapfbench.grid import Grid
    >>> from mapfbench.problem import Problem
    >>> grid = Grid(np.zeros((4, 4), dtype=bool))
    >>> env = Env(Problem(grid, np.array([(1, 0), (0, 1)]), np.array([(2, 3), (3, 2)]), 20))
    >>> paths = [(4, 5, 6, 7, 11), (1, 5, 9, 13, 14)]
    >>> r = Rectangles(env).find(paths, (1, VERTEX, 0, 1, 5, -1))
    >>> r.horizontal, r.barrier1, r.barrier2
    (0, ((6, 2), (10, 3)), ((9, 2), (10, 3)))
    """

    def __init__(self, env: Env) -> None:
        self.env = env
        grid = env.problem.grid
        self.height = grid.height
        self.width = grid.width
        self._lower: dict[int, list[int]] = {}
        self._found: dict[tuple[Conflict, tuple[int, ...], tuple[int, ...]], Rectangle | None] = {}
        self._splits: dict[tuple[Rectangle, object, object], tuple[list[Child], int]] = {}

    def lower(self, agent: int) -> list[int]:
        """``E``: each cell's distance from ``agent``'s start (``_FAR``: none). Cached."""
        hit = self._lower.get(agent)
        if hit is None:
            grid = self.env.problem.grid
            dist = grid.distance_map(grid.pos(self.env.starts[agent])).ravel().tolist()
            hit = self._lower[agent] = [d if d >= 0 else _FAR for d in dist]
        return hit

    def find(self, paths: PerAgent, conflict: Conflict) -> Rectangle | None:
        """The rectangle split of a vertex ``conflict`` between the agents' current paths,
        or None where none applies. Cached on the conflict and the two paths."""
        _, kind, a, b, _, _ = conflict
        if kind != VERTEX:
            return None
        pa, pb = paths[a], paths[b]
        key = (conflict, pa, pb)
        if key in self._found:
            return self._found[key]
        found = self._find(pa, pb, conflict)
        self._found[key] = found
        return found

    def split(self, found: Rectangle, paths: PerAgent, cons: PerAgent) -> tuple[list[Child], int]:
        """The split of ``found`` (from :meth:`find` on ``paths``) under ``cons`` and its
        class: how many of its two children cannot keep their agent's current path cost
        (their MDDs at that cost are empty). Cached on the rectangle and the two agents'
        constraints."""
        a1, a2 = found.horizontal, found.vertical
        key = (found, cons[a1], cons[a2])
        hit = self._splits.get(key)
        if hit is None:
            kids = found.children(cons, self.env.cells)
            cls = 0
            for agent, changed in kids:
                cls += mdd_levels(self.env, agent, changed[agent], len(paths[agent]) - 1) is None
            hit = self._splits[key] = (kids, cls)
        return hit

    def _find(
        self, pa: tuple[int, ...], pb: tuple[int, ...], conflict: Conflict
    ) -> Rectangle | None:
        t, _, a, b, x, _ = conflict
        if t >= len(pa) - 1 or t >= len(pb) - 1 or t == 0:
            return None
        W = self.width
        sa, ga, ra, ca = _stretch(pa, t, W)
        sb, gb, rb, cb = _stretch(pb, t, W)
        if ra * rb < 0 or ca * cb < 0:
            return None  # not one quadrant
        sr = (ra or rb) or 1
        sc = (ca or cb) or 1

        def oriented(cell: int) -> tuple[int, int]:
            r, c = divmod(cell, W)
            return sr * r, sc * c

        (sar, sac), (sbr, sbc) = oriented(pa[sa]), oriented(pb[sb])
        (gar, gac), (gbr, gbc) = oriented(pa[ga]), oriented(pb[gb])
        top, left = max(sar, sbr), max(sac, sbc)
        bottom, right = min(gar, gbr), min(gac, gbc)
        if top == bottom or left == right:
            return None  # a single row or column: nothing for a barrier to save
        xr, xc = oriented(x)
        box = _Box(top, left, bottom, right, t - xr - xc, sr, sc, self.height, W)
        for a1, p1, a2, p2 in ((a, pa, b, pb), (b, pb, a, pa)):
            barrier1 = box.side(right_column=True)
            barrier2 = box.side(right_column=False)
            if not (_visits(p1, barrier1) and _visits(p2, barrier2)):
                continue
            if box.confines(self.lower(a1), horizontal=True) and box.confines(
                self.lower(a2), horizontal=False
            ):
                return Rectangle(a1, a2, barrier1, barrier2)
        return None


class _Box:
    """A box in oriented coordinates (rows times ``sr``, columns times ``sc``) with its
    diagonal times ``τ = d + row + col``."""

    __slots__ = ("bottom", "d", "height", "left", "right", "sc", "sr", "top", "width")

    def __init__(
        self,
        top: int,
        left: int,
        bottom: int,
        right: int,
        d: int,
        sr: int,
        sc: int,
        height: int,
        width: int,
    ) -> None:
        self.top, self.left, self.bottom, self.right = top, left, bottom, right
        self.d, self.sr, self.sc = d, sr, sc
        self.height, self.width = height, width

    def cell(self, r: int, c: int) -> int:
        """The map cell at oriented ``(r, c)``, -1 off the map."""
        r, c = self.sr * r, self.sc * c
        if 0 <= r < self.height and 0 <= c < self.width:
            return r * self.width + c
        return -1

    def side(self, *, right_column: bool) -> tuple[tuple[int, int], ...]:
        """The right column's (or bottom row's) cells at their diagonal times."""
        if right_column:
            spots = [(r, self.right) for r in range(self.top, self.bottom + 1)]
        else:
            spots = [(self.bottom, c) for c in range(self.left, self.right + 1)]
        return tuple((self.cell(r, c), self.d + r + c) for r, c in spots)

    def confines(self, lower: list[int], *, horizontal: bool) -> bool:
        """The module's assumptions on an agent with lower bounds ``lower``: it can be at no
        cell of the box before its diagonal time, nor just beyond the right side, the
        bottom side, and the top side (``horizontal``) or the left side by then."""

        def early(r: int, c: int, at: int) -> bool:
            cell = self.cell(r, c)
            return cell >= 0 and lower[cell] < at

        d = self.d
        for r in range(self.top, self.bottom + 1):
            for c in range(self.left, self.right + 1):
                if early(r, c, d + r + c):
                    return False
        for r in range(self.top, self.bottom + 1):
            if early(r, self.right + 1, d + r + self.right):
                return False
            if not horizontal and r > self.top and early(r, self.left - 1, d + r + self.left):
                return False
        for c in range(self.left, self.right + 1):
            if early(self.bottom + 1, c, d + self.bottom + c):
                return False
            if horizontal and c > self.left and early(self.top - 1, c, d + self.top + c):
                return False
        return True


def _stretch(path: tuple[int, ...], t: int, width: int) -> tuple[int, int, int, int]:
    """The longest stretch ``path[s .. g]`` around time ``t`` that moves every step in one
    quadrant's two directions: ``(s, g, row sign, column sign)`` (a sign is 0 where the
    stretch never moves along that axis)."""
    sr = sc = 0

    def fits(u: int, v: int) -> bool:
        nonlocal sr, sc
        dr, dc = v // width - u // width, v % width - u % width
        if dr == dc == 0:
            return False  # a wait leaves the diagonal times
        if dr:
            if sr and sr != dr:
                return False
            sr = dr
        else:
            if sc and sc != dc:
                return False
            sc = dc
        return True

    s = t
    while s > 0 and fits(path[s - 1], path[s]):
        s -= 1
    g = t
    while g + 1 < len(path) and fits(path[g], path[g + 1]):
        g += 1
    return s, g, sr, sc


def _visits(path: tuple[int, ...], barrier: tuple[tuple[int, int], ...]) -> bool:
    """Whether ``path`` is in one of the barrier's cells at its time."""
    last = len(path) - 1
    return any(0 <= at <= last and path[at] == cell for cell, at in barrier)
