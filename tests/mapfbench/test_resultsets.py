"""Tests of mapfbench.resultsets: opening one or more results directories together."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from mapfbench.cli import main
from mapfbench.results import AGENTS_FILE, RUNS_FILE, ResultsError, ResultWriter
from mapfbench.resultsets import (
    ResultSet,
    Source,
    applicable,
    cannot_read,
    directory_metadata,
    load_results,
    natural_key,
    read_directory,
    run_agents,
    scenario_rank,
    success_values,
)
from tests.mapfbench.test_report import agent_row, run_row, write_results


def test_two_directories_are_read_and_combined(tmp_path):
    a = write_results(
        tmp_path / "base",
        [run_row("s-10", 1, "astar", flowtime=3), run_row("s-9", 0, "astar", flowtime=4)],
        [agent_row("s-10", 1, "astar", 0, 3, 1.0), agent_row("s-9", 0, "astar", 0, 4, 1.0)],
        meta={"suite": "base-suite"},
    )
    b = write_results(
        tmp_path / "g2rl",
        [run_row("s-9", 0, "g2rl", flowtime=5)],
        [agent_row("s-9", 0, "g2rl", 0, 5, 1.25)],
        meta={"suite": "g2rl-suite"},
    )
    rs = load_results([a, b])
    # sorted by scenario in natural order (s-9 before s-10), then instance and solver
    assert list(zip(rs.runs.scenario, rs.runs.solver, rs.runs.flowtime, strict=True)) == [
        ("s-9", "astar", 4),
        ("s-9", "g2rl", 5),
        ("s-10", "astar", 3),
    ]
    assert sorted(zip(rs.agents.solver, rs.agents.moving_cost, strict=True)) == [
        ("astar", 1.0),
        ("astar", 1.0),
        ("g2rl", 1.25),
    ]
    assert [(s.path, s.runs, s.renamed) for s in rs.sources] == [(a, 2, {}), (b, 1, {})]
    assert [s.metadata["suite"] for s in rs.sources] == ["base-suite", "g2rl-suite"]
    # one directory, given alone or as a string, reads the same
    one = load_results(str(b))
    assert one.sources == (Source(b, 1, one.sources[0].metadata),)
    pd.testing.assert_frame_equal(one.runs, load_results([b]).runs)


def test_a_run_in_two_directories_gets_the_directory_in_its_label(tmp_path):
    agents = [agent_row("s1", 0, "astar", 0, 5, 1.0)]
    old = write_results(
        tmp_path / "old",
        [run_row("s1", 0, "astar", flowtime=10), run_row("s1", 0, "hca", flowtime=11)],
        agents,
    )
    new = write_results(
        tmp_path / "new",
        # astar repeats a run of old: clash; hca only ran another instance: no clash
        [run_row("s1", 0, "astar", flowtime=7), run_row("s1", 1, "hca", flowtime=12)],
        agents,
    )
    rs = load_results([old, new])
    got = set(zip(rs.runs.solver, rs.runs.flowtime, strict=True))
    assert got == {("astar@old", 10), ("hca", 11), ("astar@new", 7), ("hca", 12)}
    assert set(rs.agents.solver) == {"astar@old", "astar@new"}
    assert [s.renamed for s in rs.sources] == [{"astar": "astar@old"}, {"astar": "astar@new"}]
    # directories with one name are told apart by their position
    (tmp_path / "x").mkdir()
    twin = write_results(tmp_path / "x" / "old", [run_row("s1", 0, "astar")], agents)
    rs = load_results([old, twin])
    assert set(rs.runs.solver) == {"astar@1", "hca", "astar@2"}
    assert rs.sources[1].renamed == {"astar": "astar@2"}


def test_a_directory_without_results_is_an_error(tmp_path):
    good = write_results(tmp_path / "good", [run_row("s1", 0, "A")], [])
    empty = tmp_path / "empty"
    empty.mkdir()
    with pytest.raises(FileNotFoundError) as err:
        load_results([good, empty])
    assert str(err.value) == f"{empty}: no {RUNS_FILE} (and no partial results) found"
    with pytest.raises(FileNotFoundError, match="no results directory given"):
        load_results([])


def test_a_result_set_is_passed_through(tmp_path):
    rs = load_results(write_results(tmp_path / "r", [run_row("s1", 0, "A")], []))
    assert load_results(rs) is rs
    assert isinstance(load_results(tmp_path / "r"), ResultSet)


def test_directory_metadata_is_the_provenance_or_nothing(tmp_path):
    d = write_results(tmp_path / "r", [run_row("s1", 0, "A")], [], meta={"suite": "x", "n": 3})
    assert directory_metadata(d) == {"suite": "x", "n": 3}
    (tmp_path / "bare").mkdir()
    assert directory_metadata(tmp_path / "bare") == {}


def test_cannot_read_names_the_place_and_the_exception():
    assert cannot_read("NEW x", ValueError("bad")) == "NEW x: cannot read results: ValueError: bad"


def test_scenarios_rank_by_the_suite_file_then_naturally(tmp_path):
    suite = tmp_path / "suite.toml"
    suite.write_text('[[scenario]]\nname = "zeta"\n[[scenario]]\nname = "b-10"\n')
    src = Source(tmp_path, 0, {"suite_file": str(suite)})
    names = pd.Series(["a-100", "b-10", "a-20", "zeta"])
    assert scenario_rank(names, [src]) == {"zeta": 0, "b-10": 1, "a-20": 2, "a-100": 3}
    # an unreadable suite file is no order at all
    lost = Source(tmp_path, 0, {"suite_file": str(tmp_path / "gone.toml")})
    assert scenario_rank(names, [lost]) == {"a-20": 0, "a-100": 1, "b-10": 2, "zeta": 3}
    assert sorted(["r2", "r10", "r1"], key=natural_key) == ["r1", "r2", "r10"]


def test_applicable_leaves_out_not_applicable_runs():
    runs = pd.DataFrame({"status": ["ok", "not_applicable", "timeout"], "x": [1, 2, 3]})
    assert list(applicable(runs)["x"]) == [1, 3]
    no_status = pd.DataFrame({"x": [1, 2]})
    assert applicable(no_status) is no_status


def test_run_agents_selects_one_scenario_and_solver():
    agents = pd.DataFrame(
        {"scenario": ["s", "s", "t", "s"], "solver": ["A", "B", "A", "A"], "agent": [0, 0, 0, 1]}
    )
    sel = run_agents(agents, "s", "A")
    assert list(sel.index) == [0, 3]
    empty = pd.DataFrame()
    assert run_agents(empty, "s", "A") is empty


def test_success_values_count_a_missing_value_as_a_failure():
    values = pd.Series([True, None, False, float("nan"), True], dtype=object)
    assert success_values(values).tolist() == [1.0, 0.0, 0.0, 0.0, 1.0]
    assert success_values(pd.Series([True, False])).dtype == float


def _without_agents(tmp_path: Path) -> Path:
    d = write_results(tmp_path / "no-agents", [run_row("s1", 0, "A"), run_row("s1", 0, "B")], [])
    (d / AGENTS_FILE).unlink()
    return d


def _zero_rows(tmp_path: Path) -> Path:
    d = tmp_path / "zero"
    ResultWriter(d, {}).close()  # a run of nothing: both files, no rows
    return d


def test_a_directory_without_agents_or_without_runs_is_refused(tmp_path):
    bare = _without_agents(tmp_path)
    with pytest.raises(ResultsError, match=f"^{bare}: {RUNS_FILE} without {AGENTS_FILE} beside"):
        read_directory(bare)
    zero = _zero_rows(tmp_path)
    with pytest.raises(ResultsError, match=rf"^{zero}: no runs in {RUNS_FILE} \(zero rows\)$"):
        load_results([zero])
    good = write_results(tmp_path / "good", [run_row("s1", 0, "A")], [])
    runs, agents = read_directory(good)  # no agent rows is fine: agents.parquet is there
    assert len(runs) == 1 and agents.empty


@pytest.mark.parametrize("kind", ["no agents.parquet", "zero rows"])
@pytest.mark.parametrize("command", ["report", "compare", "paired"])
def test_results_commands_say_so_in_one_line(tmp_path, kind, command):
    bad = _without_agents(tmp_path) if kind == "no agents.parquet" else _zero_rows(tmp_path)
    good = write_results(tmp_path / "good", [run_row("s1", 0, "A"), run_row("s1", 0, "B")], [])
    args = {
        "report": ["report", str(bad)],
        "compare": ["compare", str(good), str(bad)],
        "paired": ["paired", str(bad), "--solver", "A", "--baseline", "B"],
    }[command]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == (1 if command == "report" else 2), res.output
    assert res.output.count("\n") == 1 and "Traceback" not in res.output, res.output
    assert str(bad) in res.output
    assert (AGENTS_FILE if kind == "no agents.parquet" else "zero rows") in res.output


@pytest.mark.parametrize("command", ["report", "compare", "paired", "render"])
def test_a_truncated_results_file_is_one_line(tmp_path, command):
    bad = write_results(tmp_path / "bad", [run_row("s1", 0, "A"), run_row("s1", 0, "B")], [])
    data = (bad / RUNS_FILE).read_bytes()
    (bad / RUNS_FILE).write_bytes(data[: len(data) // 2])
    good = write_results(tmp_path / "good", [run_row("s1", 0, "A")], [])
    args = {
        "report": ["report", str(bad)],
        "compare": ["compare", str(good), str(bad)],
        "paired": ["paired", str(bad), "--solver", "A", "--baseline", "B"],
        "render": ["render", str(bad), "--scenario", "s1", "--solver", "A"],
    }[command]
    if command == "render":
        args += ["--out", str(tmp_path / "run.svg")]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == (2 if command in ("compare", "paired") else 1), res.output
    assert res.output.count("\n") == 1 and "Traceback" not in res.output, res.output
    # the message of mapfbench.results as it is, not wrapped in another
    message = res.output.split(": ", 1)[1].removeprefix("NEW: ")
    assert message.startswith(f"{bad / RUNS_FILE}: not a readable Parquet file ("), res.output
