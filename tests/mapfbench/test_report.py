"""The report: numbers against a hand-made result set, layout, combining directories, HTML."""

from __future__ import annotations

import math
import sys
from html import escape as html_escape
from pathlib import Path
from typing import Any

import pandas as pd
import pytest
from click.testing import CliRunner

from mapfbench.cli import main
from mapfbench.report import (
    build_report,
    format_csv,
    format_html,
    format_markdown,
    load_results,
    summarize,
)
from mapfbench.results import ResultWriter


def run_row(scenario: str, instance: int, solver: str, **kw: Any) -> dict[str, Any]:
    row: dict[str, Any] = {
        "scenario": scenario,
        "instance": instance,
        "solver": solver,
        "status": "ok",
        "success": True,
        "seed": 100 + instance,
        "n_agents": 2,
        "max_steps": 10,
        "height": 8,
        "width": 8,
        "dynamic_count": 0,
        "plan_time_s": 0.01,
        "step_time_ms_mean": math.nan,
    }
    row.update(kw)
    return row


def agent_row(
    scenario: str,
    instance: int,
    solver: str,
    agent: int,
    arrival: int | None,
    moving_cost: float = math.nan,
    **kw: Any,
) -> dict[str, Any]:
    row: dict[str, Any] = {
        "scenario": scenario,
        "instance": instance,
        "solver": solver,
        "agent": agent,
        "reached": arrival is not None,
        "failed": False,
        "arrival_step": arrival,
        "moving_cost": moving_cost,
        "detour_pct": (moving_cost - 1.0) * 100 if arrival is not None else math.nan,
        "start_row": agent,
        "start_col": 0,
        "goal_row": agent,
        "goal_col": 3,
        "collisions": 0,
        "actions": "3r" if arrival is not None else "",
    }
    row.update(kw)
    return row


def write_results(
    path: Path,
    runs: list[dict[str, Any]],
    agents: list[dict[str, Any]],
    meta: dict[str, Any] | None = None,
) -> Path:
    """A results directory written the way the runner writes one."""
    writer = ResultWriter(path, meta or {"suite": "hand", "suite_sha256": "ab" * 32})
    for run in runs:
        key = (run["scenario"], run["instance"], run["solver"])
        mine = [a for a in agents if (a["scenario"], a["instance"], a["solver"]) == key]
        writer.add(run, mine)
    writer.close()
    return path


def hand_made(path: Path) -> Path:
    """Scenario s1 (2 robots, limit 10) with solvers A and B; s2 (1 robot) with A and B.

    A: s1#0 both arrive (moving cost 1.0, 1.5; steps 4, 6), s1#1 one arrives (2.0, step 4).
    B: s1#0 both arrive (1.0, 1.0; steps 4, 4), s1#1 timed out, s1#2 not applicable.
    """
    runs = [
        run_row("s1", 0, "A", flowtime=10, moving_cost_mean=1.25, detour_pct_mean=25.0),
        run_row(
            "s1", 1, "A", success=False, flowtime=14, moving_cost_mean=2.0, detour_pct_mean=100.0
        ),
        run_row("s1", 0, "B", flowtime=8, moving_cost_mean=1.0, detour_pct_mean=0.0),
        run_row("s1", 1, "B", status="timeout", success=False, flowtime=math.nan),
        run_row("s1", 2, "B", status="not_applicable", success=False, flowtime=math.nan),
        run_row("s2", 0, "A", n_agents=1, flowtime=5, moving_cost_mean=1.2),
        run_row("s2", 0, "B", n_agents=1, success=False, flowtime=10, moving_cost_mean=math.nan),
    ]
    agents = [
        agent_row("s1", 0, "A", 0, 4, 1.0),
        agent_row("s1", 0, "A", 1, 6, 1.5),
        agent_row("s1", 1, "A", 0, 4, 2.0),
        agent_row("s1", 1, "A", 1, None),
        agent_row("s1", 0, "B", 0, 4, 1.0),
        agent_row("s1", 0, "B", 1, 4, 1.0),
        agent_row("s2", 0, "A", 0, 5, 1.2),
        agent_row("s2", 0, "B", 0, None),
    ]
    return write_results(path, runs, agents)


def _value(summary: pd.DataFrame, scenario: str, solver: str, metric: str) -> pd.Series:
    sel = summary[
        (summary.scenario == scenario) & (summary.solver == solver) & (summary.metric == metric)
    ]
    assert len(sel) == 1
    return sel.iloc[0]


def test_summary_numbers_match_the_hand_computed_ones(tmp_path):
    s = summarize(hand_made(tmp_path / "r"))
    # success over every applicable run: a timeout is a failure, not_applicable is left out
    row = _value(s, "s1", "B", "success_rate")
    assert row["mean"] == 0.5 and row["n"] == 2
    assert _value(s, "s1", "A", "success_rate")["mean"] == 0.5
    # moving cost over the robots that reached their goal: 1.0, 1.5, 2.0
    row = _value(s, "s1", "A", "moving_cost")
    assert row["mean"] == pytest.approx(1.5) and row["n"] == 3
    assert row["std"] == pytest.approx(math.sqrt((0.25 + 0 + 0.25) / 3))
    row = _value(s, "s1", "A", "flowtime")
    assert row["mean"] == 12 and row["std"] == 2
    # B's timed-out run has no flowtime: only the one that has counts
    row = _value(s, "s1", "B", "flowtime")
    assert row["mean"] == 8 and row["n"] == 1
    row = _value(s, "s1", "A", "detour_pct")
    assert row["mean"] == pytest.approx(50.0)
    assert math.isnan(_value(s, "s2", "B", "moving_cost")["mean"])


def test_markdown_puts_the_best_in_bold_and_nothing_when_all_tie(tmp_path):
    text = format_markdown(summarize(hand_made(tmp_path / "r")))
    lines = text.splitlines()

    def row(title: str, scenario: str) -> str:
        start = lines.index(f"### {title}")
        return next(ln for ln in lines[start:] if ln.startswith(f"| {scenario} |"))

    # a tie of all: no bold; a rate shows (successes/runs)
    assert row("Success rate", "s1") == "| s1 | 50.0% (1/2) | 50.0% (1/2) |"
    assert row("Success rate", "s2") == "| s2 | **100.0% (1/1)** | 0.0% (0/1) |"
    # n values averaged per cell: robots that arrived, runs with a flowtime
    assert row("Moving cost", "s1") == "| s1 | 1.50 (0.41) n=3 | **1.00 (0.00) n=2** |"
    assert row("Moving cost", "s2") == "| s2 | 1.20 n=1 | — |"  # one value: no contest, no std
    assert row("Flowtime", "s1") == "| s1 | 12.0 (2.0) n=2 | **8.0 n=1** |"
    assert row("Detour percentage", "s1") == "| s1 | 50.0% (41) n=3 | **0.0% (0) n=2** |"
    assert "### Computing time" not in text  # no solver has step times


def test_csv_is_the_long_summary(tmp_path):
    text = format_csv(summarize(hand_made(tmp_path / "r")))
    assert text.splitlines()[0] == "scenario,solver,metric,mean,std,n,runs,successes"
    assert "s1,A,moving_cost,1.5," in text


def test_two_directories_sit_side_by_side(tmp_path):
    a = write_results(
        tmp_path / "base",
        [run_row("s1", 0, "astar", flowtime=10)],
        [agent_row("s1", 0, "astar", 0, 5, 1.0), agent_row("s1", 0, "astar", 1, 5, 1.0)],
    )
    b = write_results(
        tmp_path / "g2rl",
        [run_row("s1", 0, "g2rl", flowtime=9)],
        [agent_row("s1", 0, "g2rl", 0, 4, 0.9), agent_row("s1", 0, "g2rl", 1, 5, 1.0)],
    )
    rs = load_results([a, b])
    assert sorted(set(rs.runs.solver)) == ["astar", "g2rl"]
    assert all(not src.renamed for src in rs.sources)
    assert "| s1 | 10.0 n=1 | **9.0 n=1** |" in format_markdown(summarize(rs))


def test_the_same_run_in_two_directories_keeps_both_under_new_labels(tmp_path):
    runs = [run_row("s1", 0, "astar", flowtime=10)]
    agents = [agent_row("s1", 0, "astar", 0, 5, 1.0)]
    old = write_results(tmp_path / "old", runs, agents)
    new = write_results(tmp_path / "new", [run_row("s1", 0, "astar", flowtime=7)], agents)
    rs = load_results([old, new])
    assert set(rs.runs.solver) == {"astar@old", "astar@new"}
    assert set(rs.runs.flowtime) == {10, 7}
    assert set(rs.agents.solver) == {"astar@old", "astar@new"}
    assert rs.sources[0].renamed == {"astar": "astar@old"}
    # directories with one name are told apart by position
    (tmp_path / "x").mkdir()
    twin = write_results(tmp_path / "x" / "old", runs, agents)
    rs = load_results([old, twin])
    assert set(rs.runs.solver) == {"astar@1", "astar@2"}


def test_scenarios_come_in_natural_order_not_alphabetical(tmp_path):
    runs = [
        run_row(name, 0, "A", flowtime=1) for name in ("free-150", "free-50", "free-100", "alpha")
    ]
    d = write_results(tmp_path / "r", runs, [])
    s = summarize(d)
    assert list(dict.fromkeys(s.scenario)) == ["alpha", "free-50", "free-100", "free-150"]


def test_scenarios_follow_the_suite_file_when_it_is_at_hand(tmp_path):
    suite = tmp_path / "suite.toml"
    suite.write_text(
        '[suite]\nname = "x"\n[[scenario]]\nname = "zeta"\n[[scenario]]\nname = "alpha"\n'
    )
    runs = [run_row(name, 0, "A", flowtime=1) for name in ("alpha", "zeta")]
    d = write_results(tmp_path / "r", runs, [], meta={"suite_file": str(suite)})
    assert list(dict.fromkeys(summarize(d).scenario)) == ["zeta", "alpha"]


def test_html_is_one_self_contained_page_with_tables_and_figures(tmp_path):
    pytest.importorskip("matplotlib")
    out = build_report(hand_made(tmp_path / "r"), "html")
    text = out.text
    assert text.startswith("<!DOCTYPE html>") and text.rstrip().endswith("</html>")
    assert "<td><b>1.00 (0.00) n=2</b></td>" in text
    # figures are embedded, nothing is fetched from elsewhere
    assert text.count('src="data:image/png;base64,') == 2  # multi-robot s1, single-robot s2
    assert 'src="http' not in text and "<link" not in text
    assert out.figure_files == ()  # no --figures: nothing written beside it
    assert "hand" in text  # the provenance of each directory is listed


def test_markdown_with_out_writes_png_files_and_links_them(tmp_path):
    pytest.importorskip("matplotlib")
    report = tmp_path / "out" / "report.md"
    res = build_report(hand_made(tmp_path / "r"), "markdown", out=report)
    names = sorted(p.name for p in res.figure_files)
    assert names == ["multi-robot-1.png", "single-robot-1.png"]
    for p in res.figure_files:
        assert p.read_bytes().startswith(b"\x89PNG")
        assert f"](report-figures/{p.name})" in res.text


def _hide_matplotlib(monkeypatch: pytest.MonkeyPatch) -> None:
    for name in list(sys.modules):
        if name == "matplotlib" or name.startswith("matplotlib."):
            monkeypatch.delitem(sys.modules, name)
    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import matplotlib -> ImportError


def test_without_matplotlib_the_report_says_so_and_still_has_the_tables(tmp_path, monkeypatch):
    _hide_matplotlib(monkeypatch)
    d = hand_made(tmp_path / "r")
    for fmt in ("html", "markdown"):
        res = build_report(d, fmt, out=tmp_path / f"report.{fmt}")
        assert res.figure_files == ()
        assert any("matplotlib" in n and "mapfbench[plot]" in n for n in res.notes)
        assert "matplotlib" in res.text and "Moving cost" in res.text
    html = build_report(d, "html").text
    assert "data:image/png" not in html and "<b>1.00 (0.00) n=2</b>" in html


def test_cli_report_without_matplotlib_warns_and_exits_zero(tmp_path, monkeypatch):
    _hide_matplotlib(monkeypatch)
    d = hand_made(tmp_path / "r")
    out = tmp_path / "r.html"
    res = CliRunner().invoke(main, ["report", str(d), "--format", "html", "--out", str(out)])
    assert res.exit_code == 0, res.output
    assert "matplotlib" in res.output  # the warning
    assert "Success rate" in out.read_text()


def test_cli_report_combines_directories_and_writes_html(tmp_path):
    pytest.importorskip("matplotlib")
    d = hand_made(tmp_path / "r")
    other = write_results(
        tmp_path / "o",
        [run_row("s1", 0, "C", flowtime=6)],
        [agent_row("s1", 0, "C", 0, 3, 1.0), agent_row("s1", 0, "C", 1, 3, 1.0)],
    )
    out = tmp_path / "all.html"
    figs = tmp_path / "figs"
    res = CliRunner().invoke(
        main,
        [
            "report",
            str(d),
            str(other),
            "--format",
            "html",
            "--out",
            str(out),
            "--figures",
            str(figs),
        ],
    )
    assert res.exit_code == 0, res.output
    text = out.read_text()
    assert "<th>C</th>" in text and "<td><b>100.0% (1/1)</b></td>" in text
    # C alone has the highest success rate of s1: no other solver's costs compete with its
    assert "<td>6.0 n=1</td>" in text
    assert sorted(p.name for p in figs.iterdir()) == ["multi-robot-1.png", "single-robot-1.png"]


def test_format_html_escapes_names():
    summary = pd.DataFrame(
        [
            {
                "scenario": "<s>",
                "solver": "a&b",
                "metric": "flowtime",
                "mean": 1.0,
                "std": 0.0,
                "n": 1,
            }
        ]
    )
    text = format_html(summary)
    assert "&lt;s&gt;" in text and "a&amp;b" in text and "<s>" not in text


def test_a_solver_with_a_lower_success_rate_is_never_bold_for_its_costs(tmp_path):
    # free-disappear of the smoke suite: astar solves one instance of two (the other is an
    # invalid plan, no flowtime), with the lowest flowtime and moving cost of the row
    runs = [
        run_row("free", 0, "astar", flowtime=16, moving_cost_mean=1.0),
        run_row("free", 1, "astar", status="invalid_plan", success=False, flowtime=math.nan),
    ]
    agents = [agent_row("free", 0, "astar", k, 8, 1.0) for k in (0, 1)]
    for solver, flow, cost in (("cbs", 20, 1.0), ("hca", 22, 1.1)):
        for i in (0, 1):
            runs.append(run_row("free", i, solver, flowtime=flow, moving_cost_mean=cost))
            agents += [agent_row("free", i, solver, k, 10, cost) for k in (0, 1)]
    text = format_markdown(summarize(write_results(tmp_path / "r", runs, agents)))
    lines = text.splitlines()

    def row(title: str) -> str:
        start = lines.index(f"### {title}")
        return next(ln for ln in lines[start:] if ln.startswith("| free |"))

    assert row("Success rate") == "| free | 50.0% (1/2) | **100.0% (2/2)** | **100.0% (2/2)** |"
    assert row("Flowtime") == "| free | 16.0 n=1 | **20.0 (0.0) n=2** | 22.0 (0.0) n=2 |"
    assert (
        row("Moving cost") == "| free | 1.00 (0.00) n=2 | **1.00 (0.00) n=4** | 1.10 (0.00) n=4 |"
    )


def test_ties_are_judged_on_the_value_shown(tmp_path):
    runs = [
        run_row("s", 0, "A", flowtime=10.01),
        run_row("s", 0, "B", flowtime=10.02),
        run_row("s", 0, "C", flowtime=12.0),
    ]
    text = format_markdown(summarize(write_results(tmp_path / "r", runs, [])))
    # A and B both show 10.0: both bold, not just the one a hidden digit favours
    assert "| s | **10.0 n=1** | **10.0 n=1** | 12.0 n=1 |" in text


def test_the_report_says_how_to_read_it(tmp_path):
    res = build_report(hand_made(tmp_path / "r"), "markdown", figures=False)
    text = res.text
    assert "ddof 0" in text and "A blank cell" in text and "—: it has runs but no value" in text
    assert "highest success rate" in text
    # under each heading: what its cells average and what n counts
    assert "### Moving cost\n\nMean (std) over the robots that reached their goal" in text
    assert "n = those robots" in text and "n = those runs" in text


def test_figures_have_captions(tmp_path):
    pytest.importorskip("matplotlib")
    from mapfbench.figures import MULTI_CAPTION, SINGLE_CAPTION

    html = build_report(hand_made(tmp_path / "r"), "html").text
    assert html.count("<figcaption>") == 2
    assert html_escape(MULTI_CAPTION) in html and html_escape(SINGLE_CAPTION) in html
    md = build_report(hand_made(tmp_path / "r"), "markdown", out=tmp_path / "o" / "r.md").text
    assert MULTI_CAPTION in md and SINGLE_CAPTION in md
