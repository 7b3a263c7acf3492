"""Shortest-path speed: mapfbench distance maps and A* against networkx on a random map.

Run ``python benchmarks/shortest_paths.py`` (a few seconds; ``--quick``: a 30x30 map, 5 pairs
at distance 20, one repeat, for CI). On a 15% random 100x100 map it
times (a) a full distance map from one cell, ``Grid.distance_map`` against
``networkx.single_source_shortest_path_length`` on ``grid_2d_graph`` minus the blocked
nodes, and (b) A* queries between pairs at Manhattan distance 100, ``mapfbench.search.astar``
with its Manhattan heuristic and with a precomputed distance-map heuristic, against
``networkx.astar_path`` with a Manhattan heuristic. It prints the median milliseconds per
query over the repeats and the speed-up over networkx.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable

import networkx as nx
import numpy as np

from mapfbench.generators import place_agents, random_map
from mapfbench.grid import Grid
from mapfbench.search import astar

__all__ = ["main"]


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    """Median wall time of ``fn()`` in milliseconds."""
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append(time.perf_counter() - t0)
    return 1000.0 * statistics.median(times)


def _nx_graph(grid: Grid) -> nx.Graph:
    graph = nx.grid_2d_graph(grid.height, grid.width)
    graph.remove_nodes_from([(int(r), int(c)) for r, c in np.argwhere(grid.blocked)])
    return graph


def main(argv: list[str] | None = None) -> int:
    """Run the benchmark and print its table; returns 1 if a check of the results fails."""
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--size", type=int, default=100, help="map side (default 100)")
    ap.add_argument("--density", type=float, default=0.15, help="static density (0.15)")
    ap.add_argument("--manhattan", type=int, default=100, help="A* pair distance (100)")
    ap.add_argument("--pairs", type=int, default=50, help="A* query pairs (50)")
    ap.add_argument("--repeats", type=int, default=7, help="repeats per measurement (7)")
    ap.add_argument("--seed", type=int, default=0, help="map and pair seed (0)")
    ap.add_argument("--quick", action="store_true", help="30x30, 5 pairs at 20, 1 repeat (CI)")
    args = ap.parse_args(argv)
    if args.quick:
        args.size, args.manhattan, args.pairs, args.repeats = 30, 20, 5, 1

    rng = np.random.default_rng(args.seed)
    grid = random_map(args.size, args.size, args.density, rng)
    graph = _nx_graph(grid)
    starts, goals = place_agents(grid, args.pairs, rng, manhattan=args.manhattan)
    pairs = [
        ((int(s[0]), int(s[1])), (int(g[0]), int(g[1]))) for s, g in zip(starts, goals, strict=True)
    ]
    density = float(grid.blocked.mean())
    print(f"map: random {grid.height}x{grid.width}, density {density:.3f}, seed {args.seed}")

    # (a) full distance map from one cell
    src = pairs[0][0]
    grid.adjacency  # noqa: B018 -- built once per grid and cached, like neighbor tables
    ours_dm = _median_ms(lambda: grid.distance_map(src), args.repeats)
    nx_dm = _median_ms(lambda: nx.single_source_shortest_path_length(graph, src), args.repeats)
    dm = grid.distance_map(src)
    ref = nx.single_source_shortest_path_length(graph, src)
    ok = len(ref) == int((dm >= 0).sum()) and all(dm[p] == d for p, d in ref.items())

    # (b) A* between pairs at the given Manhattan distance
    grid.neighbor_lists  # noqa: B018 -- cached per grid
    heuristics = {g: grid.distance_map(g) for _, g in pairs}

    def manhattan_h(u: tuple[int, int], v: tuple[int, int]) -> int:
        return abs(u[0] - v[0]) + abs(u[1] - v[1])

    def run_ours() -> None:
        for s, g in pairs:
            astar(grid, s, g)

    def run_ours_dm() -> None:
        for s, g in pairs:
            astar(grid, s, g, heuristic=heuristics[g])

    def run_nx() -> None:
        for s, g in pairs:
            nx.astar_path(graph, s, g, heuristic=manhattan_h)

    n = len(pairs)
    ours_a = _median_ms(run_ours, args.repeats) / n
    ours_a_dm = _median_ms(run_ours_dm, args.repeats) / n
    nx_a = _median_ms(run_nx, args.repeats) / n
    for s, g in pairs:
        want = len(nx.astar_path(graph, s, g, heuristic=manhattan_h))
        ok &= len(astar(grid, s, g)) == want
        ok &= len(astar(grid, s, g, heuristic=heuristics[g])) == want

    print(f"{'query':<44}{'ms/query':>10}{'vs networkx':>13}")
    rows = [
        ("distance map: Grid.distance_map", ours_dm, nx_dm / ours_dm),
        ("distance map: networkx BFS", nx_dm, 1.0),
        (f"A* manhattan {args.manhattan}: astar (Manhattan h)", ours_a, nx_a / ours_a),
        (f"A* manhattan {args.manhattan}: astar (distance-map h)", ours_a_dm, nx_a / ours_a_dm),
        (f"A* manhattan {args.manhattan}: networkx.astar_path", nx_a, 1.0),
    ]
    for name, ms, ratio in rows:
        print(f"{name:<44}{ms:>10.3f}{ratio:>12.1f}x")
    print(f"A* pairs: {n}, repeats: {args.repeats}; results agree with networkx: {ok}")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
