"""Corridor reasoning for CBS: one split, not one per time step, for agents meeting in a corridor.

A *corridor* is a maximal chain of cells ``c_1 .. c_m`` with exactly two free neighbours
each, between two *endpoints* ``e1`` (next to ``c_1``) and ``e2`` (next to ``c_m``): ``k = m + 1``
steps from one endpoint to the other. Two agents that must cross it in opposite directions
conflict at every time one of them could wait inside; the plain CBS split resolves that one
time step at a time, each child costing nothing more (Li et al. 2020, "New techniques for
pairwise symmetry breaking in multi-agent path finding": corridor symmetry).

The split here is derived as follows (it is our own argument; only the idea is the
paper's). Take a *segment* of a corridor's line ``e1, c_1 .. c_m, e2``: two cells ``P`` and
``Q`` on it, ``k >= 2`` steps apart; the cells strictly between them (its *interior*) are
corridor cells, whose only neighbours are the cells beside them on the line. Let agent
``a1`` start outside the interior and reach ``Q`` for the first time at ``τ1``, and ``a2``
start outside and reach ``P`` for the first time at ``τ2``. Let ``t1`` be a lower bound on
any time ``a1`` can be at ``Q``, ``t1'`` a lower bound on its arrival there other than from
the interior cell next to ``Q`` (the distance with that cell removed: a walk that enters
``Q`` otherwise and visits that cell turns back there, a detour it can drop), and ``t2``,
``t2'`` the same for ``a2`` and ``P``. If ``τ1 < t1'`` then ``a1`` entered ``Q`` from the
interior; since it had never been at ``Q`` and started outside, it went through the whole
segment from ``P`` during the ``k`` steps before ``τ1`` at least. Likewise for ``a2`` if
``τ2 < t2'``. Two agents on one chain whose stays overlap in time while they go from
opposite ends to opposite ends must meet in a cell or swap (their positions along the chain
cross), so one went first: ``τ2 >= τ1 + k + 1`` or ``τ1 >= τ2 + k + 1``. Hence no plan has
both

- ``a1`` at ``Q`` at some time ``<= B1 = min(t1' - 1, t2 + k)``, and
- ``a2`` at ``P`` at some time ``<= B2 = min(t2' - 1, t1 + k)``,

and forbidding the first in one child and the second in the other is a sound split: every
plan survives in a child, so CBS stays optimal. ``t1`` and ``t2`` are the earliest times
under the agents' vertex constraints in the node (:mod:`baselines.arrival`; the plans below
the node keep them), ``t1'`` and ``t2'`` the map's distances. Each child is a set of vertex
constraints (the cell at every time ``0 .. B``), which the low level and the MDDs already
know.

The argument holds for any segment; the split picks the one the two paths cross. Each agent's
*entry* is where its path was before its current run of corridor cells up to the conflict,
looking back from the conflict: a corridor endpoint, or a corridor cell where the look-back
stops early, the agent's own start (the segment must not hold it inside) or the other agent's
goal (an agent that rests on its goal inside a corridor never reaches the far end; in a
warehouse's one-cell aisles most conflicts are of this kind). The two entries are ``P`` and
``Q``; the split is taken only when both agents' current paths break their child's
constraints (else a child would repeat its parent).

*Pseudo-corridors* (the same idea where no corridor cell is: CBSH2-RTC's "pseudo-corridor",
Li et al. 2021) are segments of ``k = 1``, two neighbouring cells ``P`` and ``Q`` that two agents
must pass in opposite directions at once: ``a1`` from ``P`` to ``Q`` while ``a2`` goes from ``Q``
to ``P``, in a swap, or through one cell in a vertex conflict (``a1`` at ``X, P, Q`` at times
``t - 1, t, t + 1`` and ``a2`` at ``Q, P, X``), each of those cells the only one of its
level in its agent's MDD (every shortest path makes the move). The argument above holds with
``t1'`` the earliest arrival at ``Q`` under ``a1``'s vertex constraints without the *edge*
``P``-``Q`` (a first arrival at ``Q`` other than from ``P`` never used that edge, in either
direction; no detour is dropped, so the constraints may count), and ``t2'`` the same for
``P``: if ``a1`` is first at ``Q`` at ``τ1 < t1'``, it came from ``P``, and likewise
``a2``; if ``τ1 < τ2 <= t1 + 1 <= τ1 + 1`` then ``a2`` is at ``Q`` at ``τ1``, with ``a1``; if
``τ1 = τ2`` they swap. It is taken only where neither cell is either agent's goal.
"""

from __future__ import annotations

from collections import deque

from baselines.arrival import FAR, Arrivals
from baselines.conflicts import EDGE, TARGET, VERTEX, Conflict
from baselines.env import Env
from baselines.mdd import PerAgent, mdd_levels
from baselines.treesearch import Child

__all__ = ["Corridor", "Corridors"]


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
    line : tuple of int
        ``e1, c_1 .. c_m, e2``.
    pos : dict of int to int
        Each cell's index in ``line``.
    """

    __slots__ = ("cells", "e1", "e2", "inside", "line", "pos")

    def __init__(self, cells: tuple[int, ...], e1: int, e2: int) -> None:
        self.cells = cells
        self.inside = frozenset(cells)
        self.e1 = e1
        self.e2 = e2
        self.line = (e1, *cells, e2)
        self.pos = {c: i for i, c in enumerate(self.line)}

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
        self._dist: dict[tuple[int, int, int], list[int]] = {}
        self.arrivals = Arrivals(env)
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

    def distance(self, target: int, without: int, edge: int = -1) -> list[int]:
        """Distances to ``target`` on the map without cell ``without`` (-1: none; ``without``
        = -1 removes nothing) and, for ``edge`` >= 0, without the edge ``target``-``edge``.
        Cached."""
        key = (target, without, edge)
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
                if dist[v] < 0 and v != without and not (u == target and v == edge):
                    dist[v] = du
                    queue.append(v)
        self._dist[key] = dist
        return dist

    def pseudo_edge(
        self, paths: PerAgent, cons: PerAgent, conflict: Conflict
    ) -> tuple[int, int] | None:
        """``(P, Q)`` where ``conflict`` is a pseudo-corridor's (see the module): its first
        agent goes from ``P`` to ``Q``, the second back, each move the only one of its
        level in its agent's MDD; else None. ``paths`` must be shortest paths for ``cons``
        (CBS), whose costs the MDDs are of."""
        t, kind, a, b, x, y = conflict
        if t < 1 or kind == TARGET:
            return None
        pa, pb = paths[a], paths[b]
        if kind == VERTEX:
            if len(pa) < t + 2 or len(pb) < t + 2:
                return None
            if pa[t - 1] != pb[t + 1] or pb[t - 1] != pa[t + 1] or pa[t - 1] == pa[t + 1]:
                return None
            P, Q = x, pa[t + 1]  # a: P at t, Q at t + 1; b: Q at t - 1, P at t
            times: tuple[int, ...] = (t - 1, t, t + 1)
        else:
            P, Q = x, y  # a: P at t - 1, Q at t; b the other way
            times = (t - 1, t)
        env = self.env
        goals = env.goals
        if {P, Q} & {goals[a], goals[b]}:
            return None
        for agent, path in ((a, pa), (b, pb)):
            levels = mdd_levels(env, agent, cons[agent], len(path) - 1)
            if levels is None or any(len(levels[s]) != 1 for s in times):
                return None
        return P, Q

    def pseudo_split(
        self, paths: PerAgent, cons: PerAgent, conflict: Conflict
    ) -> list[Child] | None:
        """The pseudo-corridor split of ``conflict`` (see the module), or None where it does
        not apply (:meth:`pseudo_edge`) or would leave a current path as it is."""
        edge = self.pseudo_edge(paths, cons, conflict)
        if edge is None:
            return None
        P, Q = edge
        a, b = conflict[2], conflict[3]
        env = self.env
        s1, s2 = env.starts[a], env.starts[b]
        earliest = self.arrivals.earliest
        t1 = earliest(s1, Q, cons[a], self.distance(Q, -1))
        t2 = earliest(s2, P, cons[b], self.distance(P, -1))
        t1b = earliest(s1, Q, cons[a], self.distance(Q, -1, edge=P), edge=P)
        t2b = earliest(s2, P, cons[b], self.distance(P, -1, edge=Q), edge=Q)
        b1 = min(t1b - 1, t2 + 1)
        b2 = min(t2b - 1, t1 + 1)
        return _range_split(env.cells, paths, cons, (a, Q, b1), (b, P, b2))

    def split(self, paths: PerAgent, cons: PerAgent, conflict: Conflict) -> list[Child] | None:
        """The corridor split of ``conflict`` (see the module), or None where it does not
        apply: not a vertex or swap conflict in a corridor, entries less than two steps
        apart, a start inside the segment, or a split that would leave a current path as it is."""
        t, kind, a, b, x, y = conflict
        if kind == TARGET:
            return None
        corridor = self.of.get(x)
        # look back from each agent's time in the conflict's corridor cell (a swap moves
        # a from x to y, b from y to x, arriving at t)
        ta = tb = t
        if corridor is not None and kind == EDGE:
            ta = t - 1
        elif kind == EDGE:
            corridor = self.of.get(y)
            tb = t - 1
        if corridor is None:
            return None
        env = self.env
        starts, goals = env.starts, env.goals
        ea = _entry(paths[a], ta, corridor, goals[b])
        eb = _entry(paths[b], tb, corridor, goals[a])
        if ea < 0 or eb < 0 or ea == eb:
            return None
        # a1 goes up the line from P to Q, a2 down from Q to P
        (p, a1), (q, a2) = sorted(((ea, a), (eb, b)))
        if q - p < 2:
            return None  # no interior: the cells next to P and Q need not have two neighbours
        pos, line = corridor.pos, corridor.line
        s1, s2 = starts[a1], starts[a2]
        if p < pos.get(s1, -1) < q or p < pos.get(s2, -1) < q:
            return None
        P, Q = line[p], line[q]
        k = q - p
        # the times at the far ends under the agents' constraints; the detour bounds below
        # are the map's (their argument drops a detour, which may meet a constraint)
        t1 = self.arrivals.earliest(s1, Q, cons[a1], self.distance(Q, -1))
        t2 = self.arrivals.earliest(s2, P, cons[a2], self.distance(P, -1))
        t1b = self.distance(Q, line[q - 1])[s1]
        t2b = self.distance(P, line[p + 1])[s2]
        b1 = min((t1b if t1b >= 0 else FAR) - 1, t2 + k)
        b2 = min((t2b if t2b >= 0 else FAR) - 1, t1 + k)
        return _range_split(env.cells, paths, cons, (a1, Q, b1), (a2, P, b2))


def _range_split(
    cells: int, paths: PerAgent, cons: PerAgent, *bars: tuple[int, int, int]
) -> list[Child] | None:
    """One child per ``(agent, cell, bound)`` of ``bars``, barring the agent from the cell at
    times ``0 .. bound``; None unless every agent's current path breaks its bar (else a child
    would repeat its parent)."""
    if any(cell not in paths[agent][: bound + 1] for agent, cell, bound in bars):
        return None
    return [
        (agent, {agent: cons[agent].with_range(cells, cell, bound)}) for agent, cell, bound in bars
    ]


def _entry(path: tuple[int, ...], t: int, corridor: Corridor, other_goal: int) -> int:
    """The index in ``corridor.line`` of the agent's entry (see the module): looking back
    from time ``t``, when it is in a cell of the corridor, through corridor cells to the first
    endpoint, its own start or ``other_goal``; -1 if it is not in the corridor at ``t``."""
    inside, pos = corridor.inside, corridor.pos
    s = min(t, len(path) - 1)
    if path[s] not in inside:
        return -1
    start = path[0]
    while s > 0 and path[s] in inside and path[s] != start and path[s] != other_goal:
        s -= 1
    # path[s] is on the line: moves from a corridor cell stay on it
    return pos[path[s]]
