"""The report's figures: their data against hand-made results, and their matplotlib axes."""

from __future__ import annotations

import numpy as np
import pytest

from mapfbench.figures import (
    MissingDependencyError,
    flowtime_data,
    is_multi_robot,
    moving_cost_data,
    reached_curves,
    require_matplotlib,
)
from mapfbench.report import load_results, make_figures
from tests.mapfbench.test_report import hand_made


@pytest.fixture
def results(tmp_path):
    return load_results(hand_made(tmp_path / "r"))


def test_reached_curves_count_arrivals_per_step(results):
    curves = {c.solver: c for c in reached_curves(results.runs, results.agents, "s1")}
    a, b = curves["A"], curves["B"]
    assert list(a.steps) == list(range(11))  # 0..max_steps
    # A#0 arrivals at 4 and 6; A#1 one arrival at 4
    assert a.counts[0].tolist() == [0, 0, 0, 0, 1, 1, 2, 2, 2, 2, 2]
    assert a.counts[1].tolist() == [0, 0, 0, 0, 1, 1, 1, 1, 1, 1, 1]
    # B#1 timed out without recorded agents: nobody reached; B#2 is not applicable: left out
    assert b.counts.shape == (2, 11)
    assert b.counts[1].tolist() == [0] * 11
    assert b.mean[4] == 1.0 and b.std[4] == 1.0


def test_flowtime_charges_runs_without_agents_the_step_limit_for_every_robot(results):
    data = {d.solver: d for d in flowtime_data(results.runs, "s1")}
    assert data["A"].values.tolist() == [10, 14]
    assert data["A"].failed.tolist() == [False, True]
    assert data["B"].values.tolist() == [8, 20]  # 2 robots x 10 steps for the timeout
    assert data["B"].failed.tolist() == [False, True]
    assert data["B"].limit == 20


def test_moving_cost_data_uses_only_robots_that_arrived(results):
    data = moving_cost_data(results.runs, results.agents, "s2")
    assert data["A"].tolist() == [1.2]
    assert data["B"].tolist() == []
    assert is_multi_robot(results.runs, results.agents, "s1")
    assert not is_multi_robot(results.runs, results.agents, "s2")


def test_multi_robot_figure_has_reached_and_flowtime_axes(results):
    pytest.importorskip("matplotlib")
    from mapfbench.figures import multi_robot_figure

    fig = multi_robot_figure(results.runs, results.agents, ["s1"])
    top, bottom = fig.axes[0], fig.axes[1]
    assert top.get_xlabel() == "time step" and top.get_ylabel() == "robots reached"
    assert top.get_title() == "s1 (2 robots)"
    lines = {ln.get_label(): ln for ln in top.get_lines() if ln.get_label() != "_run"}
    assert set(lines) == {"A", "B"}
    assert np.allclose(lines["A"].get_ydata(), [0, 0, 0, 0, 1, 1, 1.5, 1.5, 1.5, 1.5, 1.5])
    # two runs a solver: no band of one std, a thin line per run instead
    assert len(top.collections) == 0
    assert sum(ln.get_label() == "_run" for ln in top.get_lines()) == 4
    assert bottom.get_xlabel().startswith("flowtime")
    # two runs a solver: a point per run, a row per solver, not a histogram
    assert bottom.get_ylabel().startswith("a point per run") and not bottom.patches
    ticks = [t.get_text() for t in bottom.get_yticklabels()]
    assert ticks == ["A (1 failed)", "B (1 failed)"]
    assert bottom.get_legend_handles_labels()[1] == ["every robot failed"]
    limit = next(ln for ln in bottom.get_lines() if ln.get_label() == "every robot failed")
    assert list(limit.get_xdata()) == [20, 20]
    assert fig.legends and [t.get_text() for t in fig.legends[0].get_texts()] == ["A", "B"]


def test_single_robot_figure_shows_points_for_few_robots(results):
    pytest.importorskip("matplotlib")
    from mapfbench.figures import single_robot_figure

    fig = single_robot_figure(results.runs, results.agents, ["s2"])
    (ax,) = fig.axes
    assert ax.get_ylabel().startswith("moving cost")
    assert [t.get_text() for t in ax.get_xticklabels()] == ["s2"]
    legend = ax.get_legend()
    assert [t.get_text() for t in legend.get_texts()] == ["A"]  # B: no robot arrived
    assert not ax.patches  # one robot: no box
    (points,) = ax.collections
    assert np.allclose(points.get_offsets()[:, 1], [1.2])


def _many(tmp_path, name: str, runs_per_solver: int, robots: int):
    """Scenario ``m`` with solvers A and B, ``runs_per_solver`` instances of ``robots``."""
    from tests.mapfbench.test_report import agent_row, run_row, write_results

    runs, agents = [], []
    for solver, extra in (("A", 0), ("B", 1)):
        for i in range(runs_per_solver):
            runs.append(run_row("m", i, solver, n_agents=robots, flowtime=8 + i + extra))
            agents += [
                agent_row("m", i, solver, k, 4, 1.0 + 0.1 * (i + k + extra)) for k in range(robots)
            ]
    return load_results(write_results(tmp_path / name, runs, agents))


def test_no_histogram_or_box_from_fewer_than_five_runs(tmp_path):
    pytest.importorskip("matplotlib")
    from mapfbench.figures import MIN_DISTRIBUTION, multi_robot_figure, single_robot_figure

    assert MIN_DISTRIBUTION == 5
    few, enough = _many(tmp_path, "few", 4, 2), _many(tmp_path, "enough", 5, 2)
    bottom = multi_robot_figure(few.runs, few.agents, ["m"]).axes[1]
    assert not bottom.patches and len(bottom.collections) == 2  # points, a set per solver
    assert sorted(len(c.get_offsets()) for c in bottom.collections) == [4, 4]
    top = multi_robot_figure(few.runs, few.agents, ["m"]).axes[0]
    assert not top.collections  # no std band from 4 runs
    fig = multi_robot_figure(enough.runs, enough.agents, ["m"])
    assert fig.axes[1].patches and fig.axes[1].get_ylabel() == "instances"
    assert len(fig.axes[0].collections) == 2  # a band per solver
    # single robot: 4 robots a solver are points, 5 a box
    one_few, one_enough = _many(tmp_path, "one-few", 4, 1), _many(tmp_path, "one-enough", 5, 1)
    (ax,) = single_robot_figure(one_few.runs, one_few.agents, ["m"]).axes
    assert not ax.patches and [len(c.get_offsets()) for c in ax.collections] == [4, 4]
    (ax,) = single_robot_figure(one_enough.runs, one_enough.agents, ["m"]).axes
    assert len(ax.patches) == 2 and not ax.collections


def test_a_solver_keeps_its_colour_and_place_in_every_figure(tmp_path):
    pytest.importorskip("matplotlib")
    from mapfbench.figures import multi_robot_figure, single_robot_figure, solver_colors
    from tests.mapfbench.test_report import agent_row, run_row, write_results

    runs = [run_row("m", 0, s, flowtime=8) for s in ("g2rl", "astar", "cbs")]
    runs += [run_row("s", 0, "g2rl", n_agents=1, flowtime=4)]
    agents = [agent_row("m", 0, s, k, 4, 1.0) for s in ("g2rl", "astar", "cbs") for k in (0, 1)]
    agents += [agent_row("s", 0, "g2rl", 0, 4, 1.0)]
    rs = load_results(write_results(tmp_path / "r", runs, agents))
    # drawn on their own, with different solver subsets: g2rl has one colour
    multi = multi_robot_figure(rs.runs, rs.agents, ["m"])
    single = single_robot_figure(rs.runs, rs.agents, ["s"])
    mean_line = {ln.get_label(): ln for ln in multi.axes[0].get_lines()}["g2rl"]
    (points,) = single.axes[0].collections
    color = solver_colors(["g2rl"])["g2rl"]
    assert mean_line.get_color() == color
    assert tuple(points.get_facecolor()[0][:3]) == pytest.approx(_rgb(color))
    assert solver_colors(["astar", "cbs", "g2rl"])["g2rl"] == color
    # every panel and legend shows the solvers in the order given (the report's tables')
    order = ["cbs", "g2rl", "astar"]
    fig = multi_robot_figure(rs.runs, rs.agents, ["m"], solver_colors(order))
    assert [t.get_text() for t in fig.legends[0].get_texts()] == order
    assert [t.get_text() for t in fig.axes[1].get_yticklabels()] == order


def _rgb(color: str) -> tuple[float, float, float]:
    c = color.lstrip("#")
    return tuple(int(c[i : i + 2], 16) / 255 for i in (0, 2, 4))  # type: ignore[return-value]


def test_report_figures_split_multi_and_single_robot_scenarios(results):
    pytest.importorskip("matplotlib")
    from mapfbench.figures import MULTI_CAPTION, SINGLE_CAPTION

    figs = make_figures(results)
    assert [(f.name, f.scenarios) for f in figs] == [
        ("multi-robot-1", ("s1",)),
        ("single-robot-1", ("s2",)),
    ]
    assert [f.caption for f in figs] == [MULTI_CAPTION, SINGLE_CAPTION]
    assert len(figs[0].figure.axes) == 2 and len(figs[1].figure.axes) == 1


def test_multi_robot_figures_take_three_scenarios_each(tmp_path):
    pytest.importorskip("matplotlib")
    from tests.mapfbench.test_report import agent_row, run_row, write_results

    names = [f"m{i}" for i in range(4)]
    runs = [run_row(n, 0, "A", flowtime=8) for n in names]
    agents = [agent_row(n, 0, "A", k, 4, 1.0) for n in names for k in range(2)]
    figs = make_figures(write_results(tmp_path / "r", runs, agents))
    assert [len(f.scenarios) for f in figs] == [3, 1]
    assert len(figs[0].figure.axes) == 6  # 2 rows x 3 columns


def test_missing_matplotlib_is_named_with_the_extra(monkeypatch):
    import sys

    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)
    with pytest.raises(MissingDependencyError, match=r"mapfbench\[plot\]"):
        require_matplotlib()
