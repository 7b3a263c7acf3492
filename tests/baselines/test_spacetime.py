"""Tests of the shared low level: space-time A*, its focal variant, conflicts and MDDs."""

from __future__ import annotations

import itertools
import time

import numpy as np
import pytest

from baselines.mdd import (
    CARDINAL,
    NON_CARDINAL,
    classify,
    dependent,
    mdd_levels,
    min_vertex_cover,
    min_weighted_vertex_cover,
)
from baselines.spacetime import (
    EDGE,
    TARGET,
    VERTEX,
    ConflictTable,
    Constraints,
    Counters,
    Env,
    check_problem,
    exhaustive_unsolvable,
    plan_path,
)
from baselines.treesearch import without_gc
from mapfbench.grid import Grid
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution
from tests.baselines.instances import grid_of, problem_of


def _env(rows, starts, goals, at_goal="stay", max_steps=60) -> Env:
    return Env(problem_of(rows, starts, goals, at_goal=at_goal, max_steps=max_steps))


def _cells(env: Env, path) -> list[tuple[int, int]]:
    return [env.pos(c) for c in path]


def _valid(env: Env, path, agent: int) -> bool:
    """Starts at the start, ends at the goal, moves one free step (or waits) at a time."""
    if path[0] != env.starts[agent] or path[-1] != env.goals[agent]:
        return False
    return all(b in env.moves[a] for a, b in itertools.pairwise(path))


def _brute_cost(env: Env, agent: int, cons: Constraints) -> int | None:
    """Cheapest path under ``cons`` by breadth-first search over (cell, time)."""
    N = env.cells
    goal = env.goals[agent]
    frontier = {env.starts[agent]}
    for t in range(env.horizon + 1):
        for c in frontier:
            if c != goal:
                continue
            if not env.stay:
                return t
            later = [k // N for k in cons.vertex if k % N == goal and k // N >= t]
            if not later:
                return t
        nxt = set()
        for c in frontier:
            if not env.stay and c == goal:
                continue
            for nc in env.moves[c]:
                if ((t + 1) * N + nc) in cons.vertex:
                    continue
                if nc != c and (((t + 1) * N + c) * N + nc) in cons.edge:
                    continue
                if cons.rest and nc in cons.rest and t + 1 >= cons.rest[nc]:
                    continue
                if not env.stay and nc == goal:
                    nxt.add(nc)  # arriving ends the path; checked next round
                    continue
                nxt.add(nc)
        frontier = nxt
    return None


CORRIDOR = ["........"]
OPEN = ["......", "......", "......", "......"]


def test_unconstrained_path_is_shortest_and_reports_its_cost_as_f_min():
    env = _env(OPEN, [(0, 0)], [(3, 5)])
    path, fmin = plan_path(env, 0, Constraints(env.goals[0], env.cells))
    assert _valid(env, path, 0)
    assert len(path) - 1 == 8 == fmin


def test_vertex_constraint_forces_a_wait_or_detour_of_optimal_cost():
    env = _env(CORRIDOR, [(0, 0)], [(0, 5)])
    N = env.cells
    cons = Constraints(env.goals[0], N).with_vertex(N, env.starts[0] + 2, 2)
    path, fmin = plan_path(env, 0, cons)
    assert _valid(env, path, 0)
    assert path[2] != env.starts[0] + 2
    assert len(path) - 1 == 6 == _brute_cost(env, 0, cons) == fmin


def test_edge_constraint_forbids_that_move_only():
    env = _env(CORRIDOR, [(0, 0)], [(0, 3)])
    N = env.cells
    cons = Constraints(env.goals[0], N).with_edge(N, 1, 2, 2)  # no 1 -> 2 arriving at t=2
    path, _ = plan_path(env, 0, cons)
    assert _valid(env, path, 0)
    assert (path[1], path[2]) != (1, 2)
    assert len(path) - 1 == _brute_cost(env, 0, cons) == 4


def test_stay_agent_finishes_only_after_the_last_constraint_on_its_goal():
    env = _env(OPEN, [(0, 0)], [(0, 2)], at_goal="stay")
    N = env.cells
    cons = Constraints(env.goals[0], N).with_vertex(N, env.goals[0], 7)
    path, _ = plan_path(env, 0, cons)
    assert _valid(env, path, 0)
    assert len(path) - 1 == 8  # on the goal at 8 and ever after, never at 7
    assert path[7] != env.goals[0]


def test_disappearing_agent_never_crosses_its_goal_before_arriving():
    # the only way around the constrained cell passes the goal: going through it is arriving
    env = _env(["....", "@@.@"], [(0, 0)], [(0, 2)], at_goal="disappear")
    N = env.cells
    cons = Constraints(env.goals[0], N).with_vertex(N, env.goals[0], 2)
    path, _ = plan_path(env, 0, cons)
    assert _valid(env, path, 0)
    assert env.goals[0] not in path[:-1]
    assert len(path) - 1 == 3 == _brute_cost(env, 0, cons)


def test_constraint_on_the_start_at_time_zero_has_no_path():
    env = _env(CORRIDOR, [(0, 0)], [(0, 5)])
    N = env.cells
    cons = Constraints(env.goals[0], N).with_vertex(N, env.starts[0], 0)
    assert plan_path(env, 0, cons) is None


def test_path_longer_than_max_steps_is_refused():
    env = _env(CORRIDOR, [(0, 0)], [(0, 7)], max_steps=6)
    assert plan_path(env, 0, Constraints(env.goals[0], env.cells)) is None


def test_rest_constraint_bars_the_cell_from_its_time_on():
    env = _env(["....", ".@@.", "...."], [(0, 0)], [(0, 3)])
    N = env.cells
    cons = Constraints(env.goals[0], N).with_rest(1, 1)  # (0, 1) barred from t=1 on
    path, _ = plan_path(env, 0, cons)
    assert 1 not in path[1:]
    assert len(path) - 1 == _brute_cost(env, 0, cons) == 7
    later = Constraints(env.goals[0], N).with_rest(1, 2)  # barred only once passed
    assert len(plan_path(env, 0, later)[0]) - 1 == 3


def test_max_len_constraint_is_respected_or_infeasible():
    env = _env(OPEN, [(0, 0)], [(0, 3)])
    N = env.cells
    base = Constraints(env.goals[0], N).with_vertex(N, env.goals[0], 3)
    assert plan_path(env, 0, base.with_max_len(3)) is None
    path, _ = plan_path(env, 0, base.with_max_len(4))
    assert len(path) - 1 == 4


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_random_constraints_give_the_brute_force_optimum(at_goal):
    rng = np.random.default_rng(7)
    rows = ["......", "..@...", "..@.@.", "......"]
    for _ in range(60):
        free = [(r, c) for r in range(4) for c in range(6) if rows[r][c] != "@"]
        s, g = rng.choice(len(free), size=2, replace=False)
        env = _env(rows, [free[s]], [free[g]], at_goal=at_goal, max_steps=20)
        N = env.cells
        cons = Constraints(env.goals[0], N)
        for _ in range(int(rng.integers(0, 8))):
            cell = int(rng.choice([r * 6 + c for r, c in free]))
            t = int(rng.integers(1, 8))
            cons = cons.with_vertex(N, cell, t)
        r = plan_path(env, 0, cons)
        brute = _brute_cost(env, 0, cons)
        if brute is None:
            assert r is None
        else:
            assert r is not None and len(r[0]) - 1 == brute
            assert r[1] <= brute


def test_focal_search_stays_within_w_and_avoids_other_paths():
    env = _env(OPEN, [(1, 0), (0, 3)], [(1, 5), (3, 3)])
    cat = ConflictTable(env)
    cons = [Constraints(env.goals[i], env.cells) for i in range(2)]
    other, _ = plan_path(env, 1, cons[1])
    cat.add(1, other)
    exact, _ = plan_path(env, 0, cons[0])
    focal, fmin = plan_path(env, 0, cons[0], cat=cat, w=1.5)
    assert fmin == 5
    assert len(focal) - 1 <= 1.5 * fmin
    cat.add(0, focal)
    assert cat.detect(0) == []
    assert _valid(env, exact, 0)


def test_deadline_in_the_past_stops_a_long_search():
    env = Env(Problem(Grid(np.zeros((40, 40), dtype=bool)), [(0, 0)], [(39, 39)], 400))
    N = env.cells
    # the goal's two neighbours are barred: the search has to exhaust the whole map
    cons = Constraints(env.goals[0], N).with_rest(38 * 40 + 39, 0).with_rest(39 * 40 + 38, 0)
    assert plan_path(env, 0, cons) is None
    with pytest.raises(TimeoutError):
        plan_path(env, 0, cons, deadline=time.perf_counter() - 1.0)


def test_counters_add_up_searches_and_expansions():
    env = _env(OPEN, [(0, 0)], [(3, 5)])
    counters = Counters()
    plan_path(env, 0, Constraints(env.goals[0], env.cells), counters=counters)
    plan_path(env, 0, Constraints(env.goals[0], env.cells), counters=counters)
    assert counters.ll_searches == 2
    assert counters.ll_expanded >= 2 * 8


# -- conflict table ----------------------------------------------------------------------


def test_conflict_table_finds_vertex_swap_and_target_conflicts():
    env = _env(["......"], [(0, 0), (0, 3), (0, 5)], [(0, 3), (0, 0), (0, 4)])
    cat = ConflictTable(env)
    cat.add(0, (0, 1, 2, 3))  # reaches 3 at t=3 and rests
    cat.add(1, (3, 2, 1, 0))  # swaps with 0 between t=1 and t=2
    cat.add(2, (5, 4))  # rests on 4 from t=1
    found = cat.all_conflicts()
    kinds = {(c[1], c[2], c[3]) for c in found}
    assert (EDGE, 0, 1) in kinds or (EDGE, 1, 0) in kinds
    assert all(c[1] in (VERTEX, EDGE, TARGET) for c in found)
    # agent 0 walking past the resting agent 2 would conflict at its goal
    cat.set(0, (0, 1, 2, 3, 4, 3))
    assert any(c[1] == TARGET and c[2] == 2 and c[3] == 0 and c[0] == 4 for c in cat.detect(0))


def test_conflict_table_sync_restores_the_same_index():
    env = _env(OPEN, [(0, 0), (3, 5)], [(3, 5), (0, 0)])
    cat = ConflictTable(env)
    a, b = (0, 1, 2), (23, 22, 21)
    cat.sync([a, b])
    before = (dict(cat.V), dict(cat.E), dict(cat.rest))
    cat.sync([(0, 6, 12), b])
    cat.sync([a, b])
    assert (cat.V, cat.E, cat.rest) == before


def test_conflict_table_index_is_the_paths_masks_and_empties_on_removal():
    env = _env(OPEN, [(0, 0), (3, 5), (1, 1)], [(3, 5), (0, 0), (1, 2)])
    rng = np.random.default_rng(7)
    paths = []
    for agent in range(env.n):  # random walks with waits, so moves and waits mix
        cells = [env.starts[agent]]
        for _ in range(int(rng.integers(1, 12))):
            cells.append(int(rng.choice(env.moves[cells[-1]])))
        paths.append(tuple(cells))
    cat = ConflictTable(env)
    for agent, path in enumerate(paths):
        cat.add(agent, path)
    N = env.cells
    V: dict[int, int] = {}
    E: dict[int, int] = {}
    for agent, path in enumerate(paths):
        for t, c in enumerate(path):
            V[t * N + c] = V.get(t * N + c, 0) | 1 << agent
            if t and path[t - 1] != c:
                k = (t * N + path[t - 1]) * N + c
                E[k] = E.get(k, 0) | 1 << agent
    assert cat.V == V and cat.E == E
    assert cat.max_t == max(len(p) for p in paths) - 1
    for agent in (1, 0, 2):
        cat.remove(agent)
    assert not cat.V and not cat.E and not cat.rest and cat.max_t == -1


def test_target_conflict_of_an_agent_crossing_a_resting_goal():
    env = _env(["....."], [(0, 1), (0, 0)], [(0, 2), (0, 4)])
    cat = ConflictTable(env)
    cat.add(0, (1, 2))
    cat.add(1, (0, 0, 1, 2, 3, 4))
    assert (3, TARGET, 0, 1, 2, -1) in cat.detect(1)


# -- MDDs and heuristics --------------------------------------------------------------


def _all_paths(env: Env, agent: int, cost: int) -> list[tuple[int, ...]]:
    out = []

    def rec(path: list[int]) -> None:
        if len(path) == cost + 1:
            if path[-1] == env.goals[agent]:
                out.append(tuple(path))
            return
        for nc in env.moves[path[-1]]:
            rec([*path, nc])

    rec([env.starts[agent]])
    return out


def test_mdd_levels_are_the_cells_of_all_paths_of_that_cost():
    env = _env(["....", ".@..", "...."], [(0, 0)], [(2, 3)])
    cons = Constraints(env.goals[0], env.cells)
    for cost in (5, 6):
        levels = mdd_levels(env, 0, cons, cost)
        paths = _all_paths(env, 0, cost)
        assert levels is not None
        for t in range(cost + 1):
            assert levels[t] == sorted({p[t] for p in paths})
    assert mdd_levels(env, 0, cons, 4) is None


def test_head_on_conflict_in_a_corridor_is_cardinal_and_dependent():
    env = _env(["....."], [(0, 0), (0, 4)], [(0, 4), (0, 0)])
    cons = [Constraints(env.goals[i], env.cells) for i in range(2)]
    paths = [tuple(range(5)), tuple(range(4, -1, -1))]
    conflict = (2, VERTEX, 0, 1, 2, -1)
    assert classify(env, paths, cons, conflict) == CARDINAL
    la, lb = (mdd_levels(env, i, cons[i], 4) for i in range(2))
    assert dependent(env, 0, la, cons[0], 1, lb, cons[1])


def test_crossing_in_open_space_is_not_cardinal_and_not_dependent():
    env = _env(OPEN, [(0, 0), (0, 2)], [(2, 2), (2, 0)])
    cons = [Constraints(env.goals[i], env.cells) for i in range(2)]
    paths = [plan_path(env, i, cons[i])[0] for i in range(2)]
    la, lb = (mdd_levels(env, i, cons[i], 4) for i in range(2))
    assert not dependent(env, 0, la, cons[0], 1, lb, cons[1])
    conflict = (2, VERTEX, 0, 1, 7, -1)  # the centre, as both go straight through it
    assert classify(env, paths, cons, conflict) == NON_CARDINAL


def test_vertex_covers_match_brute_force():
    rng = np.random.default_rng(3)
    for _ in range(100):
        n = int(rng.integers(1, 7))
        pairs = [p for p in itertools.combinations(range(n), 2) if rng.random() < 0.5]
        weights = {p: int(rng.integers(1, 4)) for p in pairs}
        best = min(
            k
            for k in range(n + 1)
            for s in itertools.combinations(range(n), k)
            if all(u in s or v in s for u, v in pairs)
        )
        assert min_vertex_cover(set(pairs)) == best
        wbest = min(
            sum(x)
            for x in itertools.product(range(4), repeat=n)
            if all(x[u] + x[v] >= w for (u, v), w in weights.items())
        )
        assert min_weighted_vertex_cover(weights) == wbest


# -- instance checks ---------------------------------------------------------------------


def test_two_by_one_swap_is_proved_unsolvable_in_both_modes():
    for at_goal in ("stay", "disappear"):
        p = Problem(grid_of([".."]), [(0, 0), (0, 1)], [(0, 1), (0, 0)], 10, at_goal=at_goal)
        assert exhaustive_unsolvable(p)
        with pytest.raises(NoSolution, match="no joint plan"):
            check_problem(p)


def test_exhaustive_check_accepts_a_solvable_pocket_swap():
    p = Problem(grid_of(["...", "@.@"]), [(0, 0), (0, 2)], [(0, 2), (0, 0)], 20)
    assert not exhaustive_unsolvable(p)
    check_problem(p)


def test_check_problem_rejects_shared_goals_when_agents_stay_and_walled_goals():
    p = Problem(grid_of(["...."]), [(0, 0), (0, 3)], [(0, 1), (0, 1)], 10, at_goal="stay")
    with pytest.raises(NoSolution, match="share the goal"):
        check_problem(p)
    q = Problem(grid_of([".@."]), [(0, 0)], [(0, 2)], 10)
    with pytest.raises(NoSolution, match="cannot reach"):
        check_problem(q)
    r = Problem(grid_of(["...."]), [(0, 0), (0, 0)], [(0, 1), (0, 2)], 10)
    with pytest.raises(ValueError, match="share the start"):
        check_problem(r)


def test_without_gc_restores_the_collector_and_reraises_cleanly():
    import gc

    assert gc.isenabled()

    def boom() -> None:
        raise TimeoutError("late")

    with pytest.raises(TimeoutError, match="late"):
        without_gc(boom)
    assert gc.isenabled()
    assert without_gc(lambda: 3) == 3


def test_the_low_level_pieces_stay_importable_from_spacetime():
    import baselines.spacetime as spacetime
    from baselines import conflicts, constraints, env

    for module in (conflicts, constraints, env):
        for name in module.__all__:
            assert getattr(spacetime, name) is getattr(module, name), name
            assert name in spacetime.__all__, name
