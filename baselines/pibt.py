"""PIBT, priority inheritance with backtracking (Okumura et al.), as a policy and a planner.

The step of :class:`PIBTCore` has a C++ twin in ``baselines._core`` (``src/core/pibt.cpp``),
used when it is built; the Python code here is the reference (:mod:`baselines.native`
chooses when a run starts, ``tests/test_core_pibt.py`` compares).
"""

from __future__ import annotations

import math
import sys
import time
from functools import cached_property
from types import ModuleType
from typing import Any, ClassVar

import numpy as np

from baselines import native
from baselines.distances import distance_maps
from baselines.env import trimmed_paths
from baselines.independent import solver_rng
from mapfbench.actions import IDLE, actions_of_moves
from mapfbench.grid import Position
from mapfbench.observation import Observability, Observation
from mapfbench.parameters import check_flag, check_seed
from mapfbench.problem import Problem
from mapfbench.solvers import Planner, Policy

__all__ = ["PIBT", "PIBTCore", "PIBTPlanner"]

ROLLOUT_CHUNK = 64
"""Steps the compiled rollout takes per call (their tie-breaking draws are made at once)."""


class PIBTCore:
    """One PIBT run on one problem: the priorities, the distance maps and the counters.

    Okumura, Machida, Défago and Tsukiyama, "Priority Inheritance with Backtracking for
    Iterative Multi-agent Path Finding" (AIJ 2022; IJCAI 2019). Each agent's priority is
    ``eta + eps``: ``eps`` a seeded random tie-breaker in ``[0, 1)`` drawn once, ``eta`` the
    number of steps since the agent was last on its goal (reset to 0 there). Each step
    the agents decide in decreasing priority; :meth:`step` describes one step.

    Parameters
    ----------
    problem : Problem
        The instance; distances are taken on its static map (``Grid.distance_maps``).
    seed : int
        Mixed into the instance's ``"solver"`` stream (:func:`solver_rng`).
    swap : bool, default False
        The swap technique of LaCAM* (Okumura, IJCAI 2023) in every step (:meth:`step`).
    """

    def __init__(self, problem: Problem, seed: int, *, swap: bool = False) -> None:
        grid = problem.grid
        n = problem.num_agents
        self._grid = grid
        self.goals = (problem.goals[:, 0] * grid.width + problem.goals[:, 1]).tolist()
        self.swap = swap
        self._dist = self._distances(problem.goals)
        self._rng = solver_rng(problem, seed)
        self.priority = self._rng.random(n)
        self.inherits = 0
        self.backtracks = 0
        self.swaps = 0
        self.steps = 0
        # the compiled step (src/core/pibt.cpp) when the core is built; Python the reference
        compiled = native.core()
        self._graph: Any = None
        if compiled is not None:
            self._graph = compiled.PIBTGraph.from_table(grid.neighbor_table)
        self._compiled: ModuleType | None = compiled

    @cached_property
    def _nbrs(self) -> list[list[int]]:
        """Each cell's free neighbours (the Python steps walk them)."""
        return self._grid.neighbor_lists

    def _distances(self, goals: np.ndarray) -> np.ndarray:
        """Distance maps ``(len(goals), cells)``; a cell that cannot reach the goal ranks
        after every cell that can."""
        grid = self._grid
        dist = distance_maps(grid, goals)  # there may be none
        np.putmask(dist, dist < 0, grid.size + 1)
        return dist

    def set_goals(self, agents: np.ndarray, goals: np.ndarray) -> None:
        """New goals ``(row, col)`` for ``agents`` (lifelong runs); priorities are kept."""
        if not len(agents):
            return
        self._dist[agents] = self._distances(goals)
        cells = goals[:, 0] * self._grid.width + goals[:, 1]
        for i, c in zip(agents.tolist(), cells.tolist(), strict=True):
            self.goals[i] = c

    def step(self, cur: list[int], active: list[bool], blocked: set[int]) -> list[int]:
        """Every agent's next cell from ``cur`` (inactive agents keep theirs).

        Agents decide in decreasing priority, each calling PIBT: candidates are its cell
        and its free neighbours, by distance to its goal, ties by a fresh seeded draw; a
        candidate is skipped if taken for the next step, in ``blocked``, or held by the
        agent whose next cell is this agent's cell (no swaps). Taking a cell held by an
        agent that has not decided makes that agent decide next (priority inheritance);
        if it cannot move, the candidate is given up and the next one tried
        (backtracking). An agent with no candidate left stays.

        With ``swap`` (LaCAM*'s swap technique), an agent whose best candidate would make it
        push another agent along a corridor that the two must pass each other in, or which
        would leave the agent behind it needing to pass it, tries its candidates in reverse
        order instead (:meth:`_swap_partner`), and on getting the first of them pulls that
        agent into the cell it leaves: repeated over steps, the pair backs out to a cell
        where they can pass.
        """
        n = len(cur)
        self.steps += 1
        if self._compiled is not None:
            tie_draws = self._rng.random((n, 5))
            out: list[int] = self._compiled.pibt_step(
                self._graph, self._dist, cur, active, self.priority, self.goals, blocked,
                tie_draws, self.swap,
            )  # fmt: skip
            self._count_compiled()
            return out
        occ_now = {cur[i]: i for i in range(n) if active[i]}
        occ_next: dict[int, int] = {}
        nxt = [-1] * n
        tie = self._rng.random((n, 5)).tolist()
        order = sorted((i for i in range(n) if active[i]), key=lambda i: -self.priority[i])
        limit = sys.getrecursionlimit()
        sys.setrecursionlimit(max(limit, len(order) + 1000))  # a chain may hold every agent
        try:
            for i in order:
                if nxt[i] < 0:
                    self._pibt(i, cur, nxt, occ_now, occ_next, blocked, tie)
        finally:
            sys.setrecursionlimit(limit)
        for i in order:
            if nxt[i] == self.goals[i]:
                self.priority[i] -= math.floor(self.priority[i])
            else:
                self.priority[i] += 1.0
        return [nxt[i] if active[i] else cur[i] for i in range(n)]

    def rollout(
        self, cur: list[int], steps: int, deadline: float | None, *, disappear: bool
    ) -> np.ndarray:
        """:meth:`step` on the static map from ``cur`` until every agent stands on its goal
        (``disappear``: has arrived, and left) or ``steps`` steps; the cells visited.

        Returns
        -------
        numpy.ndarray of int64, shape (steps taken + 1, agents)
            Row ``t`` holds every agent's cell at time ``t`` (row 0 is ``cur``); with
            ``disappear``, -1 once the agent has left (an agent starting on its goal has
            arrived at time 0). The compiled core runs :data:`ROLLOUT_CHUNK` steps per
            call and draws their tie-breakers at once: the same numbers as step by step,
            so the same cells, but the stream is left further on.

        Raises
        ------
        TimeoutError
            If ``deadline`` (a ``time.perf_counter()`` value) passes between steps (the
            compiled core: between chunks).
        """
        n = len(cur)
        active = [not (disappear and c == g) for c, g in zip(cur, self.goals, strict=True)]
        rows = [np.array(cur, dtype=np.int64).reshape(1, n)]
        compiled = self._compiled
        done = 0
        while done < steps:
            if not any(a and c != g for a, c, g in zip(active, cur, self.goals, strict=True)):
                break
            if deadline is not None and time.perf_counter() > deadline:
                raise TimeoutError("pibt: deadline passed")
            if compiled is None:
                cur = self.step(cur, active, set())
                rows.append(np.array([[c if a else -1 for c, a in zip(cur, active, strict=True)]]))
                for i in range(n):
                    active[i] = active[i] and not (disappear and cur[i] == self.goals[i])
                done += 1
                continue
            ties = self._rng.random((min(ROLLOUT_CHUNK, steps - done), n, 5))
            taken, visits, cur, active = compiled.pibt_rollout(
                self._graph, self._dist, cur, active, self.priority, self.goals, ties,
                self.swap, disappear,
            )  # fmt: skip
            self.steps += taken
            self._count_compiled()
            rows.append(visits[:taken])
            done += taken
            if taken < len(ties):
                break
        return np.concatenate(rows).astype(np.int64, copy=False)

    def _count_compiled(self) -> None:
        """Move the compiled step's counters into this run's."""
        graph = self._graph
        self.inherits += graph.inherits
        self.backtracks += graph.backtracks
        self.swaps += graph.swaps
        self.steps += graph.steps  # the generator's steps (ConstrainedPIBT.generate)
        graph.inherits = graph.backtracks = graph.swaps = graph.steps = 0

    def _pibt(
        self,
        i: int,
        cur: list[int],
        nxt: list[int],
        occ_now: dict[int, int],
        occ_next: dict[int, int],
        blocked: set[int],
        tie: list[list[float]],
    ) -> bool:
        here = cur[i]
        cands = [here, *self._nbrs[here]]
        di, ti = self._dist[i], tie[i]
        keys = sorted(range(len(cands)), key=lambda k: (int(di[cands[k]]), ti[k]))
        ranked = [cands[k] for k in keys]
        partner = self._swap_partner(i, here, ranked[0], occ_now, nxt) if self.swap else None
        if partner is not None:
            ranked.reverse()  # move away from the partner, which follows
        for rank, v in enumerate(ranked):
            if v in occ_next or v in blocked:
                continue
            j = occ_now.get(v)
            if j is not None and j != i and nxt[j] == here:
                continue  # a swap with the agent that is moving into this one's cell
            nxt[i] = v
            occ_next[v] = i
            if j is not None and j != i and nxt[j] < 0:
                self.inherits += 1
                if not self._pibt(j, cur, nxt, occ_now, occ_next, blocked, tie):
                    self.backtracks += 1  # j stays in v (it took v back): try the next cell
                    continue
            if rank == 0 and partner is not None and nxt[partner] < 0 and here not in occ_next:
                nxt[partner] = here  # pulled into the cell this agent leaves
                occ_next[here] = partner
                self.swaps += 1
            return True
        nxt[i] = here
        occ_next[here] = i
        return False

    def _swap_partner(
        self, i: int, here: int, best: int, occ_now: dict[int, int], nxt: list[int]
    ) -> int | None:
        """The agent that ``i`` (at ``here``, best candidate ``best``) should pull instead of
        pushing, or None (LaCAM*'s swap, Okumura IJCAI 2023).

        Two cases: the agent ``j`` on ``best`` has not decided, and pushing it ahead of
        ``i`` ends with the two needing to pass each other (:meth:`_must_swap`); or an agent
        ``k`` on another neighbour of ``here``, were it on ``here`` with ``i`` on ``best``,
        would have to pass ``i``. Either way the pair must be able to back out from
        ``here``, away from ``best``, to a cell where they can pass (:meth:`_can_swap`).
        The corridor checks read the static map and the agents' cells now (not the cells
        blocked for the step).
        """
        if best == here:
            return None
        j = occ_now.get(best)
        if (
            j is not None
            and nxt[j] < 0
            and self._must_swap(i, j, here, best, occ_now)
            and self._can_swap(best, here, occ_now)
        ):
            return j
        for u in self._nbrs[here]:
            k = occ_now.get(u)
            if k is None or u == best:
                continue
            if self._must_swap(k, i, here, best, occ_now) and self._can_swap(best, here, occ_now):
                return k
        return None

    def _ways_on(self, v: int, back: int, occ_now: dict[int, int]) -> tuple[int, int]:
        """How many neighbours of ``v`` an agent there can step to other than ``back``, and
        the last of them (-1 if none); a dead end held by the agent whose goal it is does
        not count (it will not make way)."""
        count, last = 0, -1
        for u in self._nbrs[v]:
            if u == back:
                continue
            a = occ_now.get(u)
            if len(self._nbrs[u]) == 1 and a is not None and self.goals[a] == u:
                continue
            count += 1
            last = u
        return count, last

    def _must_swap(
        self, pusher: int, puller: int, at_pusher: int, at_puller: int, occ_now: dict[int, int]
    ) -> bool:
        """Whether ``pusher`` (at ``at_pusher``) pushing ``puller`` (at ``at_puller``) ahead
        of it, along the corridor while that brings the pusher closer to its goal, ends with
        the puller wanting to come back past the pusher."""
        dp, dq = self._dist[pusher], self._dist[puller]
        vp, vq = at_pusher, at_puller
        while int(dp[vq]) < int(dp[vp]):
            count, ahead = self._ways_on(vq, vp, occ_now)
            if count >= 2:
                return False  # the puller can step aside there
            if count == 0:
                break  # a dead end
            vp, vq = vq, ahead
        return int(dq[vp]) < int(dq[vq]) and (int(dp[vp]) == 0 or int(dp[vq]) < int(dp[vp]))

    def _can_swap(self, at_pusher: int, at_puller: int, occ_now: dict[int, int]) -> bool:
        """Whether the puller (at ``at_puller``) backing away from the pusher (at
        ``at_pusher``) along the corridor reaches a cell with two ways on, where they can
        pass; the walk ends where it began on a ring."""
        vp, vq = at_pusher, at_puller
        while vq != at_pusher:
            count, ahead = self._ways_on(vq, vp, occ_now)
            if count >= 2:
                return True
            if count == 0:
                return False
            vp, vq = vq, ahead
        return False

    def stats(self) -> dict[str, float | int]:
        """``steps``, ``inherits``, ``backtracks`` and ``swaps`` (agents pulled by the swap
        technique) so far."""
        return {
            "steps": self.steps,
            "inherits": self.inherits,
            "backtracks": self.backtracks,
            "swaps": self.swaps,
        }


class PIBT(Policy):
    """PIBT (Okumura et al., AIJ 2022): priority inheritance with backtracking, one step at a time.

    Each step every active agent moves to a neighbour or stays, in decreasing priority
    (steps since it last stood on its goal, ties by a seeded random value), preferring
    cells closer to its goal on the static map; an agent that wants the cell of one that
    has not decided makes it decide first (priority inheritance) and tries its next cell
    if that one cannot move (backtracking). The joint move never has vertex or swap
    conflicts among the agents (rotations are allowed, as in the simulator). With
    ``at_goal = "stay"`` agents on their goals keep taking part and may be pushed off. The
    goals are the observation's: in lifelong runs (``at_goal = "restart"``, PIBT's
    "iterative MAPF") an agent heads for each new goal from the step it is given, its
    priority counting from the step it reached the last one.
    PIBT is not complete but reaches the goals on most instances.

    Our addition, for dynamic worlds (``handles_dynamic``): with global observability the
    cells held now by dynamic obstacles (and by agents no longer deciding) are treated as
    blocked for the step. Obstacles move at the same time, so an agent may still enter a
    cell an obstacle enters; the simulator rolls both back and counts a collision.

    Parameters
    ----------
    seed : int, default 0
        Mixed into the instance's solver stream (initial priorities, ties among cells).
    swap : bool, default False
        Add the swap technique of LaCAM* (Okumura, IJCAI 2023; :meth:`PIBTCore.step`): two
        agents that must pass each other in a corridor back out to a cell where they can.
        False is PIBT as the AIJ 2022 paper has it.
    """

    observability: ClassVar[Observability] = "global"
    handles_dynamic: ClassVar[bool] = True

    def __init__(self, *, seed: int = 0, swap: bool = False) -> None:
        self.seed = check_seed(seed)
        self.swap = check_flag("swap", swap)
        self._core: PIBTCore | None = None
        self._w = 1

    def reset(self, problem: Problem) -> None:
        """Fresh priorities, distance maps and counters."""
        self._core = PIBTCore(problem, self.seed, swap=self.swap)
        self._w = problem.grid.width

    def act(self, obs: Observation) -> np.ndarray:
        """One PIBT step from the observed positions."""
        if self._core is None:
            raise RuntimeError("PIBT.act called before reset")
        n, w = obs.num_agents, self._w
        active = np.asarray(obs.active, dtype=bool)
        cur = obs.positions[:, 0] * w + obs.positions[:, 1]
        goals = obs.goals[:, 0] * w + obs.goals[:, 1]
        changed = np.flatnonzero(goals != np.asarray(self._core.goals, dtype=np.int64))
        self._core.set_goals(changed, obs.goals[changed])
        emap = obs.entity_map().ravel()
        cells = np.flatnonzero(emap >= 0)
        ids = emap[cells]
        agent = ids < n
        mine = np.zeros(len(ids), dtype=bool)
        mine[agent] = active[ids[agent]]
        blocked = set(cells[~mine].tolist())
        nxt = np.array(self._core.step(cur.tolist(), active.tolist(), blocked), dtype=np.int64)
        actions = np.full(n, IDLE, dtype=np.int64)
        if active.any():
            d = np.stack([nxt // w - cur // w, nxt % w - cur % w], axis=-1)
            actions[active] = actions_of_moves(d[active])
        return actions

    def stats(self) -> dict[str, float | int]:
        """``steps`` (PIBT steps), ``inherits`` (priority inheritances), ``backtracks``
        (inheritances whose agent could not move) and ``swaps`` (agents pulled by the swap
        technique) of the last run."""
        return self._core.stats() if self._core is not None else {}


class PIBTPlanner(Planner):
    """PIBT rolled forward on the static map up to ``max_steps``; its moves are the paths.

    The classic MAPF use of :class:`PIBT`: the same steps with no dynamic obstacles, run
    until every agent stands on its goal (``stay``) or has arrived (``disappear``, where an
    arrived agent leaves), or ``max_steps``. Paths that do not reach every goal are
    returned as they are (the run then fails, it is not an invalid plan).

    Parameters
    ----------
    seed : int, default 0
        Mixed into the instance's solver stream.
    swap : bool, default False
        LaCAM*'s swap technique in every step, as :class:`PIBT`'s ``swap``.
    """

    def __init__(self, *, seed: int = 0, swap: bool = False) -> None:
        self.seed = check_seed(seed)
        self.swap = check_flag("swap", swap)
        self._stats: dict[str, float | int] = {}

    def plan(self, problem: Problem, deadline: float | None = None) -> list[list[Position]]:
        """The cells PIBT visits, one path per agent.

        Raises
        ------
        TimeoutError
            If ``deadline`` (a ``time.perf_counter()`` value) passes between steps.
        """
        core = PIBTCore(problem, self.seed, swap=self.swap)
        grid = problem.grid
        cur = (problem.starts[:, 0] * grid.width + problem.starts[:, 1]).tolist()
        visits = core.rollout(
            cur, problem.max_steps, deadline, disappear=problem.at_goal == "disappear"
        )
        self._stats = core.stats()
        return trimmed_paths(visits, grid.width)

    def stats(self) -> dict[str, float | int]:
        """``steps``, ``inherits``, ``backtracks`` and ``swaps`` of the last plan."""
        return dict(self._stats)
