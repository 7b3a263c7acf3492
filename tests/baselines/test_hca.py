"""Tests of cooperative A* with random priorities (`hca`) and its windowed variant."""

from __future__ import annotations

import time

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from baselines.hca import HCAStar, Reservations
from baselines.spacetime import Env
from mapfbench import solvers
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution
from tests.baselines._oracle import execute, random_problem
from tests.baselines.instances import problem_of, soon


def _crowd(seed: int, at_goal: str = "stay", n: int = 14) -> Problem:
    rng = np.random.default_rng(seed)
    problem = random_problem(rng, 8, 8, n, at_goal, density=0.1, max_steps=60)
    assert problem is not None
    return Problem(
        problem.grid,
        problem.starts,
        problem.goals,
        60,
        at_goal=at_goal,
        seed=seed,  # type: ignore[arg-type]
    )


def test_fixed_seed_gives_the_same_plan():
    problem = _crowd(3)
    a = HCAStar(seed=5).plan(problem, soon())
    b = HCAStar(seed=5).plan(problem, soon())
    assert a == b


def test_seeds_draw_different_priority_orders():
    problem = _crowd(4)
    plans = {str(HCAStar(seed=s).plan(problem, soon())) for s in range(6)}
    assert len(plans) > 1


@settings(max_examples=30, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    size=st.integers(3, 10),
    agents=st.integers(1, 12),
    at_goal=st.sampled_from(["stay", "disappear"]),
    window=st.sampled_from([0, 0, 2, 6]),
)
def test_plans_are_conflict_free(seed, size, agents, at_goal, window):
    rng = np.random.default_rng(seed)
    problem = random_problem(rng, size, size, agents, at_goal, density=0.15, max_steps=50)
    if problem is None:
        return
    solver = HCAStar(window=window, restarts=20)
    try:
        paths = solver.plan(problem, soon(2.0))
    except (NoSolution, TimeoutError):
        return
    ok, msg = execute(problem, paths)
    if window:  # WHCA* may stop short of a goal at max_steps, but never conflicts
        assert ok or msg == "not all agents reached their goals", msg
    else:
        assert ok, msg
        assert solver.stats()["cost"] == sum(len(p) - 1 for p in paths)


def test_resting_agent_reserves_its_goal_for_ever():
    problem = problem_of(["....."], [(0, 0)], [(0, 2)])
    env = Env(problem)
    res = Reservations(env)
    res.reserve((0, 1, 2), rest=True)
    assert res.rest == {2: 2}
    other = Problem(problem.grid, np.array([[0, 4]]), np.array([[0, 0]]), 40)
    cons = Reservations(Env(other))
    cons.reserve((0, 1, 2), rest=True)
    # an agent needing to cross cell 2 after t = 2 has no way past the resting one
    from baselines.spacetime import plan_path

    assert plan_path(Env(other), 0, cons.constraints(0)) is None


def test_goal_on_another_agents_only_path_is_solved_by_reordering():
    # agent 0 rests on (0, 2), the only way along the corridor for agent 1: whichever
    # order comes first, HCA* ends with agent 1 passing before agent 0 settles
    rows = [".....", "@@.@@"]
    for seed in range(4):
        problem = problem_of(rows, [(1, 2), (0, 0)], [(0, 2), (0, 4)], seed=seed)
        solver = HCAStar(seed=seed)
        paths = solver.plan(problem, soon())
        ok, msg = execute(problem, paths)
        assert ok, msg


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_pocket_swap_defeats_prioritized_planning(at_goal):
    # Solvable (CBS uses the pocket), but whichever agent goes first takes the straight
    # corridor and the other cannot reach the pocket in time: HCA* is incomplete, and
    # says so by running out of priority orders rather than by claiming no solution.
    problem = problem_of([".....", "@@.@@"], [(0, 0), (0, 4)], [(0, 4), (0, 0)], at_goal=at_goal)
    with pytest.raises(TimeoutError, match="incomplete"):
        HCAStar(restarts=3).plan(problem, soon())


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_swap_with_room_to_dodge_succeeds(at_goal):
    # the pocket is one step from the second agent: it steps aside in time, if it is the
    # one planned second (a restart puts the failing agent first)
    rows = ["......", "@@.@@@"]
    problem = problem_of(rows, [(0, 0), (0, 3)], [(0, 5), (0, 0)], at_goal=at_goal)
    for seed in range(3):
        paths = HCAStar(seed=seed).plan(problem, soon())
        ok, msg = execute(problem, paths)
        assert ok, msg


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_two_by_one_swap_has_no_solution(at_goal):
    problem = problem_of([".."], [(0, 0), (0, 1)], [(0, 1), (0, 0)], at_goal=at_goal)
    with pytest.raises(NoSolution):
        HCAStar().plan(problem, soon())


def test_unsolvable_corridor_stops_after_its_restarts():
    problem = problem_of(["." * 30], [(0, 0), (0, 29), (0, 15)], [(0, 29), (0, 0), (0, 14)])
    solver = HCAStar(restarts=5)
    with pytest.raises(TimeoutError, match="6 priority orders"):
        solver.plan(problem, soon())
    assert solver.stats()["restarts"] == 6


def test_deadline_in_the_past_times_out():
    with pytest.raises(TimeoutError):
        HCAStar().plan(_crowd(1), time.perf_counter() - 1.0)


def test_windowed_plan_reaches_the_goals_on_an_open_map():
    problem = _crowd(2, n=10)
    paths = HCAStar(window=8).plan(problem, soon())
    ok, msg = execute(problem, paths)
    assert ok, msg


@pytest.mark.parametrize("kw", [{"window": -1}, {"restarts": -2}, {"seed": -1}, {"window": 1.5}])
def test_bad_parameters_are_rejected(kw):
    with pytest.raises(ValueError):
        HCAStar(**kw)


def test_registry_builds_hca():
    solver = solvers.make("hca:seed=3,window=4")
    assert isinstance(solver, HCAStar) and solver.seed == 3 and solver.window == 4
