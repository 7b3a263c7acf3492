"""The frame of the constraint-tree planners (CBS, ECBS): root, high-level loop, split, stats."""

from __future__ import annotations

import gc
import time
from abc import ABC, abstractmethod
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from typing import Any, ClassVar, Generic, Protocol, TypeVar

from baselines.conflicts import EDGE, TARGET, Conflict, ConflictTable
from baselines.constraints import Constraints
from baselines.env import Env, check_problem, to_positions
from baselines.mdd import PerAgent
from baselines.spacetime import Counters, plan_path
from mapfbench.grid import Position
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution, Planner

__all__ = [
    "Child",
    "Root",
    "Run",
    "Tree",
    "TreeNode",
    "TreeSearch",
    "kept_conflicts",
    "plan_root",
    "replanned_conflicts",
    "run_tree_search",
    "split",
    "target_passers",
    "without_gc",
]

T = TypeVar("T")
NodeT = TypeVar("NodeT", bound="TreeNode")

Child = tuple[int, dict[int, Constraints]]
"""One side of a split: the agent to replan, and every agent's new constraints. The other
agents in it keep their paths, except a target split's passers (:func:`split`)."""


class TreeNode(Protocol):
    """What the frame reads of a constraint-tree node."""

    cost: int
    conflicts: list[Conflict]


@dataclass(frozen=True)
class Root:
    """The root of a constraint tree: every agent planned alone, without constraints.

    Attributes
    ----------
    cons : list of Constraints
        Every agent's (empty) constraints.
    paths : list of tuple of int
        Every agent's path, planned in agent order, each avoiding the earlier ones'
        conflicts where that costs nothing (the conflict table's tie-break).
    fmins : list of int
        Every path's ``f_min`` (a lower bound on the agent's cost).
    conflicts : list of Conflict
        The conflicts among the paths, sorted.
    """

    cons: list[Constraints]
    paths: list[tuple[int, ...]]
    fmins: list[int]
    conflicts: list[Conflict]

    @property
    def cost(self) -> int:
        """Sum of costs of the paths."""
        return sum(len(p) - 1 for p in self.paths)


def split(env: Env, cons: PerAgent, conflict: Conflict, passers: Sequence[int] = ()) -> list[Child]:
    """The two children of a CBS split on ``conflict``.

    A vertex conflict forbids the cell at that time to either agent, a swap either move.
    A target conflict (``a`` rests on its goal, ``b`` enters it at ``t``) uses target
    reasoning (Li et al. 2020): either ``a`` arrives after ``t``, or ``a`` arrives by ``t``
    and ``b`` never enters the cell from ``t`` on; ``a``'s current path already satisfies
    the second child, so only ``b`` is replanned there. In that child ``a`` rests on the
    cell from ``t`` on, so no agent may enter it: ``passers`` (:func:`target_passers`), the
    other agents whose paths do, are kept out too and are replanned with ``b``, as EECBS's
    length constraint does.
    """
    t, kind, a, b, x, y = conflict
    N = env.cells
    if kind == EDGE:
        return [(a, {a: cons[a].with_edge(N, x, y, t)}), (b, {b: cons[b].with_edge(N, y, x, t)})]
    if kind == TARGET:
        second = {b: cons[b].with_rest(x, t), a: cons[a].with_max_len(t)}
        for j in passers:
            second[j] = cons[j].with_rest(x, t)
        return [(a, {a: cons[a].with_vertex(N, x, t)}), (b, second)]
    return [(a, {a: cons[a].with_vertex(N, x, t)}), (b, {b: cons[b].with_vertex(N, x, t)})]


def target_passers(paths: Sequence[tuple[int, ...]], conflict: Conflict) -> list[int]:
    """The agents other than the two of target conflict ``conflict`` whose paths are in its
    cell at its time or later.

    Examples
    --------
    >>> target_passers([(5, 6), (7, 6, 5), (5, 5, 5, 6), (6, 7, 8)], (1, TARGET, 0, 1, 6, -1))
    [2]
    """
    t, _, a, b, x, _ = conflict
    return [i for i, p in enumerate(paths) if i != a and i != b and x in p[t:]]


def kept_conflicts(conflicts: list[Conflict], agent: int, found: list[Conflict]) -> list[Conflict]:
    """A child's conflicts: its parent's that do not involve the replanned ``agent``, plus
    ``found``, the new path's (sorted)."""
    kept = [c for c in conflicts if c[2] != agent and c[3] != agent]
    kept.extend(found)
    kept.sort()
    return kept


def replanned_conflicts(
    conflicts: list[Conflict], agents: Sequence[int], cat: ConflictTable
) -> list[Conflict]:
    """:func:`kept_conflicts` for several replanned ``agents`` (a target split's passers),
    with ``cat`` holding the new paths: each new conflict once, found by the first of its
    agents."""
    found: list[Conflict] = []
    done: set[int] = set()
    for i in agents:
        found.extend(c for c in cat.detect(i) if (c[3] if c[2] == i else c[2]) not in done)
        done.add(i)
    kept = [c for c in conflicts if c[2] not in done and c[3] not in done]
    kept.extend(found)
    kept.sort()
    return kept


@dataclass(frozen=True)
class Run:
    """What the searches of one planner run share.

    Attributes
    ----------
    env : Env
    cat : ConflictTable
        The paths of the node the run works on (it starts with the root's).
    deadline : float or None
        ``time.perf_counter()`` value.
    counters : Counters
        The low level's expansions and searches.
    stats : dict
        The planner's counters, updated in place.
    """

    env: Env
    cat: ConflictTable
    deadline: float | None
    counters: Counters
    stats: dict[str, float | int]


class Tree(ABC, Generic[NodeT]):
    """One run of a constraint-tree search: its open lists and how it expands a node.

    The frame (:func:`run_tree_search`) pops nodes with :meth:`pop`, returns the first
    conflict-free one, and expands the others that :meth:`ready` admits; a solver
    supplies those steps. The run holds what its searches share.

    Parameters
    ----------
    planner : TreeSearch
        The planner whose options the run follows (its ``w``: the low level's
        suboptimality, 1 for optimal paths).
    run : Run
        What the run's searches share.
    """

    def __init__(self, planner: TreeSearch, run: Run) -> None:
        self.planner = planner
        self.env = run.env
        self.cat = run.cat
        self.w = planner.w
        self.deadline = run.deadline
        self.counters = run.counters
        self.stats = run.stats

    @abstractmethod
    def pop(self) -> NodeT | None:
        """The next node to look at, taken out of the open lists; None once exhausted."""

    def ready(self, node: NodeT) -> bool:
        """Whether to expand ``node`` now (False: it was pruned or went back)."""
        return True

    @abstractmethod
    def expand(self, node: NodeT) -> list[NodeT] | None:
        """``node``'s children, or None if a bypass made ``node`` conflict-free."""

    @abstractmethod
    def push_kids(self, node: NodeT, kids: list[NodeT]) -> None:
        """Add the children of ``node`` to the open lists."""

    @abstractmethod
    def paths(self, node: NodeT) -> Sequence[tuple[int, ...]]:
        """Every agent's path in ``node``."""

    def progress(self) -> str:
        """Said after the expansions when the deadline passes (e.g. a lower bound)."""
        return ""

    def plan_agent(
        self, agent: int, cons: Constraints, lower: int, flex: int = 0
    ) -> tuple[tuple[int, ...], int] | None:
        """:func:`~baselines.spacetime.plan_path` for ``agent`` among the table's paths."""
        return plan_path(
            self.env,
            agent,
            cons,
            cat=self.cat,
            w=self.w,
            flex=flex,
            lower=lower,
            deadline=self.deadline,
            counters=self.counters,
        )

    def replan(
        self, paths: Sequence[tuple[int, ...]], agent: int, cons: Constraints, lower: int
    ) -> tuple[tuple[int, ...], tuple[int, ...], int] | None:
        """Plan ``agent`` anew under ``cons`` among the other ``paths``.

        Returns ``(old path, new path, f_min)`` with the table holding ``paths`` but the
        new path for ``agent``, or None (no path; the table then holds ``paths``).
        """
        cat = self.cat
        cat.sync(paths)
        old = paths[agent]
        cat.remove(agent)
        r = self.plan_agent(agent, cons, lower)
        if r is None:
            cat.add(agent, old)
            return None
        cat.add(agent, r[0])
        return old, r[0], r[1]


class TreeSearch(Planner):
    """The common part of the constraint-tree planners: :meth:`plan` and :meth:`stats`.

    A subclass names itself in ``label``, lists the counters it adds in ``extra_stats``,
    sets ``w`` (its low level's suboptimality) and builds one :class:`Tree` a run.
    """

    label: ClassVar[str] = "tree search"
    """The planner's name in messages."""
    extra_stats: ClassVar[tuple[str, ...]] = ()
    """Counters reported besides the ones every tree search has."""
    w: float = 1.0

    _stats: dict[str, float | int]

    def stats(self) -> dict[str, float | int]:
        """``hl_expanded``, ``hl_generated``, ``ll_expanded``, ``ll_searches``,
        ``bypasses``, then the ``extra_stats`` and, when solved, ``cost`` (sum of costs)."""
        return dict(getattr(self, "_stats", {}))

    def plan(self, problem: Problem, deadline: float | None = None) -> list[list[Position]]:
        """A plan from the constraint-tree search (see the class for its bound).

        Raises
        ------
        NoSolution
            If a goal is unreachable, goals coincide in ``stay`` mode, an exhaustive
            search proves a tiny instance unsolvable, or the constraint tree is exhausted
            (no plan within ``max_steps``).
        TimeoutError
            When ``deadline`` passes.
        """
        names = ("hl_expanded", "hl_generated", "ll_expanded", "ll_searches", "bypasses")
        stats: dict[str, float | int] = dict.fromkeys((*names, *self.extra_stats), 0)
        self._stats = stats
        return run_tree_search(self, problem, deadline, stats)

    @abstractmethod
    def tree(self, run: Run, root: Root) -> Tree[Any]:
        """A run's tree, holding ``root`` (counted in ``hl_generated``)."""


def run_tree_search(
    planner: TreeSearch, problem: Problem, deadline: float | None, stats: dict[str, float | int]
) -> list[list[Position]]:
    """Plan ``problem`` with ``planner``'s tree, without the garbage collector (see
    :func:`without_gc`), with the low-level counters copied into ``stats`` however it ends.

    ``stats`` starts with the high-level counters at 0 and ends with ``ll_expanded`` and
    ``ll_searches`` filled in, and ``cost`` when solved.
    """
    counters = Counters()
    try:
        return without_gc(_search, planner, problem, deadline, counters, stats)
    finally:
        stats["ll_expanded"] = counters.ll_expanded
        stats["ll_searches"] = counters.ll_searches


def _search(
    planner: TreeSearch,
    problem: Problem,
    deadline: float | None,
    counters: Counters,
    stats: dict[str, float | int],
) -> list[list[Position]]:
    """The high-level loop: the first conflict-free node popped is the plan."""
    check_problem(problem)
    env = Env(problem)
    if env.n == 0:
        stats["cost"] = 0
        return []
    cat = ConflictTable(env)
    root = plan_root(env, cat, planner.w, deadline, counters)
    tree = planner.tree(Run(env, cat, deadline, counters, stats), root)
    while True:
        if deadline is not None and time.perf_counter() > deadline:
            raise TimeoutError(
                f"{planner.label} passed the deadline after {stats['hl_expanded']} "
                f"expansions{tree.progress()}"
            )
        node = tree.pop()
        if node is None:
            raise NoSolution(
                f"{problem.name or 'instance'}: {planner.label} exhausted its constraint "
                f"tree: no plan within max_steps={env.horizon}"
            )
        if node.conflicts:
            if not tree.ready(node):
                continue
            stats["hl_expanded"] += 1
            kids = tree.expand(node)
            if kids is not None:
                tree.push_kids(node, kids)
                continue
        stats["cost"] = node.cost
        return to_positions(env, tree.paths(node))


def plan_root(
    env: Env, cat: ConflictTable, w: float, deadline: float | None, counters: Counters
) -> Root:
    """Every agent's path without constraints, added to ``cat`` in agent order.

    Raises
    ------
    NoSolution
        If some agent cannot reach its goal within ``max_steps``.
    """
    name = env.problem.name or "instance"
    cons = [Constraints(env.goals[i], env.cells) for i in range(env.n)]
    paths: list[tuple[int, ...]] = []
    fmins: list[int] = []
    conflicts: list[Conflict] = []
    for i in range(env.n):
        r = plan_path(env, i, cons[i], cat=cat, w=w, deadline=deadline, counters=counters)
        if r is None:
            raise NoSolution(
                f"{name}: agent {i} cannot reach its goal within max_steps={env.horizon}"
            )
        paths.append(r[0])
        fmins.append(r[1])
        cat.add(i, r[0])
        conflicts.extend(cat.detect(i))
    conflicts.sort()
    return Root(cons, paths, fmins, conflicts)


def without_gc(fn: Callable[..., T], *args: Any) -> T:
    """``fn(*args)`` with Python's cyclic garbage collector paused.

    Search trees hold millions of small objects and no reference cycles; full
    collections over them take seconds (measured: 2.2 s pauses at 1.2 GB), long enough
    to overrun a deadline between two checks. Reference counting still frees them. A
    ``TimeoutError`` or ``NoSolution`` is re-raised without the search's frames, so the
    tree is freed before the collector resumes (else its first pass scans all of it).
    """
    was = gc.isenabled()
    gc.disable()
    failure: tuple[type[BaseException], tuple[Any, ...]] | None = None
    try:
        try:
            return fn(*args)
        except (TimeoutError, NoSolution) as exc:
            failure = (type(exc), exc.args)
    finally:
        if was:
            gc.enable()
    raise failure[0](*failure[1])
