"""The compiled PIBT step against the Python reference: the same moves, priorities, counters."""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import numpy as np
import pytest

from baselines.lacam import ConstrainedPIBT, LaCAM
from baselines.pibt import ROLLOUT_CHUNK, PIBTCore, PIBTPlanner
from mapfbench.grid import Grid
from mapfbench.problem import AtGoal, Problem
from mapfbench.solvers import NoSolution, Planner, make
from tests.test_core_equivalence import compiled, needs_core, on_both_cores

__all__ = ["compiled"]  # the fixture, imported for the tests here

CASES = 300
"""Random instances compared per test."""


def _random_problem(rng: np.random.Generator, crowded: bool) -> Problem:
    """A random grid, densely packed with agents when ``crowded`` (many inheritances)."""
    rows, cols = int(rng.integers(3, 10)), int(rng.integers(3, 10))
    blocked = rng.random((rows, cols)) < float(rng.uniform(0.0, 0.3))
    free = np.argwhere(~blocked)
    if len(free) < 3:
        blocked[:] = False
        free = np.argwhere(~blocked)
    top = len(free) - 1 if crowded else min(len(free) - 1, 6)
    n = int(rng.integers(max(1, top // 2), top + 1))
    starts = free[rng.choice(len(free), size=n, replace=False)]
    goals = free[rng.choice(len(free), size=n, replace=False)]
    at_goal: AtGoal = "stay" if rng.random() < 0.6 else "disappear"
    return Problem(Grid(blocked), starts, goals, 4 * (rows + cols), at_goal=at_goal, seed=0)


@pytest.mark.parametrize("swap", [False, True])
@needs_core
def test_compiled_steps_equal_the_python_reference_on_random_instances(compiled, swap):
    rng = np.random.default_rng(20261222)
    inherits = backtracks = swaps = 0
    for case in range(CASES):
        problem = _random_problem(rng, crowded=case % 2 == 0)
        grid, n = problem.grid, problem.num_agents
        free = np.flatnonzero(~grid.blocked.ravel())
        start = (problem.starts[:, 0] * grid.width + problem.starts[:, 1]).tolist()
        draws = np.random.default_rng(case)
        plan = []  # per step: the active agents, blocked cells, new goals
        for _ in range(int(draws.integers(1, 12))):
            active = (draws.random(n) < 0.9).tolist()
            blocked = set(draws.choice(free, size=int(draws.integers(0, 3))).tolist())
            movers = np.flatnonzero(draws.random(n) < 0.1)
            goals = np.argwhere(~grid.blocked)[draws.choice(len(free), size=len(movers))]
            plan.append((active, blocked - set(start), movers, goals))

        def run() -> tuple[list[list[int]], list[float], dict[str, float | int]]:
            core = PIBTCore(problem, seed=case, swap=swap)  # noqa: B023
            cur, seen = list(start), []  # noqa: B023
            for active, blocked, movers, goals in plan:  # noqa: B023
                core.set_goals(movers, goals)
                cur = core.step(cur, active, blocked - set(cur))
                seen.append(cur)
            return seen, core.priority.tolist(), core.stats()

        fast, slow = on_both_cores(run)
        assert fast == slow, f"case {case}"
        inherits += int(slow[2]["inherits"])
        backtracks += int(slow[2]["backtracks"])
        swaps += int(slow[2]["swaps"])
    assert inherits > CASES and backtracks > 20, (inherits, backtracks)
    assert swaps > 20 if swap else swaps == 0, swaps


@pytest.mark.parametrize("swap", [False, True])
@needs_core
def test_compiled_lacam_generator_equals_the_python_reference(compiled, swap):
    rng = np.random.default_rng(20261223)
    outcomes = {"none": 0, "config": 0}
    for case in range(CASES):
        problem = _random_problem(rng, crowded=case % 2 == 0)
        grid, n = problem.grid, problem.num_agents
        cur = tuple((problem.starts[:, 0] * grid.width + problem.starts[:, 1]).tolist())
        draws = np.random.default_rng(case)
        priority = draws.random(n).tolist()
        order = sorted(range(n), key=lambda i: -priority[i])
        calls = []
        for _ in range(4):
            fixed = {}
            for i in draws.choice(n, size=int(draws.integers(0, min(n, 3) + 1)), replace=False):
                options = [cur[i], *grid.neighbor_lists[cur[i]]]
                fixed[int(i)] = int(options[int(draws.integers(0, len(options)))])
            calls.append(fixed)

        def run() -> tuple[list[Any], dict[str, float | int]]:
            core = ConstrainedPIBT(problem, seed=case, swap=swap)  # noqa: B023
            made = [core.generate(cur, order, tuple(f), tuple(f.values())) for f in calls]  # noqa: B023
            return made, core.stats()

        fast, slow = on_both_cores(run)
        assert fast == slow, f"case {case}"
        for config in slow[0]:
            outcomes["none" if config is None else "config"] += 1
    assert outcomes["none"] > 50 and outcomes["config"] > 200, outcomes


TIMES = ("first_solution_s",)
"""Stats that are clock readings, not results."""


PLANNERS: dict[str, Callable[[], Planner]] = {
    "pibt planner": PIBTPlanner,
    "pibt planner seed=3": lambda: PIBTPlanner(seed=3),
    "pibt planner swap": lambda: PIBTPlanner(swap=True),
    "lacam": lambda: _planner("lacam"),
    "lacam:star=false": lambda: _planner("lacam:star=false"),
    "lacam:star=false,swap=false": lambda: _planner("lacam:star=false,swap=false"),
}


def _planner(spec: str) -> Planner:
    solver = make(spec)
    assert isinstance(solver, Planner)
    return solver


@pytest.mark.parametrize("name", list(PLANNERS))
@needs_core
def test_pibt_and_lacam_plan_the_same_on_both_cores(compiled, name):
    rng = np.random.default_rng(20261224)
    solved = 0
    for case in range(60):
        lacam = name.startswith("lacam")
        problem = _random_problem(rng, crowded=case % 3 == 0 and not lacam)
        if lacam and problem.at_goal != "stay":
            continue  # LaCAM plans for stay only

        def run() -> tuple[object, dict[str, Any]]:
            return _outcome(PLANNERS[name](), problem, 0.2)  # noqa: B023

        fast, slow = on_both_cores(run)
        star = lacam and "star=false" not in name
        stopped = star and 0 in (fast[1].get("optimal"), slow[1].get("optimal"))
        if stopped or "timeout" in (fast[0], slow[0]):
            continue  # stopped by the clock: the plan depends on the machine's speed
        assert fast == slow, f"{name}, case {case}"
        solved += isinstance(slow[0], list)
    assert solved > 10


def _outcome(solver: Any, problem: Problem, seconds: float) -> tuple[object, dict[str, Any]]:
    """The plan (or "no solution" / "timeout") and the stats without clock readings."""
    try:
        paths: object = solver.plan(problem, time.perf_counter() + seconds)
    except NoSolution:
        paths = "no solution"
    except TimeoutError:
        paths = "timeout"
    return paths, {k: v for k, v in solver.stats().items() if k not in TIMES}


def _stay_problem(rng: np.random.Generator, side: int, fill: float) -> Problem:
    """A random square grid with ``fill`` of its free cells held by agents (stay mode)."""
    blocked = rng.random((side, side)) < 0.15
    free = np.argwhere(~blocked)
    n = max(2, int(fill * len(free)))
    starts = free[rng.choice(len(free), size=n, replace=False)]
    goals = free[rng.choice(len(free), size=n, replace=False)]
    return Problem(Grid(blocked), starts, goals, 20 * side, at_goal="stay", seed=0)


@pytest.mark.parametrize("star", [False, True])
@needs_core
def test_the_compiled_lacam_search_equals_the_python_loop(compiled, star):
    """The compiled search (src/core/lacam.cpp) and LaCAM.plan's Python loop on crowded
    instances, larger ones for plain LaCAM and LaCAM* searched to exhaustion: the same
    plans and stats (clock readings aside), solved or proved unsolvable."""
    rng = np.random.default_rng(20261225)
    seen = {"solved": 0, "no solution": 0, "improved": 0, "stopped": 0, "deep": 0}
    for case in range(30):
        if star:
            problem = _stay_problem(rng, int(rng.integers(2, 5)), float(rng.uniform(0.3, 0.8)))
        else:
            problem = _stay_problem(rng, int(rng.integers(5, 15)), float(rng.uniform(0.2, 0.7)))

        def run() -> tuple[object, dict[str, Any]]:
            solver = LaCAM(seed=case, star=star, swap=case % 3 != 0)  # noqa: B023
            return _outcome(solver, problem, 5.0)  # noqa: B023

        fast, slow = on_both_cores(run)
        if "timeout" in (fast[0], slow[0]) or (
            star and 0 in (fast[1]["optimal"], slow[1]["optimal"])
        ):
            seen["stopped"] += 1
            continue  # stopped by the clock: the plan depends on the machine's speed
        assert fast == slow, f"case {case}"
        if isinstance(slow[0], list):
            seen["solved"] += 1
            seen["improved"] += slow[1]["final_cost"] < slow[1]["first_cost"]
        else:
            seen["no solution"] += 1
        seen["deep"] += slow[1]["high_nodes"] > 200
    assert seen["solved"] > 15 and seen["deep"] > 0 and seen["stopped"] < 15, seen
    assert seen["improved"] > 0 if star else seen["no solution"] > 0, seen


@pytest.mark.parametrize("swap", [False, True])
@needs_core
def test_the_compiled_rollout_crosses_its_chunks_as_the_reference_steps(compiled, swap):
    rng = np.random.default_rng(20261218)
    steps = 3 * ROLLOUT_CHUNK + 5
    long_runs = 0
    for case in range(40):
        p = _random_problem(rng, crowded=True)
        problem = Problem(p.grid, p.starts, p.goals, steps, at_goal=p.at_goal, seed=case)

        def run() -> tuple[list[list[tuple[int, int]]], dict[str, Any]]:
            planner = PIBTPlanner(seed=case, swap=swap)  # noqa: B023
            return planner.plan(problem), planner.stats()  # noqa: B023

        fast, slow = on_both_cores(run)
        assert fast == slow, f"case {case}"
        long_runs += slow[1]["steps"] > 2 * ROLLOUT_CHUNK
    assert long_runs > 0  # some runs ran into the third chunk
