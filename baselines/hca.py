"""Hierarchical cooperative A* (HCA*) and its windowed variant (WHCA*), Silver 2005."""

from __future__ import annotations

import time
from typing import Any

from baselines import native
from baselines.constraints import Constraints
from baselines.env import Env, check_problem, to_positions
from baselines.independent import solver_rng
from baselines.spacetime import Counters, plan_path
from mapfbench.grid import Position
from mapfbench.parameters import check_int, check_seed
from mapfbench.problem import Problem
from mapfbench.solvers import Planner

__all__ = ["HCAStar", "Reservations"]


class Reservations:
    """The reservation table of cooperative A*: what higher-priority agents hold.

    ``vertex`` holds ``t * N + cell`` for every (cell, time) reserved; ``edge`` holds the
    reverse of every reserved move (``(t * N + v) * N + u`` for a move ``u -> v`` arriving
    at ``t``), so a later agent cannot swap with it; ``rest`` maps the goal of an agent
    that rests there (``stay`` mode) to the time from which it holds it for ever.

    With the compiled core (:mod:`baselines.native`) when the table is made, the table
    lives there (``table``, a ``_core.Reservations``; None without it) and ``vertex``,
    ``edge`` and ``rest`` are built from it when read. The constraints then hold read-only
    views of its maps, which the compiled search reads in place instead of converting
    sets that grow with every agent planned.
    """

    def __init__(self, env: Env) -> None:
        self.env = env
        self.N = env.cells
        compiled = native.CORE
        self.table: Any = None
        if compiled is not None and native.fits(env) and env.n:
            # on the successors the searches walk (the distance map of agent 0 comes along)
            self.table = compiled.Reservations(native.search_env(compiled, env, 0))
            return
        self._vertex: set[int] = set()
        self._edge: set[int] = set()
        self._rest: dict[int, int] = {}
        self._max_t = -1
        self._visits: dict[int, int] = {}  # cell -> last reserved time

    @property
    def vertex(self) -> set[int]:
        """``t * N + cell`` for every reserved (cell, time)."""
        if self.table is None:
            return self._vertex
        return set(self.table.vertex)

    @property
    def edge(self) -> set[int]:
        """``(t * N + v) * N + u`` for every reserved move ``u -> v`` arriving at ``t``."""
        if self.table is None:
            return self._edge
        return set(self.table.edge)

    @property
    def rest(self) -> dict[int, int]:
        """Goal -> the time from which its resting agent holds it for ever."""
        if self.table is None:
            return self._rest
        view = self.table.rest
        return {cell: view.get(cell) for cell in view}

    @property
    def max_t(self) -> int:
        """The last reserved time (-1 when empty)."""
        if self.table is None:
            return self._max_t
        max_t: int = self.table.max_t
        return max_t

    def reserve(self, path: tuple[int, ...], t0: int = 0, rest: bool = False) -> None:
        """Reserve ``path`` (cells from time ``t0``); with ``rest`` its last cell for ever."""
        if self.table is not None:
            self.table.reserve(path, t0, rest)
            return
        N = self.N
        prev = -1
        visits = self._visits
        for k, c in enumerate(path):
            t = t0 + k
            self._vertex.add(t * N + c)
            if k and c != prev:
                self._edge.add((t * N + c) * N + prev)
            if visits.get(c, -1) < t:
                visits[c] = t
            prev = c
        t_last = t0 + len(path) - 1
        self._max_t = max(self._max_t, t_last)
        if rest:
            self._rest[path[-1]] = t_last

    def constraints(self, agent: int) -> Constraints:
        """The reservations as hard constraints for ``agent`` (a live view, not a copy)."""
        goal = self.env.goals[agent]
        cons = Constraints.__new__(Constraints)
        cons.goal = goal
        table = self.table
        if table is None:
            cons.vertex = self._vertex
            cons.edge = self._edge
            cons.rest = self._rest or None
            cons.rest_max = max(self._rest.values()) if self._rest else -1
            cons.max_t = self._max_t
            # the agent may rest on its goal only after the last reservation of that cell
            cons.goal_last = self._visits.get(goal, -1)
        else:
            cons.vertex = table.vertex
            cons.edge = table.edge
            cons.rest = table.rest or None
            cons.rest_max = table.rest_max
            cons.max_t = table.max_t
            cons.goal_last = table.last(goal)
        cons.max_len = 1 << 30
        cons.opt = None
        cons._mdd = {}
        return cons


class HCAStar(Planner):
    """Cooperative A* with a reservation table and random priorities (Silver 2005), the
    paper's HCA* reference (section "Comparison with Multi-Robot Path Planning Methods").

    Agents plan one after another in a random priority order; each runs space-time A*
    with a true-distance heuristic (the goal's distance map, which is what the reverse
    resumable A* of HCA* computes on a unit grid) and treats the cells, swap moves and
    resting goals reserved by the agents before it as obstacles. In ``stay`` mode an
    agent resting on its goal reserves it for ever, so an agent may finish only after the
    last reservation of its goal; in ``disappear`` mode its reservations end on arrival.

    Prioritized planning is incomplete: when an agent finds no path, the planner restarts
    with a new random order in which that agent goes first, until ``restarts`` orders
    failed (``TimeoutError``) or the deadline passes. The order is drawn from the
    instance's ``"solver"`` stream mixed with ``seed``, so a seed gives one plan.

    With ``window > 0`` this is WHCA*: agents plan only ``window`` steps ahead of the
    reservations (cost beyond the window: the true distance), every agent replans after
    ``max(1, window // 2)`` committed steps, and the run stops at ``max_steps`` even if
    some agent has not arrived (the runner then records the failure).

    Parameters
    ----------
    seed : int, default 0
        Mixed into the instance's solver stream for the priority orders.
    window : int, default 0
        0 for full HCA*; otherwise the WHCA* window (steps). At least 0.
    restarts : int, default 1000
        Priority orders tried after the first one fails; at least 0 (0 tries one order).
    """

    def __init__(self, *, seed: int = 0, window: int = 0, restarts: int = 1000) -> None:
        self.seed = check_seed(seed)
        self.window = check_int("window", window, at_least=0, meaning="0 for full HCA*")
        self.restarts = check_int(
            "restarts", restarts, at_least=0, meaning="priority orders tried after the first"
        )
        self._stats: dict[str, float | int] = {}

    def stats(self) -> dict[str, float | int]:
        """``hl_expanded`` (agents planned), ``ll_expanded``, ``restarts`` and, when
        solved, ``cost`` (sum of path lengths)."""
        return dict(self._stats)

    def plan(self, problem: Problem, deadline: float | None = None) -> list[list[Position]]:
        """A conflict-free plan from prioritized planning.

        Raises
        ------
        NoSolution
            If a goal is unreachable, goals coincide in ``stay`` mode, or an exhaustive
            search proves a tiny instance unsolvable.
        TimeoutError
            When the deadline passes or every priority order tried failed.
        """
        counters = Counters()
        stats: dict[str, float | int] = {"hl_expanded": 0, "ll_expanded": 0, "restarts": 0}
        self._stats = stats
        try:
            check_problem(problem)
            env = Env(problem)
            rng = solver_rng(problem, self.seed)
            n = env.n
            order = [int(i) for i in rng.permutation(n)]
            for attempt in range(self.restarts + 1):
                if self.window:
                    paths, failed = self._windowed(env, order, deadline, counters)
                else:
                    paths, failed = self._full(env, order, deadline, counters)
                if paths is not None:
                    stats["cost"] = sum(len(p) - 1 for p in paths)
                    return to_positions(env, paths)
                stats["restarts"] = attempt + 1
                order = [failed] + [int(i) for i in rng.permutation(n) if i != failed]
            raise TimeoutError(
                f"{problem.name or 'instance'}: HCA* found no plan in {self.restarts + 1} "
                "priority orders (prioritized planning is incomplete)"
            )
        finally:
            stats["hl_expanded"] = counters.ll_searches
            stats["ll_expanded"] = counters.ll_expanded

    def _full(
        self, env: Env, order: list[int], deadline: float | None, counters: Counters
    ) -> tuple[list[tuple[int, ...]] | None, int]:
        """Plan every agent in ``order``; (paths, -1), or (None, the agent that failed)."""
        res = Reservations(env)
        paths: list[tuple[int, ...]] = [() for _ in range(env.n)]
        for i in order:
            if deadline is not None and time.perf_counter() > deadline:
                raise TimeoutError("HCA* passed the deadline")
            r = plan_path(env, i, res.constraints(i), deadline=deadline, counters=counters)
            if r is None:
                return None, i
            paths[i] = r[0]
            res.reserve(r[0], rest=env.stay)
        return paths, -1

    def _windowed(
        self, env: Env, order: list[int], deadline: float | None, counters: Counters
    ) -> tuple[list[tuple[int, ...]] | None, int]:
        """WHCA*: replan every agent each ``window // 2`` steps within the window."""
        n = env.n
        stay = env.stay
        goals = env.goals
        step = max(1, self.window // 2)
        cur = list(env.starts)
        out: list[list[int]] = [[c] for c in cur]
        active = [stay or cur[i] != goals[i] for i in range(n)]
        t0 = 0
        while t0 < env.horizon:
            if stay and all(cur[i] == goals[i] for i in range(n)):
                break
            if not any(active):
                break
            t_end = min(t0 + self.window, env.horizon)
            epoch_order = order
            for _ in range(n + 1):
                partial = self._epoch(env, epoch_order, cur, active, t0, t_end, deadline, counters)
                if isinstance(partial, dict):
                    break
                epoch_order = [partial] + [i for i in epoch_order if i != partial]
            else:
                return None, epoch_order[0]
            for i in range(n):
                if not active[i]:
                    continue
                seg = partial[i]
                take = list(seg[1 : step + 1])
                if len(take) < step and stay:
                    take += [seg[-1]] * (step - len(take))
                out[i].extend(take)
                cur[i] = out[i][-1]
                if not stay and cur[i] == goals[i]:
                    active[i] = False
            t0 += step
        if stay:  # drop the waiting on the goal after the final arrival
            for cells in out:
                while len(cells) > 1 and cells[-1] == cells[-2]:
                    cells.pop()
        return [tuple(cells) for cells in out], -1

    def _epoch(
        self,
        env: Env,
        order: list[int],
        cur: list[int],
        active: list[bool],
        t0: int,
        t_end: int,
        deadline: float | None,
        counters: Counters,
    ) -> dict[int, tuple[int, ...]] | int:
        """Windowed paths of the active agents from time ``t0``, or the agent that failed."""
        res = Reservations(env)
        partial: dict[int, tuple[int, ...]] = {}
        for i in order:
            if not active[i]:
                continue
            if deadline is not None and time.perf_counter() > deadline:
                raise TimeoutError("WHCA* passed the deadline")
            r = plan_path(
                env,
                i,
                res.constraints(i),
                start=cur[i],
                t0=t0,
                t_end=t_end,
                deadline=deadline,
                counters=counters,
            )
            if r is None:
                return i
            p = r[0]
            partial[i] = p
            # a path that stops short of the goal ends at t_end, the end of the window
            res.reserve(p, t0=t0, rest=env.stay and p[-1] == env.goals[i])
        return partial
