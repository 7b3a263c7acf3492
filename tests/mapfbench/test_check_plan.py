"""mapfbench check-plan: another solver's plan checked with the simulator's rules."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np
import pytest
from click.testing import CliRunner

from mapfbench.cli import main
from mapfbench.formats import write_map, write_scen
from mapfbench.grid import Grid
from mapfbench.interchange import parse_visualizer

QUICK = Path(__file__).resolve().parents[2] / "scenarios" / "movingai" / "quick.toml"
ROOM = ("movingai:room-32-32-4", "movingai:room-32-32-4-random-1")


def invoke(*args: object):
    return CliRunner().invoke(main, [str(a) for a in args])


@pytest.fixture()
def world(tmp_path: Path):
    """A 3x4 map with one obstacle at row 1, column 1; returns a writer of its scen."""
    blocked = np.zeros((3, 4), dtype=bool)
    blocked[1, 1] = True
    grid = Grid(blocked)
    write_map(grid, tmp_path / "w.map")

    def scen(starts: list[tuple[int, int]], goals: list[tuple[int, int]]) -> tuple[Path, Path]:
        write_scen(tmp_path / "w.scen", "w.map", grid, np.array(starts), np.array(goals))
        return tmp_path / "w.map", tmp_path / "w.scen"

    return scen


def _plan(tmp_path: Path, steps: list[list[tuple[int, int]]]) -> Path:
    """A visualizer file from per-timestep (row, col) cells (written as (x, y))."""
    lines = ["solution="] + [
        f"{t}:" + "".join(f"({c},{r})," for r, c in cells) for t, cells in enumerate(steps)
    ]
    path = tmp_path / "plan.txt"
    path.write_text("\n".join(lines) + "\n")
    return path


def test_valid_plan_prints_cost_and_lower_bound(world, tmp_path: Path) -> None:
    m, s = world([(0, 0), (2, 0)], [(0, 2), (2, 1)])
    # agent 1 arrives at t=1 and waits while agent 0 walks on: cost 2 + 1
    plan = _plan(tmp_path, [[(0, 0), (2, 0)], [(0, 1), (2, 1)], [(0, 2), (2, 1)]])
    res = invoke("check-plan", m, s, plan)
    assert (res.exit_code, res.output) == (0, "cost 3 (lower bound 3)\n")


@pytest.mark.parametrize(
    ("starts", "goals", "step", "kind", "xy"),
    [
        ([(0, 0), (0, 2)], [(0, 1), (0, 3)], [(0, 1), (0, 1)], "vertex", "(1,0)"),
        ([(0, 2), (0, 3)], [(0, 3), (0, 2)], [(0, 3), (0, 2)], "swap", "(2,0)"),
    ],
)
def test_conflict(world, tmp_path: Path, starts, goals, step, kind, xy) -> None:
    m, s = world(starts, goals)
    plan = _plan(tmp_path, [starts, step])
    res = invoke("check-plan", m, s, plan)
    assert res.exit_code == 1
    assert res.output == f"{plan}: conflict at t=1 between agents 0 and 1 ({kind}) at {xy}\n"


def test_static_obstacle_and_jump_and_goal(world, tmp_path: Path) -> None:
    m, s = world([(1, 0)], [(1, 2)])
    res = invoke("check-plan", m, s, _plan(tmp_path, [[(1, 0)], [(1, 1)]]))
    assert res.exit_code == 1 and "static obstacle or off the map at (1,1) at t=1" in res.output
    res = invoke("check-plan", m, s, _plan(tmp_path, [[(1, 0)], [(1, 2)]]))
    assert res.exit_code == 1 and "agent 0 jumps to (2,1)" in res.output
    res = invoke("check-plan", m, s, _plan(tmp_path, [[(1, 0)], [(0, 0)]]))
    assert (
        res.exit_code == 1 and "agent 0 ends at (0,0), not at its goal (2,1) at t=1" in res.output
    )


def test_tracker_csv(world, tmp_path: Path) -> None:
    m, s = world([(0, 0), (2, 0)], [(0, 2), (2, 1)])
    csv = tmp_path / "sub.csv"
    csv.write_text('agents,solution_plan\n2,"2r\nr"\n2,"u\nr"\n')
    res = invoke("check-plan", m, s, csv)
    assert res.exit_code == 1
    assert res.output.splitlines() == [
        f"{csv}:2: cost 3 (lower bound 3)",
        f"{csv}:4: agent 0 moves into a static obstacle or off the map at (0,-1) at t=1",
    ]


@pytest.mark.parametrize(
    ("text", "line", "why"),
    [
        ("agents=2\nsolution=\n0:(0,0),(0,2),\n1:(1,0),(1\n", 4, "expected 't:(x,y)"),
        ("solution=\n0:(0,0),(0,2),\n2:(1,0),(0,2),\n", 3, "expected timestep 1, got 2"),
        ("agents=3\nsolution=\n0:(0,0),(0,2),\n", 1, "agents=3 but the solution moves 2"),
        ('agents,solution_plan\n2,"r\n3x"\n', 2, "solution_plan: not a run-length"),
        ('agents,solution_plan\n1,"r\nr"\n', 2, "agents is 1 but solution_plan has 2"),
    ],
)
def test_malformed_file_is_one_line_naming_it(world, tmp_path, text, line, why) -> None:
    m, s = world([(0, 0), (0, 2)], [(0, 1), (0, 3)])
    bad = tmp_path / "bad.txt"
    bad.write_text(text)
    res = invoke("check-plan", m, s, bad)
    assert res.exit_code == 2
    assert res.output.startswith(f"Error: {bad}:{line}: ") and why in res.output
    assert len(res.output.splitlines()) == 1 and "Traceback" not in res.output


def _vertex_corruption(steps: np.ndarray) -> tuple[int, int, int] | None:
    """(t, i, j): agent i can step at t into the cell agent j enters at t + 1."""
    for t in range(steps.shape[0] - 1):
        for i in range(steps.shape[1]):
            for j in range(steps.shape[1]):
                if i != j and np.abs(steps[t + 1, j] - steps[t, i]).sum() == 1:
                    return t, i, j
    return None


def test_exported_run_checks_then_a_corrupted_step_is_a_conflict(tmp_path: Path) -> None:
    out = tmp_path / "res"
    res = invoke(
        "run", "--scenario", QUICK, "--out", out, "--limit", 1, "--solver", "cbs", "-j", 1,
        "--quiet", "--time-limit", 60,
    )  # fmt: skip
    assert res.exit_code == 0, res.output
    assert invoke("export", out, "--format", "visualizer", "--out", tmp_path / "v").exit_code == 0
    assert invoke("export", out, "--format", "tracker", "--out", tmp_path / "t.csv").exit_code == 0
    good = tmp_path / "v" / "room-32-32-4-k10-0-cbs.txt"
    res = invoke("check-plan", *ROOM, good)
    assert res.exit_code == 0 and re.fullmatch(r"cost \d+ \(lower bound \d+\)\n", res.output)
    res = invoke("check-plan", *ROOM, tmp_path / "t.csv")  # the two room rows (5, 10 agents)
    assert res.exit_code == 0 and len(res.output.splitlines()) == 2
    assert all(" cost " in line for line in res.output.splitlines())

    text = good.read_text().splitlines()
    head = text.index("solution=") + 1
    pos = parse_visualizer(good.read_text()).positions
    assert pos is not None
    found = _vertex_corruption(pos)
    assert found is not None
    t, i, j = found
    cells = pos[t + 1].copy()
    cells[i] = cells[j]
    text[head + t + 1] = f"{t + 1}:" + "".join(f"({c},{r})," for r, c in cells)
    bad = tmp_path / "bad.txt"
    bad.write_text("\n".join(text) + "\n")
    res = invoke("check-plan", *ROOM, bad)
    a, b = sorted((i, j))
    x, y = int(cells[j, 1]), int(cells[j, 0])
    assert res.exit_code == 1
    assert (
        res.output
        == f"{bad}: conflict at t={t + 1} between agents {a} and {b} (vertex) at ({x},{y})\n"
    )


def test_tracker_plan_of_an_agent_on_its_goal_is_an_empty_line(world, tmp_path: Path) -> None:
    m, s = world([(0, 0), (2, 0)], [(0, 1), (2, 0)])
    csv = tmp_path / "sub.csv"
    csv.write_text('agents,solution_plan\n2,"r\n"\n')
    res = invoke("check-plan", m, s, csv)
    assert (res.exit_code, res.output) == (0, "cost 1 (lower bound 1)\n")


def test_plan_for_other_starts_and_a_bad_scen(world, tmp_path: Path) -> None:
    m, s = world([(0, 0), (0, 2)], [(0, 1), (0, 3)])
    plan = tmp_path / "p.txt"
    plan.write_text("starts=(0,0),(3,0),\nsolution=\n0:(0,0),(3,0),\n")
    res = invoke("check-plan", m, s, plan)
    assert res.exit_code == 1 and res.output.startswith(f"{plan}: its starts= differ from")
    plan.write_text("solution=\n0:(1,0),(2,0),\n")
    res = invoke("check-plan", m, s, plan)
    assert res.output == f"{plan}: agent 0 starts at (1,0), not at its start (0,0) at t=0\n"
    m, s = world([(0, 0), (0, 2)], [(0, 1), (0, 1)])  # two agents share a goal
    plan.write_text("solution=\n0:(0,0),(2,0),\n")
    res = invoke("check-plan", m, s, plan)
    assert res.exit_code == 2 and "agents 0 and 1 share the goal" in res.output
    assert len(res.output.splitlines()) == 1 and res.output.startswith(f"Error: {s}: ")
