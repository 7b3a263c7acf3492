"""Test helpers for the planners: a brute-force joint-search oracle, instances, execution."""

from __future__ import annotations

import heapq
import itertools

import numpy as np

from mapfbench.actions import path_actions
from mapfbench.grid import Grid
from mapfbench.problem import Problem
from mapfbench.sim import Simulator

__all__ = ["execute", "optimal_cost", "random_problem"]


def optimal_cost(problem: Problem, limit: int = 400_000) -> int | None:
    """Minimum sum of arrival times over all joint plans within ``max_steps``, or None.

    Dijkstra over joint states, written independently of the planners. A state is the
    time, every agent's cell and whether it has *finished*: in ``stay`` mode an agent on
    its goal may finish (it then never moves again and stops paying), in ``disappear``
    mode reaching the goal removes it. Each step costs the number of agents not finished.
    Vertex and swap conflicts are forbidden; following is allowed.

    Raises
    ------
    RuntimeError
        After ``limit`` state expansions (the instance is too big for the oracle).
    """
    grid = problem.grid
    w = grid.width
    n = problem.num_agents
    stay = problem.at_goal == "stay"
    nbrs = grid.neighbor_lists
    starts = tuple(int(r) * w + int(c) for r, c in problem.starts.tolist())
    goals = tuple(int(r) * w + int(c) for r, c in problem.goals.tolist())
    horizon = problem.max_steps

    def arrive(cells: tuple[int, ...], done: tuple[bool, ...]) -> tuple[bool, ...]:
        if stay:
            return done
        return tuple(done[i] or cells[i] == goals[i] for i in range(n))

    first = (0, starts, arrive(starts, (False,) * n))
    dist = {first: 0}
    heap = [(0, 0, first)]
    tie = itertools.count(1)
    pops = 0
    while heap:
        d, _, state = heapq.heappop(heap)
        if dist.get(state, 1 << 60) < d:
            continue
        pops += 1
        if pops > limit:
            raise RuntimeError("oracle state limit reached")
        t, cells, done = state
        if stay:  # agents on their goals may finish here, at no cost
            can = [i for i in range(n) if not done[i] and cells[i] == goals[i]]
            for k in range(1, len(can) + 1):
                for sub in itertools.combinations(can, k):
                    ns = (t, cells, tuple(done[i] or i in sub for i in range(n)))
                    if d < dist.get(ns, 1 << 60):
                        dist[ns] = d
                        heapq.heappush(heap, (d, next(tie), ns))
        if all(done):
            return d
        if t >= horizon:
            continue
        paying = sum(not x for x in done)
        present = [i for i in range(n) if stay or not done[i]]
        options = [[cells[i]] if done[i] else [cells[i], *nbrs[cells[i]]] for i in range(n)]
        for move in itertools.product(*options):
            occupied = [move[i] for i in present]
            if len(set(occupied)) != len(occupied):
                continue
            if any(
                move[i] == cells[j] and move[j] == cells[i]
                for i, j in itertools.combinations(present, 2)
            ):
                continue
            ns = (t + 1, move, arrive(move, done))
            cost = d + paying
            if cost < dist.get(ns, 1 << 60):
                dist[ns] = cost
                heapq.heappush(heap, (cost, next(tie), ns))
    return None


def random_problem(
    rng: np.random.Generator,
    height: int,
    width: int,
    agents: int,
    at_goal: str,
    density: float = 0.2,
    max_steps: int = 30,
) -> Problem | None:
    """A random tiny instance on the largest free component, or None if it is too small."""
    grid = Grid(rng.random((height, width)) < density)
    free = np.argwhere(grid.components == 0)
    if len(free) < agents + 1:
        return None
    starts = free[rng.choice(len(free), size=agents, replace=False)]
    goals = free[rng.choice(len(free), size=agents, replace=False)]
    return Problem(grid, starts, goals, max_steps=max_steps, at_goal=at_goal)  # type: ignore[arg-type]


def execute(problem: Problem, paths: list[list[tuple[int, int]]]) -> tuple[bool, str]:
    """Step a plan through the real simulator: (no conflict and all arrived, message)."""
    sim = Simulator(problem)
    arrays = [np.asarray(p, dtype=np.int64) for p in paths]
    horizon = max((len(p) for p in paths), default=1) - 1
    for t in range(horizon):
        # a jump becomes Idle here, and the check below reports the agent off its path
        sim.step(np.array([path_actions(p, t) for p in arrays], dtype=np.int64))
        if sim.step_conflicts:
            return False, f"conflict at t={t}"
        for i, p in enumerate(paths):
            if sim.in_world[i] and tuple(sim.positions[i]) != tuple(p[min(t + 1, len(p) - 1)]):
                return False, f"agent {i} off its path at t={t + 1}"
    ok = bool(sim.reached().all())
    return ok, "" if ok else "not all agents reached their goals"
