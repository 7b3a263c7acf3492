"""LaCAM*: lazy constraints over configurations with PIBT as the generator (Okumura 2023)."""

from __future__ import annotations

import math
import sys
import time
from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from baselines.env import path_ends, trimmed_paths
from baselines.pibt import PIBTCore
from mapfbench.errors import SolverError
from mapfbench.grid import Position
from mapfbench.parameters import check_flag, check_seed
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution, Planner

__all__ = ["ConstrainedPIBT", "LaCAM"]

Config = tuple[int, ...]
"""One cell id per agent."""

_Found = tuple[np.ndarray | None, np.ndarray | None, float | None, int, int, bool, int]
"""A search's outcome: the final plan's configurations (T, agents) and the first's (None
if none was found), the ``time.perf_counter()`` reading when the first was found, the
configurations explored, the constraint nodes built, whether the search was exhausted
(its stack emptied) and the final plan's loss (0 if none)."""


class ConstrainedPIBT(PIBTCore):
    """PIBT as LaCAM's configuration generator: one step from a configuration, with some
    agents' next cells fixed by low-level constraints.

    The agents' order is given per call (each high-level node has its own priorities); the
    counters, the swap flag and the seeded tie-breaking stream are :class:`PIBTCore`'s.
    Without constraints the step is PIBT's own rule (:meth:`PIBTCore.step`).
    """

    def generate(
        self,
        cur: Config,
        order: Sequence[int] | np.ndarray,
        who: Sequence[int],
        where: Sequence[int],
    ) -> Config | None:
        """The next configuration from ``cur`` with agent ``who[k]`` on ``where[k]``, the
        others deciding in ``order`` (decreasing priority), or None when the constraints
        collide or an agent is left without a cell.

        The step's tie-breakers are drawn on every call, so the stream does not depend on
        which constraints collide.
        """
        n = len(cur)
        tie_draws = self._rng.random((n, 5))
        if self._compiled is not None:
            graph = self._graph
            found: Config | None = self._compiled.pibt_generate(
                graph, self._dist, cur, order, self.goals, who, where, tie_draws, self.swap
            )
            self._count_compiled()
            return found
        nxt = [-1] * n
        order = [int(i) for i in order]
        occ_next: dict[int, int] = {}
        for i, v in zip(who, where, strict=True):
            if v in occ_next:
                return None  # two constrained agents on one cell
            nxt[i] = v
            occ_next[v] = i
        occ_now = {c: i for i, c in enumerate(cur)}
        for i, v in zip(who, where, strict=True):
            j = occ_now.get(v)
            if j is not None and j != i and nxt[j] == cur[i]:
                return None  # a constrained swap
        self.steps += 1
        tie = tie_draws.tolist()
        now, none = list(cur), set[int]()
        limit = sys.getrecursionlimit()
        sys.setrecursionlimit(max(limit, n + 1000))
        try:
            for i in order:
                if nxt[i] < 0 and not self._pibt(i, now, nxt, occ_now, occ_next, none, tie):
                    return None  # its own cell was taken by a constrained agent
        finally:
            sys.setrecursionlimit(limit)
        return tuple(nxt)


@dataclass(eq=False)
class _Low:
    """A low-level constraint node: agent ``who[k]`` must go to ``where[k]``."""

    who: tuple[int, ...] = ()
    where: tuple[int, ...] = ()


@dataclass(eq=False)
class _High:
    """A high-level node: a configuration, its best known parent and cost, its lazily
    expanded constraint tree, its priorities and the order constraints fix agents in, and
    its known successors with the loss of the edge to each."""

    config: Config
    parent: _High | None
    g: int
    h: int
    priority: np.ndarray
    """float64, one per agent."""
    order: np.ndarray
    """int32, the agents by decreasing priority."""
    tree: deque[_Low] = field(default_factory=lambda: deque([_Low()]))
    neighbors: list[tuple[_High, int]] = field(default_factory=list)


class LaCAM(Planner):
    """LaCAM* (Okumura, AAAI 2023 and IJCAI 2023): depth-first search over configurations.

    Each high-level node holds a configuration and a queue of low-level constraint nodes,
    built lazily breadth-first, one agent at a time in the node's priority order; each
    constraint node fixes some agents' next cells and PIBT (:class:`ConstrainedPIBT`)
    fills in the others, giving one successor. A node's priorities are PIBT's, carried
    from its parent: an agent's grows by one unless it stands on its goal in the node's
    configuration, where it drops to its fractional part (the root's are PIBT's seeded
    tie-breakers). Configurations are kept in an explored table. LaCAM (``star = false``)
    stops at the first goal configuration; LaCAM* goes on, rewiring known configurations
    when a cheaper way to one is found (label-correcting propagation to their successors,
    in FIFO order) and pruning nodes whose ``g + h`` is not below the incumbent, until the
    deadline or until the search is exhausted: then the plan is optimal (``stat_optimal``).
    Both are complete: an exhausted search with no goal raises :class:`NoSolution`.

    The cost is LaCAM*'s sum of losses: an agent pays one per step unless it stays on
    its goal; it equals the sum of costs of classic MAPF (``at_goal = "stay"``, last
    arrival) except where an agent leaves its goal and comes back, so the first and
    final costs reported (``stat_first_cost``, ``stat_final_cost``) are the plans' sum
    of costs and the search's own optimum is that of losses. ``h`` is the sum of the
    agents' static distances. ``at_goal = "disappear"`` is not supported (refused).
    The plan is not cut at ``max_steps``: a longer one makes the run fail, not invalid.

    The search loop runs in the compiled core when it is built (``lacam_search``,
    ``src/core/lacam.cpp``, calling this run's numpy Generator for the same draws in the
    same order); :meth:`_search` is its Python reference (:mod:`baselines.native`).

    Parameters
    ----------
    seed : int, default 0
        Mixed into the instance's solver stream (PIBT's priorities and ties, successor order).
    star : bool, default True
        LaCAM* (search on to the deadline for cheaper plans) or plain LaCAM (first plan).
    swap : bool, default True
        The generator uses the swap technique of the LaCAM* paper (IJCAI 2023; see
        :meth:`baselines.pibt.PIBTCore.step`); false is PIBT's AIJ 2022 rule, as in the
        AAAI 2023 paper. The search stays complete either way.

    Examples
    --------
    >>> from mapfbench.grid import Grid
    >>> import numpy as np
    >>> corridor = Grid(np.array([[False] * 5, [True, True, False, True, True]]))
    >>> ends = np.array([[0, 0], [0, 4]])
    >>> problem = Problem(corridor, ends, ends[::-1], max_steps=20, at_goal="stay")
    >>> solver = LaCAM()
    >>> [len(p) - 1 for p in solver.plan(problem)], solver.stats()["optimal"]
    ([6, 5], 1)
    """

    def __init__(self, *, seed: int = 0, star: bool = True, swap: bool = True) -> None:
        self.seed = check_seed(seed)
        self.star = check_flag("star", star)
        self.swap = check_flag("swap", swap)
        self._stats: dict[str, float | int] = {}

    def plan(self, problem: Problem, deadline: float | None = None) -> list[list[Position]]:
        """The best plan found by the deadline (the optimum if the search is exhausted).

        Raises
        ------
        NoSolution
            If the search is exhausted without reaching the goal configuration.
        TimeoutError
            If ``deadline`` passes before any plan is found.
        SolverError
            For ``at_goal = "disappear"``.
        """
        if problem.at_goal != "stay":
            raise SolverError('lacam: at_goal = "disappear" is not supported (only "stay")')
        began = time.perf_counter()
        if problem.num_agents == 0:
            self._stats = {"first_solution_s": 0.0, "first_cost": 0, "final_cost": 0, "optimal": 1}
            return []
        core = ConstrainedPIBT(problem, self.seed, swap=self.swap)
        grid = problem.grid
        n = problem.num_agents
        goals: Config = tuple(core.goals)
        start: Config = tuple(
            int(c) for c in problem.starts[:, 0] * grid.width + problem.starts[:, 1]
        )
        at_start = core._dist[np.arange(n), start]
        self._stats = {"high_nodes": 0, "low_nodes": 0, "optimal": 0}
        if len(set(goals)) < n:
            raise NoSolution("lacam: two agents share the goal cell (stay mode)")
        if (at_start > grid.size).any():
            raise NoSolution("lacam: an agent's goal is not reachable from its start")
        pri0 = core.priority.copy()
        if core._compiled is not None:
            found: _Found = core._compiled.lacam_search(
                core._graph, core._dist, goals, start, pri0, core._rng, self.star, self.swap,
                time.perf_counter, deadline,
            )  # fmt: skip
            core._count_compiled()
        else:
            found = self._search(core, start, pri0, deadline)
        best, first, first_at, high_nodes, low_nodes, empty, final_loss = found
        exhausted = empty or (not self.star and best is not None)
        self._stats.update(
            high_nodes=high_nodes, low_nodes=low_nodes, **core.stats(), optimal=int(empty)
        )
        if best is None:
            if exhausted:
                raise NoSolution("lacam: search exhausted, no joint plan reaches every goal")
            raise TimeoutError("lacam: deadline passed before a plan was found")
        assert first is not None and first_at is not None
        self._stats.update(
            first_solution_s=first_at - began,
            first_cost=_soc(first),
            final_cost=_soc(best),
            final_loss=final_loss,
        )
        return trimmed_paths(best, grid.width)

    def _search(
        self, core: ConstrainedPIBT, start: Config, pri0: np.ndarray, deadline: float | None
    ) -> _Found:
        """The search loop, the Python reference of the compiled ``lacam_search``
        (``src/core/lacam.cpp``): see :data:`_Found`."""
        n = len(start)
        goals: Config = tuple(core.goals)
        rng, nbrs = core._rng, core._nbrs
        dist = core._dist.tolist()

        def loss(a: Config, b: Config) -> int:
            return sum(not (a[i] == goals[i] == b[i]) for i in range(n))

        def child(node: _High, c: Config) -> tuple[int, int, np.ndarray, np.ndarray]:
            """The edge's loss, ``h``, the priorities and the order of ``c`` after ``node``."""
            pri = [
                p - math.floor(p) if c[i] == goals[i] else p + 1.0
                for i, p in enumerate(node.priority.tolist())
            ]
            return loss(node.config, c), _h(dist, c), np.array(pri), _order(pri)

        root = _High(start, None, 0, _h(dist, start), pri0, _order(pri0.tolist()))
        explored: dict[Config, _High] = {start: root}
        stack = [root]
        best: _High | None = None
        first: tuple[np.ndarray, float] | None = None
        low_nodes = 0
        while stack:
            if deadline is not None and time.perf_counter() > deadline:
                break
            node = stack[-1]
            if best is not None and node.g + node.h >= best.g:
                stack.pop()
                continue
            if best is None and node.config == goals:
                best = node
                first = (_visits(node), time.perf_counter())
                if not self.star:
                    break
                continue
            if not node.tree:
                stack.pop()
                continue
            low = node.tree.popleft()
            depth = len(low.who)
            if depth < n:
                i = int(node.order[depth])
                here = node.config[i]
                cells = [here, *nbrs[here]]
                for k in rng.permutation(len(cells)).tolist():
                    node.tree.append(_Low((*low.who, i), (*low.where, cells[k])))
                    low_nodes += 1
            nxt = core.generate(node.config, node.order, low.who, low.where)
            if nxt is None:
                continue
            known = explored.get(nxt)
            if known is not None:
                # a node whose cost fell may have been pruned: search on from it again
                for again in (*_rewire(node, known, loss(node.config, nxt)), known):
                    if again.tree and (best is None or again.g + again.h < best.g):
                        stack.append(again)
                continue
            edge, h, pri, order = child(node, nxt)
            kid = _High(nxt, node, node.g + edge, h, pri, order)
            node.neighbors.append((kid, edge))
            explored[nxt] = kid
            if best is None or kid.g + kid.h < best.g:
                stack.append(kid)
        if best is None:
            return None, None, None, len(explored), low_nodes, not stack, 0
        assert first is not None
        return _visits(best), *first, len(explored), low_nodes, not stack, best.g

    def stats(self) -> dict[str, float | int]:
        """``first_solution_s``, ``first_cost`` and ``final_cost`` (sums of costs),
        ``final_loss`` (the search's own cost of the final plan), ``optimal`` (1 if the
        search was exhausted), ``high_nodes`` (configurations explored), ``low_nodes``
        (constraint nodes built) and PIBT's counters."""
        return dict(self._stats)


def _h(dist: list[list[int]], c: Config) -> int:
    """The sum of the agents' static distances from ``c`` to their goals."""
    return sum(d[v] for d, v in zip(dist, c, strict=True))


def _order(priority: list[float]) -> np.ndarray:
    """The agents in decreasing priority, ties by index (int32)."""
    return np.array(sorted(range(len(priority)), key=lambda i: -priority[i]), dtype=np.int32)


def _rewire(frm: _High, to: _High, cost: int) -> list[_High]:
    """Add the edge ``frm -> to`` of loss ``cost`` and propagate any cheaper cost to ``to``
    and beyond; the nodes whose cost fell."""
    frm.neighbors.append((to, cost))
    queue = deque([frm])
    cheaper = []
    while queue:
        a = queue.popleft()
        for b, edge in a.neighbors:
            g = a.g + edge
            if g < b.g:
                b.g = g
                b.parent = a
                queue.append(b)
                cheaper.append(b)
    return cheaper


def _visits(node: _High) -> np.ndarray:
    """The configurations from the start to ``node`` along the best parents, (T, agents)."""
    out: list[Config] = []
    cur: _High | None = node
    while cur is not None:
        out.append(cur.config)
        cur = cur.parent
    return np.array(out[::-1], dtype=np.int64)


def _soc(visits: np.ndarray) -> int:
    """The sum of costs (last arrivals) of the plan visiting ``visits`` (T, agents)."""
    return int((path_ends(visits) - 1).sum())
