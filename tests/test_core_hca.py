"""HCA* on the compiled core's reservation table against the Python reference."""

from __future__ import annotations

import math
from typing import Any

import numpy as np

from baselines import native
from baselines.hca import HCAStar, Reservations
from baselines.spacetime import Counters, Env, plan_path
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution
from tests.test_core_equivalence import compiled, needs_core, on_both_cores
from tests.test_core_pibt import _random_problem as pibt_problem

__all__ = ["compiled"]  # the fixture, imported for the tests here

CASES = 300
"""Random instances compared per test."""


def _random_problem(rng: np.random.Generator, crowded: bool) -> Problem:
    """``test_core_pibt``'s random instance (``crowded``: restarts fire), cut to two agents
    where ``check_problem`` would search every joint configuration (seconds in Python, and
    no part of HCA*)."""
    problem = pibt_problem(rng, crowded)
    n = problem.num_agents
    moving = n if problem.at_goal == "disappear" else 0
    if n > 2 and math.perm(problem.grid.free_count + moving, n) <= 20_000 and 5**n <= 20_000:
        problem = Problem(problem.grid, problem.starts[:2], problem.goals[:2],
                          problem.max_steps, at_goal=problem.at_goal, seed=0)  # fmt: skip
    return problem


@needs_core
def test_compiled_hca_plans_equal_the_python_reference_on_random_instances(compiled):
    rng = np.random.default_rng(20261218)
    seen = {"solved": 0, "restarted": 0, "failed": 0, "windowed": 0, "disappear": 0}
    for case in range(CASES):
        problem = _random_problem(rng, crowded=case % 2 == 0)
        window = 0 if rng.random() < 0.5 else int(rng.integers(1, 7))
        restarts = int(rng.integers(0, 4))

        def run() -> tuple[object, dict[str, float | int]]:
            solver = HCAStar(seed=case, window=window, restarts=restarts)  # noqa: B023
            try:
                paths: object = solver.plan(problem)  # noqa: B023
            except NoSolution:
                paths = "no solution"
            except TimeoutError:
                paths = "out of orders"
            return paths, solver.stats()

        fast, slow = on_both_cores(run)
        assert fast == slow, f"case {case}: window {window}, {problem.at_goal}"
        seen["solved"] += isinstance(slow[0], list)
        seen["restarted"] += int(slow[1]["restarts"]) > 0
        seen["failed"] += slow[0] == "out of orders"
        seen["windowed"] += window > 0 and isinstance(slow[0], list)
        seen["disappear"] += problem.at_goal == "disappear" and isinstance(slow[0], list)
    # the cases exercise solved plans, restarts, exhausted orders, WHCA* and both goal rules
    assert seen["solved"] > CASES // 2 and min(seen.values()) > 10, seen


@needs_core
def test_compiled_reservations_hold_the_python_tables(compiled):
    # overlapping random walks, some jumping between cells or starting before the first
    # (which the table's dense bytes cannot hold: it falls back to its maps)
    rng = np.random.default_rng(20261219)
    found = 0
    for case in range(CASES):
        env = Env(_random_problem(rng, crowded=True))
        steps = []  # (path, t0, rest)
        for _ in range(int(rng.integers(1, 8))):
            cell = int(rng.choice(env.starts))
            path = [cell]
            for _ in range(int(rng.integers(0, 12))):
                jump = rng.random() < 0.02
                cell = int(rng.choice(env.goals if jump else env.moves[cell]))
                path.append(cell)
            steps.append((tuple(path), int(rng.integers(0, 5)), bool(rng.random() < 0.5)))
        agent = int(rng.integers(0, env.n))

        def run() -> tuple[Any, ...]:
            res = Reservations(env)  # noqa: B023
            for path, t0, rest in steps:  # noqa: B023
                res.reserve(path, t0=t0, rest=rest)
            cons = res.constraints(agent)  # noqa: B023
            counters = Counters()
            planned = plan_path(env, agent, cons, counters=counters)  # noqa: B023
            return (res.table is None, res.vertex, res.edge, res.rest, res.max_t, cons.max_t,
                    cons.rest_max, cons.goal_last, cons.rest is None, planned,
                    counters.ll_expanded)  # fmt: skip

        fast, slow = on_both_cores(run)
        assert fast[0] is False and slow[0] is True  # one table in the core, one in Python
        assert fast[1:] == slow[1:], f"case {case}"
        found += slow[-2] is not None
    assert CASES // 3 < found < CASES


@needs_core
def test_the_python_loop_reads_the_compiled_tables_views(compiled):
    # constraints made from the compiled table hold views of its maps; the Python search
    # reads them as the sets and dict of a Python table with the same reservations
    rng = np.random.default_rng(20261220)
    rested = 0
    for case in range(CASES // 3):
        env = Env(_random_problem(rng, crowded=True))
        fast = Reservations(env)
        with native.python_reference():
            slow = Reservations(env)
            for i in range(1, env.n):
                found = plan_path(env, i, slow.constraints(i))
                if found is not None:
                    fast.reserve(found[0], rest=env.stay)
                    slow.reserve(found[0], rest=env.stay)
            results = []
            for res in (fast, slow):
                counters = Counters()
                results.append((plan_path(env, 0, res.constraints(0), counters=counters),
                                counters.ll_expanded))  # fmt: skip
        assert fast.table is not None and slow.table is None
        assert results[0] == results[1], f"case {case}"
        rested += bool(slow.rest)
    assert rested > 10
