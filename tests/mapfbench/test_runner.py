"""Runner: statuses, crash and hang isolation, same results for any --jobs, resume."""

from __future__ import annotations

import time
from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from mapfbench.results import ResultWriter, is_timing, read_results
from mapfbench.runner import plan_jobs, run_job, run_suite
from mapfbench.scenario import load_suite
from mapfbench.solvers import Planner, Policy, parse_spec, register


@register("test-raises")
class Raises(Policy):
    def reset(self, problem):
        pass

    def act(self, obs):
        raise RuntimeError(f"boom at step {obs.t}")


@register("test-hangs")
class Hangs(Planner):
    def plan(self, problem, deadline=None):
        while True:  # ignores its deadline on purpose
            time.sleep(0.05)


@register("test-garbage")
class Garbage(Policy):
    def act(self, obs):
        return "not actions"


@register("test-teleport")
class Teleport(Planner):
    def plan(self, problem, deadline=None):
        return [[tuple(s), tuple(g)] for s, g in zip(problem.starts, problem.goals, strict=True)]


SUITE = """
[suite]
name = "unit"
seed = 3
time_limit = 20.0
solvers = ["astar", "global-replanning"]

[[scenario]]
name = "free"
instances = 3
max_steps = 40
[scenario.map]
generator = "free"
height = 8
width = 8
[scenario.agents]
count = 3

[[scenario]]
name = "dyn"
instances = 2
max_steps = {manhattan_factor = 3.0}
[scenario.map]
generator = "random"
height = 10
width = 10
static_density = 0.1
[scenario.agents]
count = 1
manhattan = 6
[scenario.dynamic]
density = 0.05
"""


@pytest.fixture()
def suite_file(tmp_path: Path) -> Path:
    p = tmp_path / "unit.toml"
    p.write_text(SUITE)
    return p


def _strip_timing(df: pd.DataFrame) -> pd.DataFrame:
    drop = [c for c in df.columns if is_timing(c)]
    return df.drop(columns=drop).reset_index(drop=True)


def test_runs_every_instance_and_solver_with_statuses(suite_file, tmp_path):
    out = tmp_path / "r"
    summary = run_suite(load_suite(suite_file), out, jobs=1)
    runs, agents = read_results(out)
    assert summary.ran == len(runs) == (3 + 2) * 2
    by = runs.set_index(["scenario", "solver"])["status"]
    # a planner cannot face uncontrolled dynamic obstacles
    assert set(by.loc[("dyn", "astar")]) == {"not_applicable"}
    assert set(by.loc[("dyn", "global-replanning")]) == {"ok"}
    assert (runs.loc[runs.scenario == "free", "status"].isin(["ok", "invalid_plan"])).all()
    ok = runs[runs.status == "ok"]
    assert len(agents) == ok["n_agents"].sum()
    assert {"flowtime", "moving_cost_mean", "detour_pct_mean", "step_time_ms_mean"} <= set(runs)


def test_same_seed_same_results_whatever_jobs(suite_file, tmp_path):
    suite = load_suite(suite_file)
    run_suite(suite, tmp_path / "a", jobs=1)
    run_suite(suite, tmp_path / "b", jobs=2)
    ra, aa = read_results(tmp_path / "a")
    rb, ab = read_results(tmp_path / "b")
    pd.testing.assert_frame_equal(_strip_timing(ra), _strip_timing(rb))
    pd.testing.assert_frame_equal(aa, ab)


def test_raising_and_garbage_solvers_give_error_rows_and_the_rest_completes(suite_file, tmp_path):
    suite = load_suite(suite_file)
    specs = [parse_spec(s) for s in ("test-raises", "test-garbage", "global-replanning")]
    run_suite(suite, tmp_path / "r", solvers=specs, limit=1)
    runs, _ = read_results(tmp_path / "r")
    status = runs.set_index(["scenario", "solver"])["status"]
    assert status[("free", "test-raises")] == "error"
    assert (
        "boom at step 0"
        in runs.set_index(["scenario", "solver"]).loc[("free", "test-raises"), "message"]
    )
    assert status[("free", "test-garbage")] == "error"
    assert status[("free", "global-replanning")] == "ok"


def test_hanging_solver_is_killed_and_recorded_as_timeout(suite_file, tmp_path):
    suite = load_suite(suite_file)
    specs = [parse_spec("test-hangs"), parse_spec("global-replanning")]
    t0 = time.monotonic()
    run_suite(suite, tmp_path / "r", solvers=specs, limit=1, time_limit=0.5, jobs=2)
    assert time.monotonic() - t0 < 30
    runs, _ = read_results(tmp_path / "r")
    hung = runs[runs.solver == "test-hangs"].set_index("scenario")["status"]
    assert hung["free"] == "timeout"
    assert hung["dyn"] == "not_applicable"  # a planner never faces dynamic obstacles
    ok = runs[(runs.solver == "global-replanning")]
    assert (ok.status == "ok").all() and len(ok) == 2


def test_a_conflicting_plan_is_invalid_not_accepted(suite_file):
    suite = load_suite(suite_file)
    job = plan_jobs(suite, [parse_spec("test-teleport")], limit=1)[0]
    res = run_job(job)
    assert res.run["status"] == "invalid_plan"
    assert "jump" in res.run["message"]


def test_resume_skips_finished_runs(suite_file, tmp_path):
    suite = load_suite(suite_file)
    out = tmp_path / "r"
    run_suite(suite, out, limit=1)
    with pytest.raises(FileExistsError):
        run_suite(suite, out)
    summary = run_suite(suite, out, resume=True)
    assert summary.skipped == 4 and summary.ran == 6
    runs, _ = read_results(out)
    assert len(runs) == 10 and not runs.duplicated(["scenario", "instance", "solver"]).any()


def test_interrupted_writer_keeps_flushed_parts(tmp_path):
    w = ResultWriter(tmp_path, {"x": 1}, flush_every=1)
    w.add({"scenario": "s", "instance": 0, "solver": "a", "status": "ok"}, [])
    w.add({"scenario": "s", "instance": 1, "solver": "a", "status": "ok"}, [])
    # no close(): as if the process died here
    runs, _ = read_results(tmp_path)
    assert runs["instance"].tolist() == [0, 1]


def test_job_is_a_pure_function_of_its_fields(suite_file):
    suite = load_suite(suite_file)
    job = plan_jobs(suite, [parse_spec("global-replanning")])[-1]
    a, b = run_job(job), run_job(job)
    assert [x["actions"] for x in a.agents] == [x["actions"] for x in b.agents]
    assert np.isclose(a.run["flowtime"], b.run["flowtime"])
