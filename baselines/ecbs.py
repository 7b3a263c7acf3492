"""Enhanced CBS (ECBS): bounded-suboptimal sum of costs, with EECBS's explicit estimation."""

from __future__ import annotations

import heapq
import itertools
import math

from baselines.cbs import PairSolver, split_order
from baselines.conflicts import TARGET, VERTEX, Conflict, pair_key
from baselines.constraints import Constraints
from baselines.corridor import Corridors
from baselines.focal_list import FocalList
from baselines.mdd import (
    classify,
    dependent,
    mdd_levels,
    min_vertex_cover,
    min_weighted_vertex_cover,
)
from baselines.rectangle import Rectangles
from baselines.spacetime import plan_path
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
from mapfbench.parameters import check_choice, check_flag, check_float

__all__ = ["ECBS", "HEURISTICS"]

HEURISTICS = ("wdg", "dg", "none")
"""Lower-bound heuristics of a CLEANUP node: weighted dependency graph, dependency graph, none."""

_EPS = 1e-9
FLEX_STEPS = 2
"""Most extra steps a flexed path may take over the path found without flex."""
FLEX_STREAK = 3
"""Consecutive splits on one pair of agents after which their kids may use flex."""


Entry = tuple[tuple[int, ...], Constraints, int]
"""An agent's (path, constraints, f_min) in a CT node."""


class _Node:
    """A constraint-tree node of ECBS, stored as the agents that differ from its parent."""

    __slots__ = (
        "closed",
        "conflicts",
        "cost",
        "delta",
        "depth",
        "fhat",
        "h_done",
        "in_focal",
        "lb",
        "pair",
        "parent",
        "streak",
    )

    def __init__(
        self,
        delta: dict[int, Entry],
        cost: int,
        lb: int,
        conflicts: list[Conflict],
        parent: _Node | None,
    ) -> None:
        self.delta = delta
        self.cost = cost
        self.lb = lb
        self.conflicts = conflicts
        self.parent = parent
        self.depth: int = 0 if parent is None else parent.depth + 1
        self.fhat = cost
        self.closed = False
        self.h_done = False
        self.in_focal = False
        self.pair = (-1, -1)  # the agents of the conflict whose split made this node
        self.streak = 0  # consecutive splits on that pair down to this node


class _View:
    """The full per-agent lists of one node, rebuilt from the deltas on its tree path."""

    __slots__ = ("cons", "fmins", "node", "paths")

    def __init__(self, node: _Node, n: int) -> None:
        chain = []
        x: _Node | None = node
        while x is not None:
            chain.append(x)
            x = x.parent
        paths: list[tuple[int, ...]] = [()] * n
        cons: list[Constraints] = [None] * n  # type: ignore[list-item]
        fmins = [0] * n
        for x in reversed(chain):
            for i, (p, c, f) in x.delta.items():
                paths[i] = p
                cons[i] = c
                fmins[i] = f
        self.node = node
        self.paths = paths
        self.cons = cons
        self.fmins = fmins

    def set(self, i: int, path: tuple[int, ...], cons: Constraints, fmin: int) -> None:
        """Change agent ``i`` in the view and record it in the node's delta."""
        self.paths[i] = path
        self.cons[i] = cons
        self.fmins[i] = fmin
        self.node.delta[i] = (path, cons, fmin)


class ECBS(TreeSearch):
    """Bounded-suboptimal CBS (Barer et al. 2014) with the high level of EECBS (Li, Ruml
    and Koenig 2021): the returned sum of costs is at most ``w`` times the optimum.

    Low level: focal space-time A* that keeps, among nodes with ``f <= w * f_min``, the
    one with the fewest conflicts with the other agents' paths; it returns the path and
    its ``f_min``, a lower bound on the agent's cost under its constraints.

    High level: every node's lower bound is ``LB(N) = sum of its agents' f_min``; the
    search's lower bound ``LB`` is the least ``LB(N)`` over unexpanded nodes (CLEANUP),
    and only nodes whose *cost* is at most ``w * LB`` may be expanded (not ``w`` times
    the cheapest node's cost, the deviation of libMultiRobotPlanning's issue #35).

    - ``explicit=False`` is plain ECBS: FOCAL holds the nodes with cost ``<= w * LB``,
      ordered by number of conflicts.
    - ``explicit=True`` (default) is explicit estimation search (EES) as in EECBS: OPEN
      orders nodes by ``f^ = cost + estimated cost to resolve the conflicts`` (the
      estimate learned online from the cost and conflict changes of expansions), FOCAL
      holds nodes with ``f^ <= w * min f^`` by conflicts; the expanded node is FOCAL's
      best if its cost is within ``w * LB``, else OPEN's best if within, else CLEANUP's
      best (raising ``LB``).

    Both split on conflicts in EECBS's order (:func:`~baselines.cbs.split_order`): the
    class first (cardinal, from MDDs, when a path is its agent's shortest), then target
    conflicts, then those in corridors, then the earliest; they
    bypass (adopt a child's path into the parent when it has fewer conflicts and stays
    within the bounds) and split target conflicts by target reasoning, keeping every
    agent that passes the resting agent's goal out of it in the second child
    (:func:`~baselines.treesearch.split`), as EECBS does.
    Besides the counters of every tree search, :meth:`stats` reports ``lb``, the lower
    bound on the optimum.

    Parameters
    ----------
    w : float, default 1.03
        Suboptimality bound (>= 1).
    explicit : bool, default True
        EES high level (EECBS) instead of plain ECBS focal search.
    bypass : bool, default True
    prioritize : bool, default True
    heuristic : {"wdg", "dg", "none"}, default "wdg"
        When a node is taken from CLEANUP (to raise ``LB``), its lower bound is first
        tightened, as EECBS does, to the sum of the agents' optimal costs under their
        constraints plus a vertex cover over its conflicting pairs: ``wdg`` weighs each
        pair by its extra cost in a two-agent CBS (the edge-weighted cover), ``dg``
        counts the pairs whose optimal paths all conflict (MDD dependency); the node goes
        back if that raised it. ``none`` keeps the plain sum of ``f_min``.
    flex : bool, default True
        Flex distribution (after Chan et al. 2022), for symmetric conflicts: with
        ``w * f_min`` a path shorter than ``1 / (w - 1)`` steps gets no slack at all,
        and a rectangle conflict in open space then takes exponentially many splits.
        After ``FLEX_STREAK`` consecutive splits on one pair of agents (vertex or swap
        conflicts), a replanned path that still conflicts with the other agent is
        searched again with the bound raised to what the other agents leave of
        ``w * LB`` (less the estimated cost of the node's other conflicts, at most
        ``FLEX_STEPS`` steps longer); the kid keeps ``cost <= w * LB``, so the bound
        holds. Applied every time, flex drains the slack early and hurts (measured).
    corridor : bool, default False
        Corridor reasoning as in :class:`~baselines.cbs.CBS` (:mod:`baselines.corridor`;
        EECBS uses it too): a conflict of two agents meeting head-on in a corridor is split
        once, on the corridor, and so in the WDG pair searches. The split is sound (every
        plan survives in a child), so the bound holds. Off by default, so that existing
        results stay as they are: it changes 18 of the paper multi-robot suite's 300 ECBS
        plans (sums of costs -4 to +6). Counted in ``corridors``.
    rectangle : bool, default False
        Rectangle reasoning as in :class:`~baselines.cbs.CBS` (:mod:`baselines.rectangle`;
        EECBS uses it too): a vertex conflict of two agents crossing an open box, both on
        paths of their own ``f_min``, splits on the box's two barriers when that split is
        of no lower class than the plain one (a child that cannot keep its ``f_min`` raises
        its bound). Unlike :class:`~baselines.cbs.CBS`, cardinal conflicts take it too: the
        barriers then also end the pair's later conflicts in the box. The split is sound
        whatever the paths (its argument uses only distances from the starts), so the
        bound holds. Off by default, so that existing results stay as they are. Counted in
        ``rectangles``.
    """

    label = "ECBS"
    extra_stats = ("lb", "corridors", "rectangles")

    def __init__(
        self,
        *,
        w: float = 1.03,
        explicit: bool = True,
        bypass: bool = True,
        prioritize: bool = True,
        heuristic: str = "wdg",
        flex: bool = True,
        corridor: bool = False,
        rectangle: bool = False,
    ) -> None:
        self.w = check_float("w", w, at_least=1.0, meaning="the suboptimality bound")
        self.heuristic = check_choice(
            "heuristic", heuristic, HEURISTICS, meaning="ECBS's lower-bound heuristics"
        )
        self.flex = check_flag("flex", flex)
        self.corridor = check_flag("corridor", corridor)
        self.rectangle = check_flag("rectangle", rectangle)
        self.explicit = check_flag("explicit", explicit)
        self.bypass = check_flag("bypass", bypass)
        self.prioritize = check_flag("prioritize", prioritize)

    def tree(self, run: Run, root: Root) -> _Search:
        return _Search(self, run, root)

    def stats(self) -> dict[str, float | int]:
        """The tree search's counters, ``lb``, ``corridors`` with ``corridor = true`` and
        ``rectangles`` with ``rectangle = true`` (without them the results keep the columns
        they had before the options)."""
        out = super().stats()
        if not self.corridor:
            out.pop("corridors", None)
        if not self.rectangle:
            out.pop("rectangles", None)
        return out


class _Search(Tree[_Node]):
    """One ECBS run: CLEANUP on ``LB(N)``, OPEN on ``f^`` (EES) and FOCAL by conflicts."""

    planner: ECBS

    def __init__(self, planner: ECBS, run: Run, root: Root) -> None:
        super().__init__(planner, run)
        self.errors = [0.0, 0.0, 0]  # sum of cost errors, of distance errors, count
        self.dep: dict[tuple[Constraints, Constraints], bool] = {}
        self.opt_paths: dict[Constraints, tuple[int, ...]] = {}
        wdg = planner.heuristic == "wdg"
        self.corridors = Corridors(run.env) if planner.corridor else None
        self.rectangles = Rectangles(run.env) if planner.rectangle else None
        self.rect_split: dict[Conflict, list[Child]] = {}  # of the last chosen conflicts
        self.pairs = (
            PairSolver(run.env, run.counters, weighted=True, corridors=self.corridors)
            if wdg
            else None
        )
        self.tie = itertools.count()
        self.cleanup: list[tuple[int, int, _Node]] = []
        self.open: list[tuple[int, int, int, _Node]] = []
        self.focal = FocalList[_Node](
            (lambda nd: nd.fhat) if planner.explicit else (lambda nd: nd.cost)
        )
        n = run.env.n
        node = _Node(
            {i: (root.paths[i], root.cons[i], root.fmins[i]) for i in range(n)},
            root.cost,
            sum(root.fmins),
            root.conflicts,
            None,
        )
        self._push(node)
        self.LB = node.lb
        self.stats["lb"] = self.LB
        self.source = "focal"  # where the last popped node came from
        self.view: _View  # the last popped node's full lists

    def _push(self, node: _Node, new: bool = True) -> None:
        if new:
            self.stats["hl_generated"] += 1
        heapq.heappush(self.cleanup, (node.lb, next(self.tie), node))
        if self.planner.explicit:
            heapq.heappush(self.open, (node.fhat, len(node.conflicts), next(self.tie), node))
        self.focal.add(node)

    def pop(self) -> _Node | None:
        cleanup, open_, focal = self.cleanup, self.open, self.focal
        while cleanup and cleanup[0][2].closed:
            heapq.heappop(cleanup)
        if not cleanup:
            return None
        self.LB = LB = max(self.LB, cleanup[0][0])
        self.stats["lb"] = LB
        w = self.w
        limit = w * LB + _EPS
        if self.planner.explicit:
            while open_[0][3].closed:
                heapq.heappop(open_)
            focal.set_bound(math.floor(w * open_[0][0] + _EPS))
            best = focal.top()
            if best is not None and best.cost <= limit:
                node, source = best, "focal"
            elif open_[0][3].cost <= limit:
                node, source = open_[0][3], "open"
            else:
                node, source = cleanup[0][2], "cleanup"
        else:
            focal.set_bound(math.floor(limit))
            best = focal.top()
            node, source = (best, "focal") if best is not None else (cleanup[0][2], "cleanup")
        node.closed = True
        self.source = source
        self.view = _View(node, self.env.n)
        return node

    def ready(self, node: _Node) -> bool:
        if (
            self.planner.heuristic != "none"
            and not node.h_done
            and (self.source == "cleanup" or node.parent is None)
        ):
            node.h_done = True
            lb = self._informed_lb(self.view)
            if lb is None:
                return False  # no solution below this node: prune it
            if lb > node.lb:
                node.lb = lb
                node.fhat = max(node.fhat, lb)
                node.closed = False
                self._push(node, new=False)
                return False
        return True

    def expand(self, node: _Node) -> list[_Node] | None:
        self.cat.sync(self.view.paths)
        return self._expand(self.view)

    def push_kids(self, node: _Node, kids: list[_Node]) -> None:
        for kid in kids:
            self._push(kid)
        if kids:
            self._learn(node, kids)

    def paths(self, node: _Node) -> list[tuple[int, ...]]:
        return self.view.paths

    def progress(self) -> str:
        return f" (lower bound {self.LB})"

    def _informed_lb(self, view: _View) -> int | None:
        """Sum of the agents' optimal costs plus the WDG or DG cover (admissible for the
        node), or None when some pair has no joint plan (the node can be pruned)."""
        env = self.env
        fmins = view.fmins
        opt_paths = self.opt_paths
        for i, c in enumerate(view.cons):
            if c.opt is None:
                # alone (no table) and optimal (w = 1): the agent's own lower bound
                r = plan_path(
                    env, i, c, lower=fmins[i], deadline=self.deadline, counters=self.counters
                )
                # the node holds a path for i under c, so an optimal one exists
                assert r is not None
                c.opt = len(r[0]) - 1
                opt_paths[c] = r[0]
            if c.opt > fmins[i]:
                # tighter lower bounds also help the children's searches
                view.set(i, view.paths[i], c, c.opt)
        cons = view.cons
        if self.pairs is not None:  # WDG: pairwise extra costs from two-agent CBS
            weights: dict[tuple[int, int], int] = {}
            for cf in view.node.conflicts:
                a, b = pair_key(cf)
                if (a, b) in weights:
                    continue
                d = self.pairs.delta(
                    a,
                    b,
                    opt_paths[cons[a]],
                    opt_paths[cons[b]],
                    cons[a],
                    cons[b],
                    False,
                    self.deadline,
                )
                if d == math.inf:
                    return None  # the pair has no joint plan within the horizon
                weights[(a, b)] = int(d)
            return sum(fmins) + min_weighted_vertex_cover(weights)
        edges = set()
        for cf in view.node.conflicts:
            a, b = pair_key(cf)
            if (a, b) in edges:
                continue
            key = (cons[a], cons[b])
            dep = self.dep.get(key)
            if dep is None:
                la = mdd_levels(env, a, cons[a], fmins[a])
                lb = mdd_levels(env, b, cons[b], fmins[b])
                assert la is not None and lb is not None
                dep = dependent(env, a, la, cons[a], b, lb, cons[b])
                self.dep[key] = dep
            if dep:
                edges.add((a, b))
        return sum(fmins) + min_vertex_cover(edges)

    def _cost_to_go(self, conflicts: int) -> int:
        """Online estimate of the cost of resolving ``conflicts`` conflicts (EECBS)."""
        sum_c, sum_d, count = self.errors
        if count < 1:
            return 0
        if count <= sum_d:
            return max(0, int(conflicts * (sum_c / count) * 10))
        return max(0, int(conflicts * sum_c / (count - sum_d)))

    def _estimate(self, node: _Node) -> None:
        """Set ``node.fhat``: cost plus the estimated cost to go, at least the bound."""
        node.fhat = max(node.cost + self._cost_to_go(len(node.conflicts)), node.lb)

    def _learn(self, parent: _Node, kids: list[_Node]) -> None:
        best = min(kids, key=lambda k: (k.fhat, len(k.conflicts)))
        self.errors[0] += best.cost - parent.cost
        self.errors[1] += 1 + len(best.conflicts) - len(parent.conflicts)
        self.errors[2] += 1

    def _choose(self, view: _View) -> Conflict:
        env, source = self.env, self.source
        conflicts = view.node.conflicts
        if not self.planner.prioritize:
            return min(conflicts)
        paths, cons, fmins = view.paths, view.cons, view.fmins
        self.rect_split = {}
        corridor_of = self.corridors.of if self.corridors is not None else {}
        best = conflicts[0]
        best_key: tuple[int, int, Conflict] | None = None
        for c in conflicts:
            a, b = c[2], c[3]
            # MDDs describe shortest paths: classify only where one path is shortest
            if (
                source == "cleanup"
                or len(paths[a]) - 1 == fmins[a]
                or len(paths[b]) - 1 == fmins[b]
            ):
                p = classify(env, paths, cons, c)
                if self.rectangles is not None and c[1] == VERTEX:
                    p = self._rectangle(view, c, p)
            else:
                p = 0
            # EECBS's order: class, then target conflicts (their length constraints raise
            # a bound most), then corridors, then the earliest
            key = split_order(p, c, corridor_of)
            if best_key is None or key < best_key:
                best, best_key = c, key
        return best

    def _rectangle(self, view: _View, conflict: Conflict, plain: int) -> int:
        """The class of ``conflict`` with its rectangle split, recorded in ``rect_split``
        where one applies to two paths of their own ``f_min`` and is of no lower class than
        the plain split's ``plain``; else ``plain``."""
        assert self.rectangles is not None
        paths, fmins = view.paths, view.fmins
        a, b = conflict[2], conflict[3]
        if len(paths[a]) - 1 != fmins[a] or len(paths[b]) - 1 != fmins[b]:
            return plain  # the class below needs the MDDs of shortest paths
        if self.corridors is not None and conflict[4] in self.corridors.of:
            return plain  # the corridor split's case
        found = self.rectangles.find(paths, conflict)
        if found is None:
            return plain
        kids, cls = self.rectangles.split(found, paths, view.cons)
        if cls < plain:
            return plain
        self.rect_split[conflict] = kids
        return cls

    def _expand(self, view: _View) -> list[_Node] | None:
        """Children of the viewed node, after bypasses; None if a bypass solved it."""
        w, LB, source = self.w, self.LB, self.source
        node = view.node
        while True:
            conflict = self._choose(view)
            kids = []
            pair = (conflict[2], conflict[3])
            # target conflicts repeat on a pair by nature (target reasoning handles them)
            streak = node.streak + 1 if pair == node.pair and conflict[1] != TARGET else 1
            children = self.rect_split.get(conflict)
            if children is not None:
                self.stats["rectangles"] += 1
            elif self.corridors is not None:
                children = self.corridors.split(view.paths, view.cons, conflict)
                if children is not None:
                    self.stats["corridors"] += 1
            if children is None:
                passers = target_passers(view.paths, conflict) if conflict[1] == TARGET else ()
                children = split(self.env, view.cons, conflict, passers)
            for agent, changed in children:
                other = pair[1] if agent == pair[0] else pair[0]
                kid = self._child(view, agent, changed, other, streak >= FLEX_STREAK)
                if kid is not None:
                    kid.pair = pair
                    kid.streak = streak
                    kids.append(kid)
            if self.planner.bypass and source != "cleanup":
                adopt = None
                for kid in kids:
                    new = [i for i, e in kid.delta.items() if e[0] is not view.paths[i]]
                    # adopt only paths within w of their own f_min: cheap detours stay
                    # cheap (letting flexed paths in drains the slack the search needs)
                    within = all(len(kid.delta[i][0]) - 1 <= w * view.fmins[i] + _EPS for i in new)
                    if (
                        kid.cost <= w * LB + _EPS
                        and len(kid.conflicts) < len(node.conflicts)
                        and within
                    ):
                        adopt = (kid, new)
                        break
                if adopt is not None:
                    kid, new = adopt
                    self.stats["bypasses"] += 1
                    # the kid's paths satisfy the node's constraints (a subset of its own)
                    for i in new:
                        view.set(i, kid.delta[i][0], view.cons[i], view.fmins[i])
                    node.conflicts = kid.conflicts
                    node.cost = kid.cost
                    self.cat.sync(view.paths)
                    if not node.conflicts:
                        return None
                    continue
            for kid in kids:
                self._estimate(kid)
            return kids

    def _child(
        self,
        view: _View,
        agent: int,
        changed: dict[int, Constraints],
        other: int,
        use_flex: bool,
    ) -> _Node | None:
        """The kid that replans ``agent`` (split from ``other``) under ``changed``."""
        node = view.node
        cat = self.cat
        new_cons = changed[agent]
        r = self.replan(view.paths, agent, new_cons, view.fmins[agent])
        if r is None:
            return None
        old, path, fmin = r
        found = cat.detect(agent)
        if use_flex and self.planner.flex and any(c[2] == other or c[3] == other for c in found):
            # Still in conflict with the agent it was split from (a symmetric conflict):
            # retry with the slack the others leave of w * LB, so the kid stays selectable.
            # keep what the node's other conflicts are estimated to cost in reserve
            reserve = self._cost_to_go(len(node.conflicts) - 1)
            flex = math.floor(self.w * self.LB + _EPS) - (node.cost - (len(old) - 1)) - reserve
            flex = min(flex, len(path) - 1 + FLEX_STEPS)
            if flex > math.floor(self.w * fmin + _EPS):
                cat.remove(agent)
                r2 = self.plan_agent(agent, new_cons, view.fmins[agent], flex)
                assert r2 is not None  # the first path is inside the larger bound
                cat.add(agent, r2[0])
                found2 = cat.detect(agent)
                if len(found2) < len(found):
                    path, fmin, found = r2[0], max(fmin, r2[1]), found2
                else:
                    cat.set(agent, path)
        delta: dict[int, Entry] = {agent: (path, new_cons, fmin)}
        for i, c in changed.items():
            if i != agent:
                delta[i] = (view.paths[i], c, view.fmins[i])
        cost = node.cost - (len(old) - 1) + (len(path) - 1)
        lb = sum(view.fmins) - view.fmins[agent] + fmin
        passers = [i for i in changed if i != agent and i != other]
        if passers:  # a target split's other agents in the cell: replan them too
            paths = list(view.paths)
            paths[agent] = path
            for i in passers:
                r = self.replan(paths, i, changed[i], view.fmins[i])
                if r is None:
                    return None
                paths[i] = r[1]
                delta[i] = (r[1], changed[i], r[2])
                cost += len(r[1]) - len(r[0])
                lb += r[2] - view.fmins[i]
            kept = replanned_conflicts(node.conflicts, [agent, *passers], cat)
        else:
            kept = kept_conflicts(node.conflicts, agent, found)
        # pathmax: the kid's solutions are some of the node's, so the node's bound holds
        return _Node(delta, cost, max(lb, node.lb), kept, node)
