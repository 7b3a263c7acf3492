"""Conflict-based search (CBS): optimal sum of costs, with the ICBS/CBSH improvements."""

from __future__ import annotations

import heapq
import itertools
import math
from collections.abc import Iterable, Mapping
from typing import Any

from baselines import native
from baselines.conflicts import TARGET, VERTEX, Conflict, ConflictTable, pair_key
from baselines.constraints import Constraints
from baselines.corridor import Corridors
from baselines.env import Env
from baselines.mdd import (
    CARDINAL,
    classify,
    classify_all,
    dependent,
    mdd_levels,
    min_vertex_cover,
    min_weighted_vertex_cover,
)
from baselines.rectangle import Rectangles
from baselines.spacetime import Counters, plan_path
from baselines.treesearch import (
    Child,
    Root,
    Run,
    Tree,
    TreeSearch,
    kept_conflicts,
    replanned_conflicts,
    split,
    target_passers,
)
from mapfbench.parameters import check_choice, check_flag

__all__ = ["CBS", "HEURISTICS", "Child", "PairSolver", "split", "split_order"]

HEURISTICS = ("none", "cg", "dg", "wdg")
"""High-level heuristics: none, cardinal conflict graph, dependency graph, weighted DG."""

INFEASIBLE = math.inf


def split_order(
    cls: int, conflict: Conflict, corridor_of: Mapping[int, object]
) -> tuple[int, int, Conflict]:
    """The key by which a CBS split takes the least conflict: the best class ``cls``
    (:func:`~baselines.mdd.classify`) first, then, within a class, the splits that resolve
    most at once: target conflicts, then those in corridors (``corridor_of``: the corridor
    cells, empty without corridor reasoning), then the earliest, then the lowest agents.

    Measured on the high level: random-32-32-20 k=30 45 -> 11 expansions, room-32-32-4
    k=30 112 -> 53 against the earliest conflict of the best class.

    Examples
    --------
    >>> vertex, target = (3, 0, 1, 2, 40, -1), (5, TARGET, 1, 2, 41, -1)
    >>> min([vertex, target], key=lambda c: split_order(1, c, {}))[1] == TARGET
    True
    >>> min([vertex, target], key=lambda c: split_order(2 if c is vertex else 1, c, {}))[0]
    3
    """
    if conflict[1] == TARGET:
        kind = 0
    elif conflict[4] in corridor_of or conflict[5] in corridor_of:
        kind = 1
    else:
        kind = 2
    return (-cls, kind, conflict)


class PairSolver:
    """Pairwise costs for the DG and WDG heuristics, cached per pair of constraint sets.

    ``delta(a, b)`` is how much more than their two current (optimal) paths agents ``a``
    and ``b`` need to avoid each other under their constraints: 0 when their MDDs hold a
    conflict-free pair of paths, else (WDG) the optimum of a two-agent CBS, or its lower
    bound when it stops after ``node_limit`` expansions, or (DG) 1.
    """

    def __init__(
        self,
        env: Env,
        counters: Counters,
        *,
        weighted: bool,
        node_limit: int = 32,
        corridors: Corridors | None = None,
    ):
        self.env = env
        self.counters = counters
        self.weighted = weighted
        self.node_limit = node_limit
        self.corridors = corridors
        """Corridor reasoning for the two-agent splits too, when given."""
        self.cache: dict[tuple[Constraints, Constraints], float] = {}
        """``delta`` of each pair of constraint sets asked so far."""
        self._cat = ConflictTable(env)

    def delta(
        self,
        a: int,
        b: int,
        path_a: tuple[int, ...],
        path_b: tuple[int, ...],
        cons_a: Constraints,
        cons_b: Constraints,
        cardinal: bool,
        deadline: float | None,
    ) -> float:
        key = (cons_a, cons_b)
        hit = self.cache.get(key)
        if hit is not None:
            return hit
        env = self.env
        d: float
        if not cardinal:
            la = mdd_levels(env, a, cons_a, len(path_a) - 1)
            lb = mdd_levels(env, b, cons_b, len(path_b) - 1)
            assert la is not None and lb is not None
            if not dependent(env, a, la, cons_a, b, lb, cons_b):
                self.cache[key] = 0
                return 0
        if self.weighted:
            paths = _PairView({a: path_a, b: path_b})
            d = self._pair_cbs(a, b, paths, _PairView({a: cons_a, b: cons_b}), deadline)
        else:
            d = 1
        self.cache[key] = d
        return d

    def _pair_cbs(
        self, a: int, b: int, paths: _PairView, cons: _PairView, deadline: float | None
    ) -> float:
        """Extra cost of the two-agent problem from ``paths`` under ``cons``: exact, or a
        lower bound (at least 1)."""
        try:
            env = self.env
            cat = self._cat
            corridor_of = self.corridors.of if self.corridors is not None else {}
            base = len(paths[a]) + len(paths[b]) - 2
            tie = itertools.count()
            heap: list[tuple[int, int, _PairNode]] = [(base, next(tie), (paths, cons, base))]
            expansions = 0
            while heap:
                f, _, (paths, cons, cost) = heapq.heappop(heap)
                cat.set(a, paths[a])
                cat.set(b, paths[b])
                conflicts = cat.detect(a)
                if not conflicts:
                    return cost - base
                if expansions >= self.node_limit:
                    return max(1, f - base)
                expansions += 1
                best = min(
                    conflicts,
                    key=lambda c: split_order(classify(env, paths, cons, c), c, corridor_of),
                )
                kids = None
                if self.corridors is not None:
                    kids = self.corridors.split(paths, cons, best)
                    kids = kids or self.corridors.pseudo_split(paths, cons, best)
                for agent, changed in kids or split(env, cons, best):
                    other = b if agent == a else a
                    new_cons = changed[agent]
                    cat.remove(agent)
                    r = plan_path(
                        env,
                        agent,
                        new_cons,
                        cat=cat,
                        lower=len(paths[agent]) - 1,
                        deadline=deadline,
                        counters=self.counters,
                    )
                    cat.add(agent, paths[agent])
                    if r is None:
                        continue
                    kid_paths = _PairView({agent: r[0], other: paths[other]})
                    kid_cons = _PairView({agent: new_cons, other: changed.get(other, cons[other])})
                    c2 = cost - (len(paths[agent]) - 1) + (len(r[0]) - 1)
                    heapq.heappush(heap, (max(c2, f), next(tie), (kid_paths, kid_cons, c2)))
            return INFEASIBLE
        finally:
            # the table is this solver's own: empty it for the next pair
            self._cat.remove(a)
            self._cat.remove(b)


class _PairView(dict[int, Any]):
    """A ``{agent: value}`` dict, indexable like the per-agent lists of a CT node."""


_PairNode = tuple[_PairView, _PairView, int]
"""A node of the two-agent CBS: paths, constraints, cost."""


class _Node:
    """A constraint-tree node."""

    __slots__ = ("conflicts", "cons", "cost", "depth", "h", "h_done", "paths", "prio", "rects")

    def __init__(
        self,
        paths: list[tuple[int, ...]],
        cons: list[Constraints],
        cost: int,
        conflicts: list[Conflict],
        depth: int,
    ) -> None:
        self.paths = paths
        self.cons = cons
        self.cost = cost
        self.conflicts = conflicts
        self.depth = depth
        self.h: float = 0
        self.h_done = False
        self.prio: dict[Conflict, int] | None = None
        self.rects: dict[Conflict, list[Child]] = {}
        """The rectangle split of each conflict that has one (rectangle reasoning)."""


class CBS(TreeSearch):
    """Optimal conflict-based search (Sharon et al. 2015), sum of costs.

    The high level best-first searches the constraint tree on ``cost + h``; each node
    splits on one conflict (vertex, swap, or target in ``stay`` mode) into two children
    that constrain one agent each. Improvements that pay on grids:

    - *prioritizing conflicts* (ICBS, Boyarski et al. 2015): MDDs classify each conflict
      as cardinal, semi-cardinal or not; the split takes the best class, then target
      conflicts, then conflicts in a corridor (as CBSH2-RTC orders its conflict types),
      then the earliest conflict, then the lowest agents (a deterministic order);
    - *bypass*: a child with the parent's cost and fewer conflicts replaces the
      parent's path instead of being added to the tree;
    - admissible high-level heuristics (Felner et al. 2018; Li et al. 2019): ``cg``, the
      minimum vertex cover of the cardinal conflict graph; ``dg``, the same over pairs
      whose MDDs admit no conflict-free pair of paths; ``wdg``, the edge-weighted cover
      with each pair's extra cost from a two-agent CBS (the default; its catches
      rectangle-like symmetric conflicts that otherwise need thousands of splits).

    The low level is space-time A* that breaks ties by fewer conflicts with the other
    paths. Paths never exceed ``problem.max_steps``; exhausting the tree proves there is
    no plan within that limit (``NoSolution``). Tiny unsolvable instances are proved so
    up front; others end at the deadline.

    Parameters
    ----------
    bypass : bool, default True
    prioritize : bool, default True
        Classify conflicts with MDDs and split on cardinal ones first.
    heuristic : {"wdg", "dg", "cg", "none"}, default "wdg"
        High-level heuristic (all but ``none`` classify conflicts).
    corridor : bool, default True
        Corridor reasoning (:mod:`baselines.corridor`): two agents meeting head-on in a
        corridor split once on when each may reach the other's entry (an end, its start
        or the other's goal), instead of once per time step; also in the WDG's two-agent
        searches. Counted in ``corridors``. With it, pseudo-corridors (CBSH2-RTC's): two
        agents that must pass one edge in opposite directions at once, each move the only
        one of its MDD level, split the same way on that edge, and such conflicts are
        taken with the corridor ones. Counted in ``pseudo_corridors``.
    rectangle : bool, default False
        Rectangle reasoning (:mod:`baselines.rectangle`): a non-cardinal vertex conflict
        between two agents crossing an open box on shortest paths splits on two barriers
        (each agent barred from the box's far side at the times it would get there) and
        takes the class of that split. Counted in ``rectangles``. Off by default: on the
        measured instances it fires rarely and saves no expansions (docs/baselines.md).

    Examples
    --------
    Two agents swap ends of a corridor with a side pocket at one end: one corridor split
    decides who goes first.

    >>> from tests.baselines.instances import problem_of
    >>> problem = problem_of(
    ...     ["......", "@@.@@@"], [(0, 0), (0, 5)], [(0, 5), (0, 0)], max_steps=30
    ... )
    >>> solver = CBS()
    >>> sum(len(p) - 1 for p in solver.plan(problem))
    12
    >>> solver.stats()["corridors"] >= 1
    True
    """

    label = "CBS"
    extra_stats = ("corridors", "pseudo_corridors", "rectangles")

    def __init__(
        self,
        *,
        bypass: bool = True,
        prioritize: bool = True,
        heuristic: str = "wdg",
        corridor: bool = True,
        rectangle: bool = False,
    ) -> None:
        self.heuristic = check_choice(
            "heuristic", heuristic, HEURISTICS, meaning="CBS's high-level heuristics"
        )
        self.bypass = check_flag("bypass", bypass)
        self.prioritize = check_flag("prioritize", prioritize) or heuristic != "none"
        self.corridor = check_flag("corridor", corridor)
        self.rectangle = check_flag("rectangle", rectangle)

    def tree(self, run: Run, root: Root) -> _Search:
        return _Search(self, run, root)


class _Search(Tree[_Node]):
    """One CBS run: OPEN on ``cost + h`` (then fewer conflicts), lazily evaluated ``h``."""

    planner: CBS

    def __init__(self, planner: CBS, run: Run, root: Root) -> None:
        super().__init__(planner, run)
        self.corridors = Corridors(run.env) if planner.corridor else None
        self.rectangles = Rectangles(run.env) if planner.rectangle else None
        # each rectangle's split and class per pair of constraint sets (the nodes below the
        # one that found it share them)
        self.pairs = (
            PairSolver(
                run.env,
                run.counters,
                weighted=planner.heuristic == "wdg",
                corridors=self.corridors,
            )
            if planner.heuristic in ("dg", "wdg")
            else None
        )
        self.tie = itertools.count()
        self.open: list[tuple[float, int, int, _Node]] = []
        self.f: float = 0  # the key the last popped node had in OPEN
        self._push(_Node(root.paths, root.cons, root.cost, root.conflicts, 0))
        self.stats["hl_generated"] = 1

    def _push(self, node: _Node) -> None:
        heapq.heappush(self.open, (node.cost + node.h, len(node.conflicts), next(self.tie), node))

    def pop(self) -> _Node | None:
        if not self.open:
            return None
        self.f, _, _, node = heapq.heappop(self.open)
        return node

    def ready(self, node: _Node) -> bool:
        self.cat.sync(node.paths)
        if self.planner.prioritize:
            self._classify(node)
        if self.planner.heuristic != "none" and not node.h_done:
            node.h = max(node.h, self._heuristic(node))
            node.h_done = True
            if node.h == INFEASIBLE:
                return False  # some pair cannot be solved within the horizon
            if node.cost + node.h > self.f:
                self._push(node)
                return False
        return True

    def push_kids(self, node: _Node, kids: list[_Node]) -> None:
        for child in kids:
            self.stats["hl_generated"] += 1
            # pathmax: a child is at least as expensive as its parent's estimate
            child.h = max(0, node.cost + node.h - child.cost)
            self._push(child)

    def paths(self, node: _Node) -> list[tuple[int, ...]]:
        return node.paths

    def _classify(self, node: _Node) -> None:
        prio = node.prio if node.prio is not None else {}
        fresh = (
            [c for c in node.conflicts if c[1] == VERTEX and c not in prio]
            if self.rectangles
            else ()
        )
        classify_all(self.env, node.paths, node.cons, node.conflicts, prio)
        node.prio = prio
        for c in fresh:
            if prio[c] != CARDINAL:
                self._rectangle(node, c)

    def _rectangle(self, node: _Node, conflict: Conflict) -> None:
        """Record the rectangle split of ``conflict`` in ``node`` where one applies and is
        of no lower class than the plain split; the conflict then takes its class."""
        assert self.rectangles is not None and node.prio is not None
        corridor_of = self.corridors.of if self.corridors is not None else {}
        if conflict[4] in corridor_of:
            return  # the corridor split's case
        found = self.rectangles.find(node.paths, conflict)
        if found is None:
            return
        kids, cls = self.rectangles.split(found, node.paths, node.cons)
        if cls >= node.prio[conflict]:
            node.rects[conflict] = kids
            node.prio[conflict] = cls

    def _heuristic(self, node: _Node) -> float:
        assert node.prio is not None
        prio = node.prio
        solver = self.pairs
        compiled = native.core()
        found: Iterable[tuple[int, int, Any]]
        if compiled is not None:  # the loops over conflicts and cached pairs in C++
            if solver is None:
                cg = compiled.conflict_pairs(node.conflicts, prio, node.cons, None, None)
                return min_vertex_cover({(a, b) for a, b, card in cg if card})

            def miss(a: int, b: int, card: bool) -> float:
                return self._delta(node, a, b, card)

            found = compiled.conflict_pairs(node.conflicts, prio, node.cons, solver.cache, miss)
        else:
            pairs: dict[tuple[int, int], bool] = {}
            for c in node.conflicts:
                key = pair_key(c)
                pairs[key] = pairs.get(key, False) or prio[c] == CARDINAL
            if solver is None:
                return min_vertex_cover({p for p, card in pairs.items() if card})
            found = ((a, b, self._delta(node, a, b, card)) for (a, b), card in pairs.items())
        weights: dict[tuple[int, int], int] = {}
        for a, b, d in found:
            if d == INFEASIBLE:
                return INFEASIBLE
            if d > 0:
                weights[(a, b)] = int(d)
        if self.planner.heuristic == "dg":
            return min_vertex_cover(set(weights))
        return min_weighted_vertex_cover(weights)

    def _delta(self, node: _Node, a: int, b: int, cardinal: bool) -> float:
        """The pair solver's extra cost of agents ``a`` and ``b`` in ``node``."""
        assert self.pairs is not None
        paths, cons = node.paths, node.cons
        return self.pairs.delta(a, b, paths[a], paths[b], cons[a], cons[b], cardinal, self.deadline)

    def _choose(self, node: _Node) -> Conflict:
        if node.prio is None:
            return min(node.conflicts)
        prio = node.prio
        corridors = self.corridors
        if corridors is None:
            return min(node.conflicts, key=lambda c: split_order(prio[c], c, {}))
        best, best_key = node.conflicts[0], None
        for c in node.conflicts:
            key = split_order(prio[c], c, corridors.of)
            if best_key is not None and (key[0], min(key[1], 1), c) >= best_key:
                continue  # not better even as a pseudo-corridor
            # pseudo-corridors sort with the corridors (CBSH2-RTC's order)
            if key[1] == 2 and corridors.pseudo_edge(node.paths, node.cons, c) is not None:
                key = (key[0], 1, c)
            if best_key is None or key < best_key:
                best, best_key = c, key
        return best

    def expand(self, node: _Node) -> list[_Node] | None:
        """The children; None when a bypass made ``node`` conflict-free, none when a
        bypass raised its heuristic (``node`` then goes back to OPEN)."""
        while True:
            conflict = self._choose(node)
            kids: list[_Node] = []
            for agent, changed in self._split(node, conflict):
                other = conflict[3] if agent == conflict[2] else conflict[2]
                child = self._child(node, agent, changed, other)
                if child is not None:
                    kids.append(child)
            if self.planner.bypass:
                best = None
                for child in kids:
                    if (
                        child.cost == node.cost
                        and len(child.conflicts) < len(node.conflicts)
                        and (best is None or len(child.conflicts) < len(best.conflicts))
                    ):
                        best = child
                if best is not None:
                    self.stats["bypasses"] += 1
                    # The child's path satisfies the parent's constraints too (a superset).
                    node.paths = best.paths
                    node.conflicts = best.conflicts
                    if node.prio is not None:
                        live = set(node.conflicts)
                        node.prio = {c: p for c, p in node.prio.items() if c in live}
                    self.cat.sync(node.paths)
                    if not node.conflicts:
                        return None
                    if self.planner.prioritize:
                        self._classify(node)
                    if self.planner.heuristic != "none":
                        h = self._heuristic(node)
                        if h > node.h:
                            node.h = h
                            if h != INFEASIBLE:
                                self._push(node)
                            return []
                    continue
            return kids

    def _split(self, node: _Node, conflict: Conflict) -> list[Child]:
        """The rectangle or corridor split of ``conflict`` where one applies, else the plain
        one."""
        kids = node.rects.get(conflict)
        if kids is not None:
            self.stats["rectangles"] += 1
            return kids
        if self.corridors is not None:
            kids = self.corridors.split(node.paths, node.cons, conflict)
            if kids is not None:
                self.stats["corridors"] += 1
                return kids
            kids = self.corridors.pseudo_split(node.paths, node.cons, conflict)
            if kids is not None:
                self.stats["pseudo_corridors"] += 1
                return kids
        passers = target_passers(node.paths, conflict) if conflict[1] == TARGET else ()
        return split(self.env, node.cons, conflict, passers)

    def _child(
        self, node: _Node, agent: int, changed: dict[int, Constraints], other: int
    ) -> _Node | None:
        """The child that replans ``agent`` (split from ``other``) under ``changed``, and a
        target split's passers (the other agents in ``changed``) after it."""
        r = self.replan(node.paths, agent, changed[agent], len(node.paths[agent]) - 1)
        if r is None:
            return None
        old, path, _ = r
        paths = node.paths.copy()
        paths[agent] = path
        cons = node.cons.copy()
        for i, c in changed.items():
            cons[i] = c
        cost = node.cost - (len(old) - 1) + (len(path) - 1)
        passers = [i for i in changed if i != agent and i != other]
        if not passers:
            kept = kept_conflicts(node.conflicts, agent, self.cat.detect(agent))
            return _Node(paths, cons, cost, kept, node.depth + 1)
        for i in passers:
            r = self.replan(paths, i, changed[i], len(paths[i]) - 1)
            if r is None:
                return None
            paths[i] = r[1]
            cost += len(r[1]) - len(r[0])
        kept = replanned_conflicts(node.conflicts, [agent, *passers], self.cat)
        return _Node(paths, cons, cost, kept, node.depth + 1)
