"""Tests of bounded-suboptimal ECBS (`ecbs`): the bound, its lower bound, validity."""

from __future__ import annotations

from collections.abc import Callable, Iterable

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from baselines import ecbs as ecbs_module
from baselines.cbs import CBS
from baselines.ecbs import ECBS
from baselines.treesearch import target_passers
from mapfbench import solvers
from mapfbench.problem import Problem
from mapfbench.scenario import build_problem, load_suite
from mapfbench.solvers import NoSolution
from tests.baselines._oracle import execute, optimal_cost, random_problem
from tests.baselines.instances import crossing_problem, problem_of, soon, sum_of_costs

VARIANTS = [
    {},
    {"explicit": False},
    {"flex": False},
    {"heuristic": "none", "bypass": False, "prioritize": False},
    {"corridor": True},
    {"rectangle": True},
]


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
@pytest.mark.parametrize("w", [1.03, 1.2, 2.0])
def test_cost_within_w_of_cbs_and_lower_bound_below_the_optimum(at_goal, w):
    rng = np.random.default_rng(int(w * 100) + (0 if at_goal == "stay" else 7))
    checked = 0
    for k in range(12):
        problem = random_problem(rng, 8, 8, 8, at_goal, density=0.15, max_steps=40)
        assert problem is not None
        try:
            opt = sum_of_costs(CBS().plan(problem, soon(5.0)))
        except TimeoutError:
            continue
        solver = ECBS(w=w, **VARIANTS[k % len(VARIANTS)])
        paths = solver.plan(problem, soon(10.0))
        ok, msg = execute(problem, paths)
        assert ok, msg
        stats = solver.stats()
        assert stats["cost"] == sum_of_costs(paths)
        assert sum_of_costs(paths) <= w * opt + 1e-9
        assert stats["lb"] <= opt
        assert sum_of_costs(paths) <= w * stats["lb"] + 1e-9
        checked += 1
    assert checked >= 10


def _optimal(solver: ECBS, problem: Problem, opt: int | None, seconds: float) -> bool:
    """Whether ``solver`` planned ``problem`` within ``seconds``; its cost must then be the
    oracle's ``opt``, and an unsolvable verdict needs ``opt`` None."""
    try:
        paths = solver.plan(problem, soon(seconds))
    except NoSolution:
        assert opt is None
        return False
    except TimeoutError:
        return False
    assert sum_of_costs(paths) == opt
    return True


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_bound_one_is_optimal_on_tiny_instances(at_goal):
    rng = np.random.default_rng(99 if at_goal == "stay" else 98)
    decided = 0
    for _ in range(40):
        problem = random_problem(rng, 4, 4, 3, at_goal, max_steps=12)
        if problem is None:
            continue
        opt = optimal_cost(problem)
        solver = ECBS(w=1.0)
        if not _optimal(solver, problem, opt, 2.0):
            continue
        assert solver.stats()["lb"] <= opt
        decided += 1
    assert decided >= 25


def _bound_one(
    problems: Iterable[Problem | None],
    reference: Callable[[Problem], int | str | None],
    counter: str,
    **options: bool | str,
) -> tuple[int, int]:
    """``ECBS(w=1, **options)`` on each problem: its cost must be ``reference``'s (None:
    unsolvable, "timeout": skipped). Returns (problems decided, problems where ``counter``
    fired)."""
    decided = fired = 0
    for problem in problems:
        if problem is None:
            continue
        opt = reference(problem)
        if isinstance(opt, str):
            continue  # the reference timed out
        solver = ECBS(w=1.0, **options)  # type: ignore[arg-type]
        if not _optimal(solver, problem, opt, 3.0):
            continue
        decided += 1
        fired += solver.stats()[counter] > 0
    return decided, fired


def _cbs_cost(problem: Problem) -> int | str | None:
    """CBS's optimal cost, where the brute-force oracle cannot go."""
    try:
        return sum_of_costs(CBS().plan(problem, soon(3.0)))
    except NoSolution:
        return None
    except TimeoutError:
        return "timeout"


@pytest.mark.slow
def test_target_splits_that_keep_passers_out_stay_optimal(monkeypatch):
    # crowded small maps where agents rest on goals that others pass later: the split that
    # keeps every passer out of the cell must lose no plan, so w = 1 keeps CBS's cost
    fired: list[int] = []

    def passers(paths, conflict):
        found = target_passers(paths, conflict)
        fired.append(len(found))
        return found

    monkeypatch.setattr(ecbs_module, "target_passers", passers)
    rng = np.random.default_rng(41)
    decided = with_passers = 0
    for _ in range(30):
        problem = random_problem(rng, 6, 6, 10, "stay", density=0.15, max_steps=24)
        before = sum(n > 0 for n in fired)
        d, _ = _bound_one([problem], _cbs_cost, "bypasses")
        decided += d
        with_passers += d and sum(n > 0 for n in fired) > before
    assert decided >= 20 and with_passers >= 8


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_corridor_reasoning_keeps_bound_one_optimal(at_goal):
    # corridor-dense tiny maps, where the corridor split fires; with w = 1 ECBS is optimal,
    # so a split that lost the optimum would show as a higher cost
    rng = np.random.default_rng(75 if at_goal == "stay" else 76)
    problems = (
        random_problem(
            rng, int(rng.integers(3, 7)), int(rng.integers(3, 7)), int(rng.integers(2, 4)),
            at_goal, density=0.3, max_steps=16,
        )
        for _ in range(120)
    )  # fmt: skip
    decided, fired = _bound_one(problems, optimal_cost, "corridors", corridor=True)
    assert decided >= 80 and fired >= 3


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_two_agents_crossing_an_open_room_take_one_rectangle_split(at_goal):
    # every pair of shortest paths meets inside the 7 x 7 room; at w = 1 plain ECBS splits
    # on cell after cell, the rectangle split once
    problem = problem_of(["......."] * 7, [(1, 0), (0, 1)], [(5, 6), (6, 5)], at_goal, max_steps=30)
    with_rectangles = ECBS(w=1.0, rectangle=True, heuristic="none")
    plain = ECBS(w=1.0, heuristic="none")
    assert sum_of_costs(with_rectangles.plan(problem, soon())) == 21
    assert sum_of_costs(plain.plan(problem, soon())) == 21
    assert with_rectangles.stats()["rectangles"] == 1
    assert "rectangles" not in plain.stats()
    assert with_rectangles.stats()["hl_expanded"] * 10 < plain.stats()["hl_expanded"]


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_rectangle_reasoning_keeps_bound_one_optimal(at_goal):
    # open rooms where two agents' shortest paths cross: with w = 1 a split that lost the
    # optimum would show as a higher cost than the brute-force oracle's
    rng = np.random.default_rng(93 if at_goal == "stay" else 94)
    problems = (crossing_problem(rng, at_goal) for _ in range(150))
    decided, fired = _bound_one(
        problems, optimal_cost, "rectangles", rectangle=True, heuristic="none"
    )
    assert decided >= 60 and fired >= 20


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_rectangle_reasoning_keeps_cbs_costs_on_crowded_rooms(at_goal):
    # the same rooms with two to six more agents: w = 1 must give CBS's optimal cost
    rng = np.random.default_rng(95 if at_goal == "stay" else 96)
    problems = (crossing_problem(rng, at_goal, extra=int(rng.integers(2, 7))) for _ in range(100))
    decided, fired = _bound_one(problems, _cbs_cost, "rectangles", rectangle=True)
    assert decided >= 30 and fired >= 8


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    size=st.integers(3, 10),
    agents=st.integers(1, 10),
    at_goal=st.sampled_from(["stay", "disappear"]),
    w=st.sampled_from([1.03, 1.3, 2.0]),
)
def test_simulator_accepts_every_plan(seed, size, agents, at_goal, w):
    rng = np.random.default_rng(seed)
    problem = random_problem(rng, size, size, agents, at_goal, density=0.15, max_steps=50)
    if problem is None:
        return
    solver = ECBS(w=w)
    try:
        paths = solver.plan(problem, soon(2.0))
    except (NoSolution, TimeoutError):
        return
    ok, msg = execute(problem, paths)
    assert ok, msg
    assert solver.stats()["lb"] <= solver.stats()["cost"] <= w * solver.stats()["lb"] + 1e-9


# -- classics ----------------------------------------------------------------------------

POCKET = [".....", "@@.@@"]


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_swap_in_a_corridor_uses_the_side_pocket(at_goal):
    problem = problem_of(POCKET, [(0, 0), (0, 4)], [(0, 4), (0, 0)], at_goal=at_goal)
    paths = ECBS(w=1.5).plan(problem, soon())
    ok, msg = execute(problem, paths)
    assert ok, msg
    assert sum_of_costs(paths) <= 1.5 * optimal_cost(problem)


def test_goal_on_another_agents_only_path():
    problem = problem_of(POCKET, [(1, 2), (0, 0)], [(0, 2), (0, 4)], at_goal="stay")
    paths = ECBS().plan(problem, soon())
    ok, msg = execute(problem, paths)
    assert ok, msg
    assert sum_of_costs(paths) <= 1.03 * 7


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_two_by_one_swap_has_no_solution(at_goal):
    problem = problem_of([".."], [(0, 0), (0, 1)], [(0, 1), (0, 0)], at_goal=at_goal)
    with pytest.raises(NoSolution):
        ECBS().plan(problem, soon())


def test_unsolvable_corridor_ends_at_the_deadline_and_keeps_its_lower_bound():
    problem = problem_of(["." * 30], [(0, 0), (0, 29), (0, 15)], [(0, 29), (0, 0), (0, 14)])
    solver = ECBS()
    with pytest.raises(TimeoutError):
        solver.plan(problem, soon(0.5))
    assert solver.stats()["lb"] >= 29 + 29 + 1
    assert "cost" not in solver.stats()


FREE_128 = """
[suite]
name = "multi"
seed = 2021
solvers = ["ecbs"]
[[scenario]]
name = "free-128"
instances = 1
max_steps = 100
at_goal = "disappear"
[scenario.map]
generator = "free"
height = 40
width = 40
[scenario.agents]
count = 128
"""


def test_symmetric_crossings_in_open_space_are_resolved(tmp_path):
    # The paper's free-128 instance 0 (40x40, no obstacles, 128 robots): plain ECBS at
    # w = 1.03 splits on one rectangle conflict after another (no path shorter than 34
    # steps gets slack of its own) and runs out of time; flex resolves them at once.
    path = tmp_path / "free.toml"
    path.write_text(FREE_128)
    suite = load_suite(path)
    problem = build_problem(suite, suite.scenarios[0], 0)
    solver = ECBS(w=1.03)
    paths = solver.plan(problem, soon(60.0))
    ok, msg = execute(problem, paths)
    assert ok, msg
    stats = solver.stats()
    assert stats["cost"] <= 1.03 * stats["lb"] + 1e-9
    assert stats["hl_expanded"] < 200  # without flex: over 30,000 in 30 s, unsolved
    assert max(len(p) for p in paths) - 1 <= problem.max_steps


@pytest.mark.parametrize("w", [0.9, float("nan"), float("inf")])
def test_bad_bound_is_rejected(w):
    with pytest.raises(ValueError, match="w must be"):
        ECBS(w=w)


def test_registry_builds_ecbs_with_its_bound():
    solver = solvers.make("ecbs:w=1.3")
    assert isinstance(solver, ECBS) and solver.w == 1.3
    assert solvers.make("ecbs").w == 1.03  # type: ignore[attr-defined]
