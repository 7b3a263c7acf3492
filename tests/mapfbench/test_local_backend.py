"""The local backend: worker processes give each job's result, whatever happens to a worker."""

from __future__ import annotations

import os
from pathlib import Path

import pandas as pd
import pytest

from mapfbench.job import Job, run_job
from mapfbench.local_backend import execute
from mapfbench.problem import Problem
from mapfbench.results import is_timing
from mapfbench.runner import plan_jobs
from mapfbench.scenario import load_suite
from mapfbench.solvers import Planner, parse_spec, register


@register("test-local-kills-its-worker")
class KillsItsWorker(Planner):
    def plan(self, problem: Problem, deadline: float | None = None) -> list[list[tuple[int, int]]]:
        os._exit(3)  # the worker process dies mid-job, as a crashing extension would


SUITE = """
[suite]
name = "local"
seed = 5
time_limit = 20.0
solvers = ["astar"]

[[scenario]]
name = "open"
instances = 2
max_steps = 30
[scenario.map]
generator = "free"
height = 6
width = 6
[scenario.agents]
count = 2
"""


@pytest.fixture()
def jobs(tmp_path: Path) -> list[Job]:
    p = tmp_path / "local.toml"
    p.write_text(SUITE)
    specs = [parse_spec(s) for s in ("astar", "test-local-kills-its-worker", "global-replanning")]
    return plan_jobs(load_suite(p), specs)


def _run_row(run: dict) -> pd.DataFrame:
    return pd.DataFrame([run]).drop(columns=[c for c in run if is_timing(c)])


def test_every_job_once_with_the_result_it_gives_in_this_process(jobs: list[Job]) -> None:
    fine = [j for j in jobs if j.solver.name != "test-local-kills-its-worker"]
    got = list(execute(fine, n_workers=2))
    assert sorted(j.key for j, _ in got) == sorted(j.key for j in fine)
    for job, result in got:
        want = run_job(job)
        pd.testing.assert_frame_equal(_run_row(result.run), _run_row(want.run))
        assert result.agents == want.agents


def test_a_dead_worker_gives_an_error_row_and_is_replaced(jobs: list[Job]) -> None:
    got = dict(execute(jobs, n_workers=1))  # one worker: its replacement runs the rest
    assert len(got) == len(jobs)
    for job, result in got.items():
        if job.solver.name == "test-local-kills-its-worker":
            assert result.run["status"] == "error"
            assert result.run["message"] == "worker process died (exit code 3)"
        else:
            assert result.run["status"] == "ok", result.run["message"]
