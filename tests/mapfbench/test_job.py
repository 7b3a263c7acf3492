"""One job: its rows on faults and limits, and rows that replay the run they describe."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from mapfbench.actions import IDLE
from mapfbench.job import Job, failure_result, run_job
from mapfbench.metrics import decode_actions, replay_actions
from mapfbench.observation import Observation
from mapfbench.outcome import trim_idle
from mapfbench.problem import Problem
from mapfbench.runner import plan_jobs
from mapfbench.scenario import build_problem, load_suite
from mapfbench.sim import Simulator
from mapfbench.solvers import Planner, Policy, parse_spec, register


@register("test-job-out-of-range")
class OutOfRange(Policy):
    def act(self, obs: Observation) -> np.ndarray:
        return np.full(len(obs.positions), IDLE + 1)


@register("test-job-no-plan")
class NoPlan(Planner):
    def plan(self, problem: Problem, deadline: float | None = None) -> list[list[tuple[int, int]]]:
        raise TimeoutError


SUITE = """
[suite]
name = "job"
seed = 11
time_limit = 20.0
solvers = ["global-replanning"]

[[scenario]]
name = "crowd"
instances = 1
max_steps = 30
at_goal = "disappear"
[scenario.map]
generator = "random"
height = 9
width = 9
static_density = 0.1
[scenario.agents]
count = 3
"""
DYNAMIC = "[scenario.dynamic]\ndensity = 0.1\n"


@pytest.fixture()
def suite_path(tmp_path: Path) -> Path:
    """The suite with dynamic obstacles."""
    p = tmp_path / "job.toml"
    p.write_text(SUITE + DYNAMIC)
    return p


def _job(suite_path: Path, solver: str, **kw: object) -> Job:
    suite = load_suite(suite_path)
    return plan_jobs(suite, [parse_spec(solver)], **kw)[0]  # type: ignore[arg-type]


def test_the_rows_of_a_job_replay_the_run_they_describe(suite_path: Path) -> None:
    job = _job(suite_path, "global-replanning", record_dynamic=True)
    result = run_job(job)
    assert result.run["status"] == "ok", result.run["message"]
    assert result.run["collisions"] > 0  # blocked moves: intended and executed differ
    problem = build_problem(job.suite, job.scenario, job.instance)
    intended = [decode_actions(a["intended"]) for a in result.agents]
    steps = result.run["steps"]
    replay = Simulator(problem, record_dynamic=True)
    for t in range(steps):
        replay.step(np.array([a[t] if t < len(a) else IDLE for a in intended]))
    outcome = replay.outcome()
    for i, row in enumerate(result.agents):
        assert decode_actions(row["actions"]).tolist() == trim_idle(outcome.executed[i]).tolist()
        assert row["reached"] == outcome.reached[i]
        assert row["collisions"] == outcome.collisions[i]
    assert outcome.dynamic is not None and len(result.dynamic) == outcome.dynamic.shape[1] > 0
    for row in result.dynamic:
        cells = replay_actions((row["start_row"], row["start_col"]), decode_actions(row["actions"]))
        assert cells.tolist() == outcome.dynamic[:, row["obstacle"]].tolist()
        assert row["scenario"] == "crowd" and row["solver"] == "global-replanning"


def test_a_policy_acting_outside_the_five_actions_gets_an_error_row(suite_path: Path) -> None:
    result = run_job(_job(suite_path, "test-job-out-of-range"))
    assert result.run["status"] == "error"
    assert result.run["message"] == "act() returned an action outside 0..4"
    assert result.agents == [] and "plan_time_s" in result.run


def test_a_planner_out_of_time_gets_a_timeout_row_with_nobody_moved(tmp_path: Path) -> None:
    suite_file = tmp_path / "static.toml"
    suite_file.write_text(SUITE)  # no dynamic obstacles: a planner applies
    result = run_job(_job(suite_file, "test-job-no-plan"))
    run = result.run
    assert run["status"] == "timeout" and run["message"] == "planner hit its time limit"
    assert run["steps"] == 0 and run["success"] is False and run["reached_count"] == 0
    assert run["flowtime"] == 3 * run["max_steps"]
    assert [a["actions"] for a in result.agents] == ["", "", ""]


def test_failure_rows_say_why_the_job_has_no_result(suite_path: Path) -> None:
    job = _job(suite_path, "global-replanning")
    killed = failure_result(job, 3.25, "timeout").run
    assert killed["status"] == "timeout" and killed["wall_time_s"] == 3.25
    assert killed["message"] == "killed after 3.2 s (time limit 20 s)"
    died = failure_result(job, 1.0, "worker process died (exit code -9)").run
    assert died["status"] == "error" and died["message"] == "worker process died (exit code -9)"
    assert died["success"] is False and died["solver"] == "global-replanning"
