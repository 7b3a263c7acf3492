"""check_runnable: what a valid suite holds that would fail every job, found before the run."""

from __future__ import annotations

import textwrap
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mapfbench import footprint
from mapfbench import scenario as scn
from mapfbench import solvers as reg
from mapfbench.grid import Grid
from mapfbench.problem import Problem
from mapfbench.scenario import check_runnable, check_suite, load_suite
from mapfbench.scenario.runnable import distinct_goals_required
from mapfbench.sim import Simulator
from mapfbench.solvers import Planner, Policy, parse_spec

MAP = "type octile\nheight 4\nwidth 6\nmap\n......\n.@@...\n......\n......\n"
CALLS: list[float] = []


class _Strict(Planner):
    """A planner whose constructor checks its parameter's domain, as the baselines do."""

    def __init__(self, w: float = 1.0) -> None:
        CALLS.append(w)
        if w < 1:
            raise ValueError(f"w must be >= 1, got {w}")


class _Broken(Policy):
    """A policy whose constructor fails with something other than a ValueError."""

    def __init__(self, path: str = "") -> None:
        if path:
            raise FileNotFoundError(f"no checkpoint at {path}\nsecond line")


@pytest.fixture(autouse=True)
def solvers() -> Iterator[None]:
    before = dict(reg._REGISTERED)
    reg.register("test-run-strict")(_Strict)
    reg.register("test-run-broken")(_Broken)
    CALLS.clear()
    scn.clear_cache()
    try:
        yield
    finally:
        reg._REGISTERED.clear()
        reg._REGISTERED.update(before)
        scn.clear_cache()


def _scen(rows: list[tuple[int, int, int, int]]) -> str:
    lines = [f"0\tm.map\t6\t4\t{sx}\t{sy}\t{gx}\t{gy}\t5\n" for sx, sy, gx, gy in rows]
    return "version 1\n" + "".join(lines)


def _suite(
    tmp_path: Path,
    body: str,
    solvers: str = '["test-run-strict"]',
    scen: list[tuple[int, int, int, int]] | None = None,
) -> Path:
    (tmp_path / "m.map").write_text(MAP)
    if scen is not None:
        (tmp_path / "s.scen").write_text(_scen(scen))
    path = tmp_path / "suite.toml"
    head = f'[suite]\nname = "t"\nsolvers = {solvers}\n\n'
    path.write_text(head + textwrap.dedent(body))
    return path


GENERATED = """\
[[scenario]]
name = "a"
max_steps = 30
[scenario.map]
generator = "free"
height = 8
width = 8
[scenario.agents]
count = 2
"""

FROM_SCEN = """\
[[scenario]]
name = "s"
instances = 2
max_steps = 30
at_goal = "{at_goal}"
[scenario.map]
file = "m.map"
[scenario.agents]
scen = "s.scen"
count = 2
"""


def _problems(path: Path, **kw: object) -> list[str]:
    return check_runnable(load_suite(path), **kw)  # type: ignore[arg-type]


# -- solver specs ------------------------------------------------------------------------
def test_a_value_the_constructor_rejects_is_reported_at_its_entry(tmp_path):
    path = _suite(
        tmp_path, GENERATED, solvers='[\n  "test-run-strict",\n  "test-run-strict:w=0.5",\n]'
    )
    assert _problems(path) == [f"{path}:5: solver 'test-run-strict:w=0.5': w must be >= 1, got 0.5"]


def test_a_scenario_override_is_located_in_its_scenario(tmp_path):
    body = GENERATED.replace('name = "a"\n', 'name = "a"\nsolvers = ["test-run-strict:w=0.25"]\n')
    path = _suite(tmp_path, body)
    assert _problems(path) == [
        f"{path}:7: solver 'test-run-strict:w=0.25': w must be >= 1, got 0.25"
    ]


def test_each_distinct_spec_is_made_once(tmp_path):
    body = GENERATED + GENERATED.replace('name = "a"', 'name = "b"')
    path = _suite(tmp_path, body, solvers='["test-run-strict", "test-run-strict:w=2"]')
    assert _problems(path) == []
    assert sorted(CALLS) == [1.0, 2.0]


def test_a_solver_override_replaces_the_suites_and_is_named_as_an_option(tmp_path):
    path = _suite(tmp_path, GENERATED, solvers='["test-run-strict:w=0.5"]')
    override = [parse_spec("test-run-strict:w=3")]
    assert _problems(path, solvers=override) == []
    bad = [parse_spec("test-run-strict:w=0.75")]
    assert _problems(path, solvers=bad) == [
        "--solver test-run-strict:w=0.75: solver 'test-run-strict:w=0.75': w must be >= 1, got 0.75"
    ]


def test_a_constructor_raising_anything_else_is_one_line_with_its_type(tmp_path):
    path = _suite(tmp_path, GENERATED, solvers='["test-run-broken:path=/nowhere.pt"]')
    assert _problems(path) == [f"{path}:3: FileNotFoundError: no checkpoint at /nowhere.pt"]


def test_a_scenario_without_solvers_is_reported(tmp_path):
    body = GENERATED.replace('name = "a"\n', 'name = "a"\nsolvers = []\n')
    path = _suite(tmp_path, body)
    assert _problems(path) == [f"{path}:5: scenario 'a' has no solvers"]
    assert _problems(path, solvers=[parse_spec("test-run-strict")]) == []


# -- shared starts and goals ---------------------------------------------------------------
def test_shared_starts_name_the_scen_line_the_scenario_and_the_instance(tmp_path):
    rows = [(0, 0, 5, 0), (0, 3, 5, 3), (1, 0, 4, 0), (1, 0, 4, 3)]  # instance 1 shares
    path = _suite(tmp_path, FROM_SCEN.format(at_goal="disappear"), scen=rows)
    scen = tmp_path / "s.scen"
    assert _problems(path) == [
        f"{scen}:5: instance 1 of scenario 's': this row's start (x=1, y=0) is also the start "
        f"of the row at line 4 (used by {path}:13)"
    ]
    assert _problems(path, limit=1) == []  # instance 1 does not run


def test_shared_goals_are_refused_where_agents_stay(tmp_path):
    rows = [(0, 0, 5, 0), (0, 3, 5, 0), (1, 0, 4, 0), (1, 3, 4, 3)]
    path = _suite(tmp_path, FROM_SCEN.format(at_goal="stay"), scen=rows)
    (problem,) = _problems(path)
    assert problem.startswith(f"{tmp_path / 's.scen'}:3: instance 0 of scenario 's': this row's")
    assert 'goal (x=5, y=0) is also the goal of the row at line 2 (at_goal = "stay"' in problem


def test_shared_goals_are_allowed_where_agents_disappear(tmp_path):
    rows = [(0, 0, 5, 0), (0, 3, 5, 0), (1, 0, 4, 0), (1, 3, 4, 3)]
    path = _suite(tmp_path, FROM_SCEN.format(at_goal="disappear"), scen=rows)
    assert _problems(path) == []


@pytest.mark.parametrize("at_goal", ["stay", "disappear"])
def test_the_goal_rule_is_the_simulators(at_goal):
    grid = Grid(np.zeros((3, 3), dtype=bool))
    shared = Problem(
        grid, np.array([(0, 0), (2, 2)]), np.array([(1, 1), (1, 1)]), 10, at_goal=at_goal
    )
    if distinct_goals_required(at_goal):
        with pytest.raises(ValueError, match="share the goal"):
            Simulator(shared)
    else:
        Simulator(shared)


# -- sizes -----------------------------------------------------------------------------------
def test_a_map_larger_than_memory_is_refused_before_it_is_generated(tmp_path, monkeypatch):
    def never(*args: object) -> None:
        raise AssertionError("the map was generated")

    monkeypatch.setattr("mapfbench.scenario.runnable.scenario_map", never)
    body = GENERATED.replace("= 8", "= 1000000")
    path = _suite(tmp_path, body)
    (problem,) = _problems(path)
    assert problem.startswith(f"{path}:8: scenario 'a': a 1000000 x 1000000 map would need about")
    assert "GiB of memory; this machine has" in problem


def test_more_jobs_than_memory_can_list_are_refused_before_any_is_planned(tmp_path):
    path = _suite(tmp_path, GENERATED.replace('name = "a"', 'name = "a"\ninstances = 10000000000'))
    (problem,) = _problems(path)
    assert problem.startswith(f"{path}:1: planning 10,000,000,000 jobs would need about")
    assert _problems(path, limit=3) == []  # --limit bounds what is planned


@pytest.mark.parametrize(
    ("max_steps", "steps"),
    [("1000000000000", "1000000000000"), ("{manhattan_factor = 1e12}", "14000000000000")],
)
def test_a_run_larger_than_memory_is_refused_with_its_estimate(tmp_path, max_steps, steps):
    path = _suite(tmp_path, GENERATED.replace("max_steps = 30", f"max_steps = {max_steps}"))
    (problem,) = _problems(path)
    assert problem.startswith(
        f"{path}:5: scenario 'a': one run (8 x 8 map, 2 agents, 0 dynamic obstacles, "
        f"{steps} steps) would need about"
    )


def test_the_estimate_is_footprints(tmp_path, monkeypatch):
    path = _suite(tmp_path, GENERATED)
    need = footprint.run_bytes(8, 8, 2, 0, 30)
    monkeypatch.setattr(footprint, "machine_bytes", lambda: need)
    assert _problems(path) == []
    monkeypatch.setattr(footprint, "machine_bytes", lambda: need - 1)
    assert len(_problems(path)) == 1


# -- the world of instance 0 ------------------------------------------------------------------
def test_dynamic_obstacles_that_cannot_avoid_the_agents_cells_are_reported(tmp_path):
    # 4 agents and 58 obstacles fit the 64 cells, but obstacles avoid 8 starts and goals
    body = GENERATED.replace("count = 2", "count = 4") + "[scenario.dynamic]\ncount = 58\n"
    path = _suite(tmp_path, body, solvers='["test-run-broken"]')
    (problem,) = _problems(path)
    assert problem.startswith(f"{path}:14: instance 0 cannot start: t/a#0: cannot place 58")


def test_check_suite_reports_the_same_problems_once(tmp_path):
    body = GENERATED.replace("count = 2", "count = 4") + "[scenario.dynamic]\ncount = 58\n"
    path = _suite(tmp_path, body, solvers='["test-run-strict:w=0.5"]')
    problems = check_suite(path)
    assert problems == _problems(path)
    assert len(problems) == 2


def test_validate_prints_them_in_one_line_each_and_exits_1(tmp_path):
    from mapfbench.cli import main

    path = _suite(tmp_path, GENERATED, solvers='["test-run-strict:w=0.5"]')
    result = CliRunner().invoke(main, ["validate", str(path)])
    assert result.exit_code == 1
    assert "Traceback" not in result.output
    assert f"{path}:3: solver 'test-run-strict:w=0.5': w must be >= 1, got 0.5" in result.output


def test_dynamic_obstacles_with_only_planners_would_run_nothing(tmp_path):
    dynamic = GENERATED + "[scenario.dynamic]\ncount = 3\n"
    path = _suite(tmp_path, dynamic)
    assert _problems(path) == [
        f"{path}:3: scenario 'a' has dynamic obstacles and only planners, which cannot "
        "account for them: every run would be not_applicable"
    ]
    assert (
        _problems(_suite(tmp_path, dynamic, solvers='["test-run-strict", "test-run-broken"]')) == []
    )
    # an explicit --solver choice is the user's: its not_applicable rows are what was asked
    assert _problems(path, solvers=[parse_spec("test-run-strict")]) == []
