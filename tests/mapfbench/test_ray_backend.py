"""Ray backend: the smoke suite's results equal the local backend's; dead workers are retried."""

from __future__ import annotations

import functools
import os
import sys
import time
from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from mapfbench.cli import main
from mapfbench.ray_backend import BackendError, execute_ray
from mapfbench.results import is_timing, read_results
from mapfbench.runner import Job, JobResult, plan_jobs, run_job, run_suite
from mapfbench.scenario import load_suite

ROOT = Path(__file__).resolve().parents[2]
SMOKE = ROOT / "scenarios" / "smoke.toml"
BASELINE = ROOT / "scenarios" / "baselines" / "smoke"
UNREACHED_S = 600.0

ray = pytest.importorskip(
    "ray", reason="the ray backend's tests need Ray: pip install -e '.[ray]' (.ci/run does)"
)
pytestmark = pytest.mark.slow  # a Ray cluster starts for the module


@pytest.fixture(scope="module")
def local_ray():
    """A real local Ray instance with two CPUs, shared by the tests of this module."""
    ray.init(
        num_cpus=2,
        include_dashboard=False,
        log_to_driver=False,
        logging_level="ERROR",
        runtime_env={"env_vars": {"OMP_NUM_THREADS": "1", "OMP_WAIT_POLICY": "PASSIVE"}},
        _system_config={"worker_niceness": 0},
    )
    # The substitute tasks below live in this test module, which Ray workers cannot import.
    ray.cloudpickle.register_pickle_by_value(sys.modules[__name__])
    yield
    ray.shutdown()


def _strip(df: pd.DataFrame) -> pd.DataFrame:
    return df.drop(columns=[c for c in df.columns if is_timing(c)]).reset_index(drop=True)


def _dies_first_time(marker_dir: str, job: Job) -> JobResult:
    marker = Path(marker_dir) / f"{job.scenario.name}-{job.instance}-{job.solver.label}"
    if not marker.exists():
        marker.touch()
        os._exit(1)  # the worker process dies mid-job, as on a lost node
    return run_job(job)


def _always_dies(job: Job) -> JobResult:
    os._exit(1)


def _hangs(job: Job) -> JobResult:
    while True:
        time.sleep(0.05)


def _jobs(n: int) -> list[Job]:
    suite = load_suite(SMOKE)
    return [j for j in plan_jobs(suite) if j.solver.name == "global-replanning"][:n]


def test_smoke_suite_on_ray_matches_the_local_baseline(local_ray, tmp_path):
    # The suite's 10 s wall-clock limit cuts a slow job short on a loaded machine (a timeout
    # row whose metrics are those of the steps it made): a time limit no job reaches makes
    # this a test of determinism, not of the machine's speed.
    summary = run_suite(
        load_suite(SMOKE), tmp_path / "ray", jobs=2, backend="ray", time_limit=UNREACHED_S
    )
    runs, agents = read_results(tmp_path / "ray")
    base_runs, base_agents = read_results(BASELINE)
    assert summary.ran == len(base_runs)
    assert (runs["time_limit_s"] == UNREACHED_S).all()
    runs, base_runs = (df.drop(columns="time_limit_s") for df in (runs, base_runs))
    pd.testing.assert_frame_equal(_strip(runs), _strip(base_runs))
    pd.testing.assert_frame_equal(_strip(agents), _strip(base_agents))


def test_a_job_whose_worker_dies_is_retried_and_gives_the_same_result(local_ray, tmp_path):
    jobs = _jobs(3)
    task = functools.partial(_dies_first_time, str(tmp_path))
    got = dict(execute_ray(jobs, max_in_flight=2, task=task))
    assert len(list(tmp_path.iterdir())) == 3  # every job's first worker died
    for job in jobs:
        want = run_job(job)
        assert got[job].run["status"] == "ok", got[job].run.get("message")
        assert _strip(pd.DataFrame([got[job].run])).equals(_strip(pd.DataFrame([want.run])))


def test_a_job_that_kills_every_worker_gets_an_error_row(local_ray):
    (job,) = _jobs(1)
    ((_, result),) = list(execute_ray([job], retries=1, task=_always_dies))
    assert result.run["status"] == "error"
    assert "ray worker died 2 times" in result.run["message"]


def test_a_hanging_job_is_cancelled_and_recorded_as_timeout(local_ray):
    (job,) = _jobs(1)
    job = Job(job.suite, job.scenario, job.instance, job.solver, time_limit=0.2)
    start = time.monotonic()
    ((_, result),) = list(execute_ray([job], start_slack=1.0, task=_hangs))
    assert result.run["status"] == "timeout", result.run.get("message")
    assert time.monotonic() - start < 30


def test_missing_ray_is_one_clear_error(monkeypatch):
    monkeypatch.setitem(sys.modules, "ray", None)  # import ray now raises ImportError
    with pytest.raises(BackendError, match=r"pip install 'mapfbench\[ray\]'"):
        execute_ray(_jobs(1))


def test_cli_refuses_a_ray_address_without_the_ray_backend(tmp_path):
    result = CliRunner().invoke(
        main,
        ["run", "--scenario", str(SMOKE), "--out", str(tmp_path / "r"), "--ray-address", "auto"],
    )
    assert result.exit_code == 2, result.output
    assert "--ray-address" in result.output and "needs --backend ray" in result.output
    assert not (tmp_path / "r").exists()


def test_cli_runs_on_ray_and_resumes_where_it_stopped(local_ray, tmp_path):
    out = tmp_path / "r"
    args = ["run", "--scenario", str(SMOKE), "--out", str(out), "--backend", "ray"]
    args += ["--solver", "astar", "--quiet"]
    first = CliRunner().invoke(main, [*args, "--limit", "1"])
    assert first.exit_code == 0, first.output
    again = CliRunner().invoke(main, [*args, "--limit", "2", "--resume"])
    assert again.exit_code == 0, again.output
    runs, _ = read_results(out)
    assert sorted(set(runs.instance)) == [0, 1]
    assert not runs.duplicated(["scenario", "instance", "solver"]).any()
