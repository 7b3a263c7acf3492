"""baselines.arrival: the earliest times at a cell under vertex constraints, against a
search over (cell, time) states."""

from __future__ import annotations

import numpy as np

from baselines.arrival import FAR, Arrivals
from baselines.constraints import Constraints
from baselines.corridor import Corridors
from baselines.env import Env
from mapfbench.grid import Grid
from mapfbench.problem import Problem


def _reference(env: Env, start: int, target: int, cons: Constraints, edge: int) -> int:
    """Layer by layer over time, one cell at a time; past the last constraint, the
    frontier no longer changes what is reachable, so a bounded horizon decides."""
    horizon = cons.max_t + env.cells + 2
    frontier = {start}
    for t in range(horizon):
        if target in frontier:
            return t
        nxt = set()
        for u in frontier:
            for v in env.moves[u]:
                if edge >= 0 and {u, v} == {edge, target}:
                    continue
                if (t + 1) * env.cells + v not in cons.vertex:
                    nxt.add(v)
        frontier = nxt
        if not frontier:
            return FAR
    return FAR


def test_earliest_times_match_a_search_over_cells_and_times() -> None:
    rng = np.random.default_rng(3)
    checked = delayed = 0
    for _ in range(200):
        h, w = int(rng.integers(2, 7)), int(rng.integers(2, 7))
        grid = Grid(rng.random((h, w)) < 0.2)
        free = np.flatnonzero(~np.asarray(grid.blocked).ravel())
        if len(free) < 3:
            continue
        start, target = (int(c) for c in rng.choice(free, size=2, replace=False))
        env = Env(Problem(grid, np.array([divmod(start, w)]), np.array([divmod(target, w)]), 40))
        visits = {
            (int(rng.choice(free)), int(rng.integers(1, 12))) for _ in range(rng.integers(0, 12))
        }
        cons = Constraints(target, env.cells).with_vertices(env.cells, visits)
        corridors = Corridors(env)
        for edge in (-1, *env.moves[target][:-1]):
            dist = corridors.distance(target, -1, edge=edge)
            got = Arrivals(env).earliest(start, target, cons, dist, edge=edge)
            want = _reference(env, start, target, cons, edge)
            assert got == want, (h, w, start, target, sorted(visits), edge)
            checked += 1
            delayed += want != (dist[start] if dist[start] >= 0 else FAR)
    assert checked >= 300 and delayed >= 30  # the constraints matter in many of them
