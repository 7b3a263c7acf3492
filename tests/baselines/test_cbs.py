"""Tests of optimal conflict-based search (`cbs`)."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from baselines.cbs import CBS
from mapfbench import solvers
from mapfbench.runner import run_suite
from mapfbench.scenario import load_suite
from mapfbench.solvers import NoSolution
from tests.baselines._oracle import execute, optimal_cost, random_problem
from tests.baselines.instances import problem_of, soon, sum_of_costs

# -- against the brute-force joint search ------------------------------------------------


@pytest.mark.slow
@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_cost_equals_the_brute_force_optimum_on_tiny_instances(at_goal):
    rng = np.random.default_rng(2024 if at_goal == "stay" else 2025)
    decided = undecided = 0
    for _ in range(60):
        h, w, k = int(rng.integers(2, 6)), int(rng.integers(2, 6)), int(rng.integers(1, 4))
        problem = random_problem(rng, h, w, k, at_goal, max_steps=12)
        if problem is None:
            continue
        opt = optimal_cost(problem)
        try:
            paths = CBS().plan(problem, soon(2.0))
        except NoSolution:
            assert opt is None, "CBS gave up on a solvable instance"
            decided += 1
            continue
        except TimeoutError:
            undecided += 1  # CBS is exponential; rare on instances this small
            continue
        assert opt is not None
        ok, msg = execute(problem, paths)
        assert ok, msg
        assert sum_of_costs(paths) == opt
        decided += 1
    assert decided >= 50 and undecided <= 3


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 2**32 - 1),
    size=st.integers(3, 8),
    agents=st.integers(1, 6),
    at_goal=st.sampled_from(["stay", "disappear"]),
    density=st.sampled_from([0.0, 0.1, 0.25]),
)
def test_simulator_accepts_every_plan(seed, size, agents, at_goal, density):
    rng = np.random.default_rng(seed)
    problem = random_problem(rng, size, size, agents, at_goal, density=density, max_steps=40)
    if problem is None:
        return
    solver = CBS()
    try:
        paths = solver.plan(problem, soon(2.0))
    except (NoSolution, TimeoutError):
        return
    ok, msg = execute(problem, paths)
    assert ok, msg
    assert solver.stats()["cost"] == sum_of_costs(paths)
    for p, s, g in zip(paths, problem.starts.tolist(), problem.goals.tolist(), strict=True):
        assert list(p[0]) == s and list(p[-1]) == g
        if at_goal == "disappear":  # a path ends at the first arrival
            assert tuple(g) not in [tuple(c) for c in p[:-1]]


# -- classics ----------------------------------------------------------------------------

POCKET = [".....", "@@.@@"]


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_swap_in_a_corridor_uses_the_side_pocket(at_goal):
    problem = problem_of(POCKET, [(0, 0), (0, 4)], [(0, 4), (0, 0)], at_goal=at_goal)
    paths = CBS().plan(problem, soon())
    ok, msg = execute(problem, paths)
    assert ok, msg
    assert (1, 2) in [tuple(c) for p in paths for c in p]
    assert sum_of_costs(paths) == optimal_cost(problem)


def test_goal_on_another_agents_only_path_waits_for_it_to_pass():
    # agent 0's goal (0, 2) is the only way along the corridor for agent 1 (stay mode)
    problem = problem_of(POCKET, [(1, 2), (0, 0)], [(0, 2), (0, 4)], at_goal="stay")
    paths = CBS().plan(problem, soon())
    ok, msg = execute(problem, paths)
    assert ok, msg
    assert len(paths[1]) - 1 == 4  # agent 1 goes straight through
    assert len(paths[0]) - 1 == 3  # agent 0 enters behind it
    assert sum_of_costs(paths) == optimal_cost(problem) == 7


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_two_by_one_swap_has_no_solution(at_goal):
    problem = problem_of([".."], [(0, 0), (0, 1)], [(0, 1), (0, 0)], at_goal=at_goal)
    with pytest.raises(NoSolution, match="no joint plan"):
        CBS().plan(problem, soon())


def test_shared_goal_in_stay_mode_has_no_solution():
    problem = problem_of(["...."], [(0, 0), (0, 3)], [(0, 1), (0, 1)], at_goal="stay")
    with pytest.raises(NoSolution, match="share the goal"):
        CBS().plan(problem, soon())


def test_unsolvable_corridor_ends_at_the_deadline_instead_of_hanging():
    # three agents in a 1x30 corridor that two must cross: too big for the exhaustive
    # proof, so CBS without corridor reasoning must stop at its deadline
    problem = problem_of(["." * 30], [(0, 0), (0, 29), (0, 15)], [(0, 29), (0, 0), (0, 14)])
    with pytest.raises(TimeoutError):
        CBS(corridor=False).plan(problem, soon(0.5))


def test_corridor_reasoning_proves_the_crossing_impossible():
    # the same corridor: its splits push either crossing agent past max_steps, so the
    # constraint tree is exhausted (a proof) long before the deadline
    problem = problem_of(["." * 30], [(0, 0), (0, 29), (0, 15)], [(0, 29), (0, 0), (0, 14)])
    with pytest.raises(NoSolution, match="max_steps=40"):
        CBS().plan(problem, soon(5.0))


def test_walled_off_goal_has_no_solution():
    problem = problem_of(["..@."], [(0, 0)], [(0, 3)])
    with pytest.raises(NoSolution, match="cannot reach"):
        CBS().plan(problem, soon())


def test_exhausting_the_tree_proves_no_plan_within_max_steps():
    # the pocket swap needs 6 steps for the later agent; 4 are not enough
    problem = problem_of(POCKET, [(0, 0), (0, 4)], [(0, 4), (0, 0)], max_steps=4)
    with pytest.raises(NoSolution, match="max_steps=4"):
        CBS().plan(problem, soon())


# -- variants, stats, registry --------------------------------------------------------------


def test_every_variant_finds_the_same_optimum():
    rng = np.random.default_rng(11)
    for _ in range(8):
        problem = random_problem(rng, 7, 7, 6, "stay", density=0.15, max_steps=40)
        assert problem is not None
        costs = set()
        for kw in (
            {},
            {"heuristic": "none", "prioritize": False, "bypass": False},
            {"heuristic": "cg"},
            {"heuristic": "dg"},
            {"bypass": False},
        ):
            costs.add(sum_of_costs(CBS(**kw).plan(problem, soon(10.0))))
        assert len(costs) == 1


def test_stats_report_expansions_and_cost():
    problem = problem_of(POCKET, [(0, 0), (0, 4)], [(0, 4), (0, 0)])
    solver = CBS()
    paths = solver.plan(problem, soon())
    stats = solver.stats()
    assert stats["cost"] == sum_of_costs(paths)
    assert stats["hl_expanded"] >= 1 and stats["ll_expanded"] > 0
    assert stats["hl_generated"] >= stats["hl_expanded"]


def test_bad_heuristic_is_rejected():
    with pytest.raises(ValueError, match="heuristic"):
        CBS(heuristic="magic")


def test_registry_and_runner_run_cbs(tmp_path):
    spec = solvers.parse_spec("cbs:heuristic=cg")
    assert isinstance(solvers.make(spec), CBS)
    suite = tmp_path / "s.toml"
    suite.write_text(
        """
[suite]
name = "cbs"
solvers = ["cbs"]
[[scenario]]
name = "free-stay"
instances = 2
max_steps = 40
at_goal = "stay"
[scenario.map]
generator = "free"
height = 8
width = 8
[scenario.agents]
count = 5
[[scenario]]
name = "random-disappear"
instances = 2
max_steps = 40
at_goal = "disappear"
[scenario.map]
generator = "random"
height = 8
width = 8
static_density = 0.15
[scenario.agents]
count = 5
"""
    )
    import pandas as pd

    run_suite(load_suite(suite), tmp_path / "out")
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet")
    assert (runs["status"] == "ok").all(), runs["message"].tolist()
    assert runs["success"].all()
    assert (runs["stat_cost"] == runs["flowtime"]).all()
