"""--resume: refused when the suite file, seed or solvers differ; --force mixes and records."""

from __future__ import annotations

from pathlib import Path

import pyarrow as pa
import pyarrow.parquet as pq
import pytest
from click.testing import CliRunner

from mapfbench.cli import main
from mapfbench.results import ResultWriter, directory_metadata, read_metadata, read_results
from mapfbench.runner import ResumeError, resume_conflicts, run_suite
from mapfbench.scenario import instance_seed, load_suite
from mapfbench.solvers import parse_spec
from tests.mapfbench.tiny_suites import free_scenario, suite_text


def _suite(count: int) -> str:
    return suite_text("resume", 7, ["astar", "global-replanning"], free_scenario("free", 2, count))


@pytest.fixture()
def suite_file(tmp_path: Path) -> Path:
    p = tmp_path / "suite.toml"
    p.write_text(_suite(2))
    return p


@pytest.fixture()
def half_done(suite_file: Path, tmp_path: Path) -> Path:
    """A results directory holding the first instance of each job (seed 7)."""
    out = tmp_path / "r"
    run_suite(load_suite(suite_file), out, limit=1)
    return out


def _files(d: Path) -> dict[str, bytes]:
    return {p.name: p.read_bytes() for p in sorted(d.rglob("*")) if p.is_file()}


def test_resume_with_another_seed_is_refused_naming_it_and_writes_nothing(suite_file, half_done):
    before = _files(half_done)
    with pytest.raises(ResumeError, match=r"seed 8 here, 7 in the directory") as info:
        run_suite(load_suite(suite_file, seed=8), half_done, resume=True)
    assert "\n" not in str(info.value) and "--force" in str(info.value)
    assert _files(half_done) == before


def test_resume_after_editing_the_suite_is_refused_naming_the_suite_file(suite_file, half_done):
    suite_file.write_text(_suite(3))
    with pytest.raises(ResumeError, match=r"suite file [0-9a-f\"]+\.\.\. here") as info:
        run_suite(load_suite(suite_file), half_done, resume=True)
    assert "seed" not in str(info.value) and "solvers" not in str(info.value)


def test_resume_with_other_solvers_is_refused_naming_each_difference(suite_file, half_done):
    solvers = [parse_spec("astar"), parse_spec("hca"), parse_spec("global-replanning:backoff=0")]
    with pytest.raises(ResumeError) as info:
        run_suite(load_suite(suite_file), half_done, resume=True, solvers=solvers)
    msg = str(info.value)
    assert "hca only in this run" in msg
    assert "global-replanning only in the directory" in msg
    assert "global-replanning:backoff=0.0 only in this run" in msg


def test_resume_of_the_same_run_goes_on(suite_file, half_done):
    summary = run_suite(load_suite(suite_file), half_done, resume=True)
    assert (summary.skipped, summary.ran) == (2, 2)
    assert "forced_resume" not in read_metadata(half_done / "runs.parquet")


def test_forced_resume_mixes_and_records_both_in_the_metadata(suite_file, half_done):
    summary = run_suite(load_suite(suite_file, seed=8), half_done, resume=True, force=True)
    assert summary.ran == 2
    meta = read_metadata(half_done / "runs.parquet")
    assert meta["suite_seed"] == 8
    assert meta["forced_resume"] == ["seed 8 here, 7 in the directory"]
    assert [p["suite_seed"] for p in meta["previous"]] == [7]
    runs, _ = read_results(half_done)
    seeds = {instance_seed(7, "free", 0), instance_seed(8, "free", 1)}
    assert len(runs) == 4 and set(runs["seed"]) == seeds  # both seeds' rows are there
    # a further forced resume keeps the whole history
    run_suite(load_suite(suite_file, seed=9), half_done, resume=True, force=True, limit=1)
    meta = directory_metadata(half_done)
    assert [p["suite_seed"] for p in meta["previous"]] == [7, 8]


def test_resume_into_the_parts_of_an_interrupted_run_checks_their_provenance(suite_file, tmp_path):
    out = tmp_path / "interrupted"
    writer = ResultWriter(out, {"suite_seed": 7}, flush_every=1)
    writer.add({"scenario": "free", "instance": 0, "solver": "astar", "status": "ok"}, [])
    # no close(): the process died here, leaving parts/ alone
    with pytest.raises(ResumeError, match="seed 8 here, 7 in the directory"):
        run_suite(load_suite(suite_file, seed=8), out, resume=True)


def test_resume_conflicts_ignore_fields_older_results_lack():
    assert resume_conflicts({"suite_seed": 1}, {"suite_seed": 1, "suite_sha256": "ab"}) == []
    assert resume_conflicts({}, {"suite_seed": 2}) == []


def test_cli_resume_with_another_seed_is_one_line_and_exit_1(suite_file, half_done):
    args = ["run", "--scenario", str(suite_file), "--out", str(half_done), "-q", "--resume"]
    res = CliRunner().invoke(main, [*args, "--seed", "8"])
    assert res.exit_code == 1, res.output
    (line,) = res.output.strip().splitlines()
    assert line.startswith(f"Error: {half_done}: --resume would mix results: seed 8 here")
    assert "Traceback" not in res.output
    res = CliRunner().invoke(main, [*args, "--seed", "8", "--force"])
    assert res.exit_code == 0, res.output
    assert read_metadata(half_done / "runs.parquet")["suite_seed"] == 8


def test_cli_force_without_resume_is_a_usage_error(suite_file, tmp_path):
    res = CliRunner().invoke(
        main, ["run", "--scenario", str(suite_file), "--out", str(tmp_path / "x"), "--force"]
    )
    assert res.exit_code == 2 and "--force" in res.output and "needs --resume" in res.output
    assert not (tmp_path / "x").exists()


@pytest.mark.parametrize("damage", ["truncated", "foreign"])
def test_cli_resume_on_a_damaged_runs_file_is_one_line(suite_file, half_done, damage):
    runs = half_done / "runs.parquet"
    if damage == "truncated":
        runs.write_bytes(runs.read_bytes()[:200])
    else:
        pq.write_table(pa.table({"x": [1, 2]}), runs)
    res = CliRunner().invoke(
        main, ["run", "--scenario", str(suite_file), "--out", str(half_done), "-q", "--resume"]
    )
    assert res.exit_code == 1, res.output
    (line,) = res.output.strip().splitlines()
    assert str(runs) in line and "Traceback" not in res.output
