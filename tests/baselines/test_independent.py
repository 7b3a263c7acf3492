"""Tests of the independent A* planner (`astar`)."""

from __future__ import annotations

import time

import numpy as np
import pytest

from baselines.independent import IndependentAStar, solver_rng
from mapfbench import solvers
from mapfbench.grid import Grid
from mapfbench.problem import Problem
from mapfbench.sim import Simulator
from mapfbench.solvers import NoSolution
from tests.baselines.instances import grid_of

MAZE = grid_of(
    [
        "..........",
        ".@@@.@@@@.",
        ".@...@....",
        ".@.@@@.@@.",
        "...@...@..",
        "@@.@.@.@.@",
        "...@.@....",
        ".@@@.@@@@.",
        "..........",
    ]
)


def _problem(grid: Grid, starts, goals, seed: int = 0, **kw) -> Problem:
    return Problem(grid, np.array(starts), np.array(goals), max_steps=200, seed=seed, **kw)


def _adjacent_free(grid: Grid, path: list[tuple[int, int]]) -> bool:
    steps = np.abs(np.diff(np.array(path), axis=0)).sum(axis=1)
    return bool((steps == 1).all()) and all(grid.is_free(p) for p in path)


def test_paths_are_shortest_from_start_to_goal():
    starts = [(0, 0), (8, 9), (4, 4), (2, 2), (6, 0)]
    goals = [(8, 9), (0, 0), (6, 8), (4, 8), (0, 9)]
    problem = _problem(MAZE, starts, goals)
    paths = IndependentAStar().plan(problem)
    assert len(paths) == len(starts)
    for path, s, g in zip(paths, starts, goals, strict=True):
        assert path[0] == s
        assert path[-1] == g
        assert _adjacent_free(MAZE, path)
        assert len(path) - 1 == MAZE.distance_map(g)[s]


def test_plan_is_deterministic_for_a_problem_seed():
    open_grid = Grid(np.zeros((8, 8), dtype=bool))
    problem = _problem(open_grid, [(0, 0), (7, 0)], [(7, 7), (0, 7)], seed=11)
    again = _problem(open_grid, [(0, 0), (7, 0)], [(7, 7), (0, 7)], seed=11)
    assert IndependentAStar().plan(problem) == IndependentAStar().plan(again)
    planner = IndependentAStar()
    assert planner.plan(problem) == planner.plan(problem)  # no state carried between runs


def test_problem_seeds_draw_different_shortest_paths_on_an_open_map():
    open_grid = Grid(np.zeros((6, 6), dtype=bool))
    drawn = set()
    for seed in range(8):
        (path,) = IndependentAStar().plan(_problem(open_grid, [(0, 0)], [(5, 5)], seed=seed))
        assert len(path) == 11
        drawn.add(tuple(path))
    assert len(drawn) > 1


def test_seed_parameter_draws_other_paths_on_one_instance():
    open_grid = Grid(np.zeros((6, 6), dtype=bool))
    problem = _problem(open_grid, [(0, 0)], [(5, 5)])
    drawn = {tuple(IndependentAStar(seed=s).plan(problem)[0]) for s in range(8)}
    assert len(drawn) > 1
    assert IndependentAStar(seed=3).plan(problem) == IndependentAStar(seed=3).plan(problem)


def test_solver_rng_depends_on_problem_seed_and_solver_seed():
    open_grid = Grid(np.zeros((2, 2), dtype=bool))
    a = _problem(open_grid, [(0, 0)], [(1, 1)], seed=1)
    b = _problem(open_grid, [(0, 0)], [(1, 1)], seed=2)
    draw = [solver_rng(p, s).random() for p, s in ((a, 0), (a, 0), (b, 0), (a, 1))]
    assert draw[0] == draw[1]
    assert len(set(draw)) == 3


def test_walled_off_goal_raises_no_solution_naming_the_agent():
    grid = grid_of(
        [
            ".....",
            "...@@",
            "...@.",
        ]
    )
    problem = _problem(grid, [(0, 0), (2, 0)], [(0, 4), (2, 4)], name="walled#0")
    with pytest.raises(NoSolution, match=r"walled#0: agent 1 .*\(2, 4\)"):
        IndependentAStar().plan(problem)


def test_past_deadline_times_out():
    problem = _problem(MAZE, [(0, 0)], [(8, 9)])
    with pytest.raises(TimeoutError):
        IndependentAStar().plan(problem, deadline=time.perf_counter() - 1.0)


def test_agent_on_its_goal_gets_a_one_cell_path():
    problem = _problem(MAZE, [(0, 0)], [(0, 0)])
    assert IndependentAStar().plan(problem) == [[(0, 0)]]


def test_head_on_paths_in_a_corridor_conflict_in_the_simulator():
    corridor = Grid(np.zeros((1, 6), dtype=bool))
    problem = _problem(corridor, [(0, 0), (0, 5)], [(0, 5), (0, 0)])
    paths = IndependentAStar().plan(problem)
    # the planner ignores the other agent: both take the only shortest path
    assert paths[0] == [(0, c) for c in range(6)]
    assert paths[1] == [(0, c) for c in range(5, -1, -1)]
    sim = Simulator(problem)
    codes = {(-1, 0): 0, (1, 0): 1, (0, -1): 2, (0, 1): 3}
    conflicts = 0
    for t in range(5):
        actions = np.array([codes[(p[t + 1][0] - p[t][0], p[t + 1][1] - p[t][1])] for p in paths])
        sim.step(actions)
        conflicts += sim.step_conflicts
    assert conflicts > 0


def test_independent_paths_execute_cleanly_when_they_do_not_meet():
    open_grid = Grid(np.zeros((5, 5), dtype=bool))
    problem = _problem(open_grid, [(0, 0), (4, 0)], [(0, 4), (4, 4)])
    paths = IndependentAStar().plan(problem)
    sim = Simulator(problem)
    codes = {(-1, 0): 0, (1, 0): 1, (0, -1): 2, (0, 1): 3}
    for t in range(4):
        sim.step(np.array([codes[(p[t + 1][0] - p[t][0], p[t + 1][1] - p[t][1])] for p in paths]))
        assert sim.step_conflicts == 0
    assert sim.reached().all()


def test_registered_as_astar_with_a_seed_parameter():
    info = solvers.get("astar")
    assert info.factory is IndependentAStar
    assert info.kind == "planner"
    assert set(info.parameters) == {"seed"}
    planner = solvers.make("astar:seed=4")
    assert isinstance(planner, IndependentAStar)
    assert planner.seed == 4


@pytest.mark.parametrize("seed", [-1, 1.5, True])
def test_bad_seed_is_rejected(seed):
    with pytest.raises(ValueError, match="seed"):
        IndependentAStar(seed=seed)


def test_stats_report_sum_of_costs():
    planner = IndependentAStar()
    assert planner.stats() == {}
    planner.plan(_problem(MAZE, [(0, 0), (8, 9)], [(0, 3), (8, 6)]))
    assert planner.stats() == {"sum_of_costs": 6}
