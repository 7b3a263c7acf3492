"""CBS's symmetry reasoning (corridors, rectangles): sound splits (the same optimal costs),
fewer nodes."""

from __future__ import annotations

from collections.abc import Callable, Iterable, Iterator

import numpy as np
import pytest

from baselines import cbs as cbs_module
from baselines.cbs import CBS
from baselines.corridor import Corridors
from baselines.env import Env
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution
from tests.baselines._oracle import execute, optimal_cost, random_problem
from tests.baselines.instances import (
    crossing_problem,
    head_on_problem,
    problem_of,
    soon,
    sum_of_costs,
)


def _solve(solver: CBS, problem, seconds: float = 3.0) -> int | str | None:
    """The plan's sum of costs (checked in the simulator), None if unsolvable, "timeout"."""
    try:
        paths = solver.plan(problem, soon(seconds))
    except NoSolution:
        return None
    except TimeoutError:
        return "timeout"
    ok, msg = execute(problem, paths)
    assert ok, msg
    return sum_of_costs(paths)


def _agree(
    problems: Iterable[Problem | None],
    make: Callable[[], CBS],
    reference: Callable[[Problem], int | str | None],
    counter: str,
) -> tuple[int, int]:
    """Solve each problem with a fresh ``make()``; every cost that neither side timed out on
    must equal ``reference``'s. Returns (problems compared, problems where ``counter`` fired)."""
    compared = fired = 0
    for problem in problems:
        if problem is None:
            continue
        solver = make()
        cost = _solve(solver, problem)
        if cost == "timeout":
            continue
        expected = reference(problem)
        if expected == "timeout":
            continue
        assert cost == expected
        compared += 1
        fired += solver.stats()[counter] > 0
    return compared, fired


def _plain_cbs(problem: Problem) -> int | str | None:
    """Plain CBS's cost (its splits are the textbook ones): the reference where the oracle
    cannot go."""
    return _solve(CBS(corridor=False), problem)


# -- corridors -----------------------------------------------------------------------------


def test_corridors_are_chains_of_two_neighbour_cells_between_their_endpoints():
    # row 0 and the cell below its east end: 8 cells between the dead end (0, 0) and the
    # junction (2, 7) (cell 23)
    rows = ["........", "@@@@@@@.", "........", "........"]
    env = Env(problem_of(rows, [(0, 0)], [(3, 0)]))
    corridors = Corridors(env)
    corridor = corridors.of[3]
    chain = (1, 2, 3, 4, 5, 6, 7, 15)
    assert corridor.cells in (chain, chain[::-1])
    assert {corridor.e1, corridor.e2} == {0, 23}
    assert corridor.length == 9
    assert all(corridors.of[c] is corridor for c in chain)
    assert 0 not in corridors.of and 23 not in corridors.of  # one and three neighbours


def test_a_ring_of_two_neighbour_cells_is_no_corridor():
    env = Env(problem_of(["...", ".@.", "..."], [(0, 0)], [(2, 2)]))
    assert Corridors(env).of == {}


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_a_head_on_meeting_in_a_long_corridor_takes_one_split(at_goal):
    # the agents swap ends of a corridor with one side pocket; plain CBS splits on every
    # time step one of them could wait, the corridor split once
    rows = ["............", "@@.@@@@@@@@@"]
    problem = problem_of(rows, [(0, 0), (0, 11)], [(0, 11), (0, 0)], at_goal, max_steps=60)
    with_corridors, plain = CBS(), CBS(corridor=False)
    assert _solve(with_corridors, problem) == _solve(plain, problem)
    assert with_corridors.stats()["corridors"] >= 1
    assert plain.stats()["corridors"] == 0
    assert with_corridors.stats()["hl_expanded"] < plain.stats()["hl_expanded"]
    assert with_corridors.stats()["ll_expanded"] * 5 < plain.stats()["ll_expanded"]


@pytest.mark.parametrize(
    ("starts", "goals"),
    [
        # agent 0 rests on its goal inside the corridor: agent 1 never meets it at the far
        # end, the segment ends at that goal
        ([(0, 0), (0, 11)], [(0, 7), (0, 0)]),
        # agent 1 starts inside the corridor: the segment ends at its start
        ([(0, 0), (0, 5)], [(0, 11), (0, 0)]),
    ],
)
def test_a_corridor_split_takes_the_segment_between_a_goal_or_start_and_an_end(starts, goals):
    rows = ["............", "@@.@@@@@@@@@"]
    problem = problem_of(rows, starts, goals, "stay", max_steps=60)
    with_corridors, plain = CBS(), CBS(corridor=False)
    assert _solve(with_corridors, problem) == _solve(plain, problem)
    assert with_corridors.stats()["corridors"] >= 1
    assert with_corridors.stats()["hl_expanded"] < plain.stats()["hl_expanded"]


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_corridor_reasoning_keeps_the_brute_force_optimum(at_goal):
    rng = np.random.default_rng(71 if at_goal == "stay" else 72)

    def problems() -> Iterator[Problem | None]:
        for _ in range(150):
            h, w, k = int(rng.integers(3, 7)), int(rng.integers(3, 7)), int(rng.integers(2, 4))
            yield random_problem(rng, h, w, k, at_goal, density=0.3, max_steps=16)

    decided, fired = _agree(problems(), CBS, optimal_cost, "corridors")
    assert decided >= 120 and fired >= 3


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_corridor_reasoning_keeps_plain_cbs_costs_on_crowded_maps(at_goal):
    # too many agents for the oracle; plain CBS (its splits are the textbook ones) is it
    rng = np.random.default_rng(73 if at_goal == "stay" else 74)
    problems = (
        random_problem(rng, 8, 8, int(rng.integers(4, 9)), at_goal, density=0.3, max_steps=40)
        for _ in range(60)
    )
    compared, fired = _agree(problems, CBS, _plain_cbs, "corridors")
    assert compared >= 50 and fired >= 5


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_a_head_on_meeting_on_a_two_row_strip_takes_one_pseudo_corridor_split(at_goal):
    # no cell of the strip has two neighbours, but every shortest path keeps to row 0: the
    # agents must pass one edge in opposite directions, and one split decides who yields
    problem = problem_of(["......", "......"], [(0, 0), (0, 5)], [(0, 5), (0, 0)], at_goal)
    with_pseudo, plain = CBS(), CBS(corridor=False)
    assert _solve(with_pseudo, problem) == _solve(plain, problem) == optimal_cost(problem) == 12
    assert with_pseudo.stats()["pseudo_corridors"] == 1
    assert with_pseudo.stats()["corridors"] == plain.stats()["pseudo_corridors"] == 0
    assert with_pseudo.stats()["hl_expanded"] < plain.stats()["hl_expanded"]


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_pseudo_corridor_reasoning_keeps_the_brute_force_optimum(at_goal):
    rng = np.random.default_rng(5 if at_goal == "stay" else 6)
    problems = (head_on_problem(rng, at_goal, extra=int(rng.integers(0, 2))) for _ in range(150))
    decided, fired = _agree(problems, CBS, optimal_cost, "pseudo_corridors")
    assert decided >= 120 and fired >= 30


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_pseudo_corridor_reasoning_keeps_plain_cbs_costs_on_crowded_maps(at_goal):
    rng = np.random.default_rng(7 if at_goal == "stay" else 8)
    problems = (head_on_problem(rng, at_goal, extra=int(rng.integers(2, 5))) for _ in range(100))
    compared, fired = _agree(problems, CBS, _plain_cbs, "pseudo_corridors")
    assert compared >= 50 and fired >= 20


# -- rectangles ----------------------------------------------------------------------------


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_two_agents_crossing_an_open_room_take_one_rectangle_split(at_goal):
    # every pair of shortest paths meets inside the 7 x 7 room: plain CBS splits on cell
    # after cell (hundreds of expansions), the rectangle split once
    problem = problem_of(["......."] * 7, [(1, 0), (0, 1)], [(5, 6), (6, 5)], at_goal, max_steps=30)
    with_rectangles = CBS(rectangle=True, heuristic="none")
    plain = CBS(heuristic="none")
    assert _solve(with_rectangles, problem) == _solve(plain, problem) == 21
    assert with_rectangles.stats()["rectangles"] == 1
    assert plain.stats()["rectangles"] == 0
    assert with_rectangles.stats()["hl_expanded"] * 100 < plain.stats()["hl_expanded"]


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_rectangle_reasoning_keeps_the_brute_force_optimum(at_goal):
    rng = np.random.default_rng(91 if at_goal == "stay" else 92)
    problems = (crossing_problem(rng, at_goal) for _ in range(200))
    decided, fired = _agree(
        problems, lambda: CBS(rectangle=True, heuristic="none"), optimal_cost, "rectangles"
    )
    assert decided >= 100 and fired >= 20


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_rectangle_reasoning_keeps_plain_cbs_costs_on_crowded_maps(at_goal):
    rng = np.random.default_rng(93 if at_goal == "stay" else 94)
    problems = (crossing_problem(rng, at_goal, extra=int(rng.integers(2, 7))) for _ in range(150))
    compared, fired = _agree(problems, lambda: CBS(rectangle=True), _plain_cbs, "rectangles")
    assert compared >= 60 and fired >= 10


# -- target splits -------------------------------------------------------------------------


@pytest.mark.slow
def test_target_splits_that_keep_passers_out_keep_the_optimum(monkeypatch):
    # crowded small maps where agents rest on goals that others pass later: keeping every
    # passer out of the cell (and replanning it) must give the costs of the split that
    # keeps out only the conflict's other agent
    rng = np.random.default_rng(41)
    problems = [
        random_problem(rng, 6, 6, 10, "stay", density=0.15, max_steps=24) for _ in range(30)
    ]
    fired: list[int] = []
    passers = cbs_module.target_passers

    def counting(paths, conflict):
        found = passers(paths, conflict)
        fired.append(len(found))
        return found

    monkeypatch.setattr(cbs_module, "target_passers", counting)
    compared = with_passers = 0
    for problem in problems:
        if problem is None:
            continue
        before = sum(n > 0 for n in fired)
        cost = _solve(CBS(), problem)
        with monkeypatch.context() as m:
            m.setattr(cbs_module, "target_passers", lambda paths, conflict: [])
            expected = _solve(CBS(), problem)
        if "timeout" in (cost, expected):
            continue
        assert cost == expected
        compared += 1
        with_passers += sum(n > 0 for n in fired) > before
    assert compared >= 20 and with_passers >= 8
