"""Run suite scenarios with the dynamic obstacles' trajectories drawn as random shortest paths.

Usage::

    python scripts/obstacle_ties.py SUITE OUT SCENARIO[,SCENARIO...] SOLVER[;SOLVER...]
    python scripts/obstacle_ties.py --quick   # seconds: one smoke instance, global re-planning

An experiment, not a world of the benchmark: each obstacle follows a shortest path from its
start to its goal that avoids the other obstacles' starts (docs/semantics.md, "Dynamic
obstacles"), and :func:`mapfbench.dynamic._trajectories` takes the one breadth-first search
order gives (on a free map an L: one leg along its start's column or row, then the other).
Here every tie between shortest paths is broken uniformly at random instead (a staircase
on a free map), everything else unchanged, to see whether the L-shaped paths are what makes
our obstacles queue. One worker process, since the replacement lives in this process only;
about 9 minutes for global re-planning on the six random and free groups of
``scenarios/paper/single.toml``.
"""

from __future__ import annotations

import argparse
import dataclasses
import tempfile
from pathlib import Path

import numpy as np
import scipy.sparse
import scipy.sparse.csgraph
from _quick import SMOKE, tiny_suite

import mapfbench.dynamic
from mapfbench.grid import Grid
from mapfbench.runner import run_suite
from mapfbench.scenario import load_suite
from mapfbench.solvers import parse_spec

__all__ = ["main", "random_trajectories"]


def random_trajectories(grid: Grid, starts: np.ndarray, goals: np.ndarray) -> list[np.ndarray]:
    """Like :func:`mapfbench.dynamic._trajectories`, ties broken at random (seeded by starts)."""
    adj = grid.adjacency.tocsr()
    avoiding = mapfbench.dynamic._start_avoiding_graph(grid, starts)
    neighbours = grid.neighbor_lists
    rng = np.random.default_rng(int(np.asarray(starts).sum()))
    paths: list[np.ndarray] = []
    for s, g in zip(np.asarray(starts).tolist(), np.asarray(goals).tolist(), strict=True):
        if s == g:
            paths.append(np.array([s], dtype=np.int64))
            continue
        dist = scipy.sparse.csgraph.shortest_path(avoiding, unweighted=True, indices=s)
        if not np.isfinite(dist[g]):
            dist = scipy.sparse.csgraph.shortest_path(adj, unweighted=True, indices=s)
        cells, v = [g], g
        while v != s:
            options = [u for u in neighbours[v] if dist[u] == dist[v] - 1]
            v = options[int(rng.integers(len(options)))]
            cells.append(v)
        paths.append(np.array(cells[::-1], dtype=np.int64))
    return paths


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("suite", nargs="?")
    parser.add_argument("out", nargs="?")
    parser.add_argument("scenarios", nargs="?", help="comma-separated scenario names")
    parser.add_argument("solvers", nargs="?", help="solver specs separated by ';'")
    parser.add_argument(
        "--quick", action="store_true", help="one instance of the smoke suite's first scenario"
    )
    args = parser.parse_args(argv)
    mapfbench.dynamic._trajectories = random_trajectories
    if args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            suite = tiny_suite(SMOKE)
            spec = parse_spec("global-replanning")
            print(run_suite(suite, Path(tmp) / "results", solvers=[spec], jobs=1))
        return
    if args.solvers is None:
        parser.error("give SUITE OUT SCENARIOS SOLVERS, or --quick")
    suite = load_suite(args.suite)
    names = set(args.scenarios.split(","))
    kept = tuple(s for s in suite.scenarios if s.name in names)
    suite = dataclasses.replace(suite, scenarios=kept)
    specs = [parse_spec(x) for x in args.solvers.split(";")]
    print(run_suite(suite, args.out, solvers=specs, jobs=1))


if __name__ == "__main__":
    main()
