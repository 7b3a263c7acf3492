"""`mapfbench run`: suites checked before anything runs, counts per status, honest exit codes."""

from __future__ import annotations

from pathlib import Path

import pytest
from click.testing import CliRunner

from mapfbench.cli import main
from mapfbench.cli.suite_commands import EXIT_REFUSED, EXIT_SOLVER_FAILED
from mapfbench.results import read_results
from mapfbench.runner import plan_jobs, run_job
from mapfbench.scenario import load_suite
from mapfbench.solvers import Planner, parse_spec, register
from tests.mapfbench.test_runner import Teleport
from tests.mapfbench.tiny_suites import free_scenario, suite_text


@register("test-plans-none")
class PlansNone(Planner):
    def plan(self, problem, deadline=None):
        return None


@register("test-none-for-pairs")
class NoneForPairs(Teleport):
    """None for two agents (an ``error``), a teleporting plan otherwise (``invalid_plan``)."""

    def plan(self, problem, deadline=None):
        return None if problem.num_agents == 2 else super().plan(problem, deadline)


def _suite(tmp_path: Path, solvers: list[str]) -> Path:
    p = tmp_path / "suite.toml"
    p.write_text(
        suite_text("cmd", 1, solvers, free_scenario("two", 2, 2), free_scenario("three", 1, 3))
    )
    return p


def _run(suite: Path, out: Path, *extra: str):
    return CliRunner().invoke(
        main, ["run", "--scenario", str(suite), "--out", str(out), "-q", *extra]
    )


def test_a_solver_the_suite_cannot_make_stops_run_before_anything_runs(tmp_path):
    suite = _suite(tmp_path, ["astar", "ecbs:w=0.5"])
    res = _run(suite, tmp_path / "out")
    assert res.exit_code == EXIT_REFUSED, res.output
    (line,) = res.output.strip().splitlines()
    assert line.startswith(f"{suite}:5: solver 'ecbs:w=0.5'") and "w must be" in line
    assert not (tmp_path / "out").exists()


def test_a_solver_override_the_runner_cannot_make_is_named_as_such(tmp_path):
    suite = _suite(tmp_path, ["astar"])
    res = _run(suite, tmp_path / "out", "--solver", "ecbs:w=0.5")
    assert res.exit_code == EXIT_REFUSED, res.output
    assert "--solver" in res.output and "ecbs:w=0.5" in res.output
    assert not (tmp_path / "out").exists()


def test_validate_reports_a_solver_that_cannot_be_made_at_its_line(tmp_path):
    suite = _suite(tmp_path, ["astar", "ecbs:w=0.5"])
    res = CliRunner().invoke(main, ["validate", str(suite)])
    assert res.exit_code == 1
    assert res.output.strip().splitlines() == [
        line for line in res.output.strip().splitlines() if line.startswith(f"{suite}:5: ")
    ]


def test_summary_counts_each_status_and_names_invalid_plan(tmp_path):
    res = _run(_suite(tmp_path, ["astar", "test-none-for-pairs"]), tmp_path / "out")
    assert res.exit_code == 0, res.output  # test-none-for-pairs failed only some jobs
    summary = res.output.strip().splitlines()[-1]
    assert summary.startswith("6 runs (0 skipped as done): 3 ok, 2 error, 1 invalid_plan")
    assert "timeouts" not in summary


def test_a_solver_failing_every_job_with_one_error_exits_3_and_keeps_the_rows(tmp_path):
    res = _run(_suite(tmp_path, ["astar", "test-plans-none"]), tmp_path / "out")
    assert res.exit_code == EXIT_SOLVER_FAILED, res.output
    assert "error: test-plans-none failed all its 3 jobs: PlansNone.plan() returned None" in (
        res.output
    )
    runs, _ = read_results(tmp_path / "out")
    assert len(runs) == 6
    assert set(runs.loc[runs.solver == "astar", "status"]) == {"ok"}


def test_a_planner_returning_none_gets_a_message(tmp_path):
    suite = load_suite(_suite(tmp_path, ["astar"]))
    (job,) = plan_jobs(suite, [parse_spec("test-plans-none")], limit=1)[:1]
    row = run_job(job).run
    assert row["status"] == "error"
    assert "returned None" in row["message"] and "NoSolution" in row["message"]


@pytest.mark.parametrize("flag", ["--help"])
def test_run_help_documents_the_exit_codes(flag):
    res = CliRunner().invoke(main, ["run", flag])
    text = " ".join(res.output.split())
    for code in ("0 every job ran", "1 refused", "2 bad command line", "3 every job ran"):
        assert code in text
    assert "130 interrupted" in text and "143 terminated (SIGTERM)" in text
