"""The command line, driven through click's CliRunner."""

from __future__ import annotations

from pathlib import Path

import pandas as pd
import pytest
from click.testing import CliRunner

from mapfbench.cli import main

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "scenarios" / "smoke.toml"


def _invoke(*args: str):
    return CliRunner().invoke(main, list(args), catch_exceptions=False)


@pytest.mark.slow
def test_run_then_report_on_the_smoke_suite(tmp_path):
    out = tmp_path / "smoke"
    res = _invoke("run", "--scenario", str(SMOKE), "--out", str(out), "--limit", "1", "-q")
    assert res.exit_code == 0, res.output
    runs = pd.read_parquet(out / "runs.parquet")
    agents = pd.read_parquet(out / "agents.parquet")
    assert len(runs) > 0 and len(agents) > 0
    assert runs.groupby("scenario").instance.max().max() == 0  # --limit 1
    res = _invoke("report", str(out))
    assert res.exit_code == 0, res.output
    assert "### Success rate" in res.output and "| scenario |" in res.output
    res = _invoke("report", str(out), "--format", "csv")
    assert res.exit_code == 0, res.output
    assert res.output.splitlines()[0] == "scenario,solver,metric,mean,std,n,runs,successes"


def test_run_refuses_to_overwrite_without_resume(tmp_path):
    out = tmp_path / "r"
    args = [
        "run",
        "--scenario",
        str(SMOKE),
        "--out",
        str(out),
        "--limit",
        "1",
        "-q",
        "--solver",
        "global-replanning",
    ]
    assert _invoke(*args).exit_code == 0
    res = _invoke(*args)
    assert res.exit_code == 1 and "--resume" in res.output, res.output
    res = _invoke(*args, "--resume")
    assert res.exit_code == 0 and "skipped" in res.output, res.output


def test_run_with_unknown_solver_lists_close_matches(tmp_path):
    res = _invoke(
        "run",
        "--scenario",
        str(SMOKE),
        "--out",
        str(tmp_path / "x"),
        "--solver",
        "global-replaning",
    )
    assert res.exit_code == 2, res.output
    assert "did you mean global-replanning" in res.output


def test_run_with_a_broken_suite_names_file_and_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text('[suite]\nname = "x"\n\n[[scenario]]\nname = "a"\ninstnaces = 3\n')
    res = _invoke("run", "--scenario", str(bad), "--out", str(tmp_path / "x"))
    assert res.exit_code == 1, res.output
    assert f"{bad}:6" in res.output and "instances" in res.output


def test_solvers_lists_kind_observability_description_and_parameters():
    res = _invoke("solvers")
    assert res.exit_code == 0, res.output
    out = res.output.splitlines()
    assert out[0].split() == ["solver", "kind", "sees", "description"]
    lines = {ln.split()[0]: (ln, out[k + 1]) for k, ln in enumerate(out) if not ln[:1].isspace()}
    assert "planner" in lines["astar"][0]
    row, params = lines["local-replanning"]
    assert row.split()[1:3] == ["policy", "local"]
    assert "re-planning" in row.lower()  # the class docstring's first line
    assert params.strip().startswith("parameters:") and "fov: int = 15" in params


def test_validate_accepts_the_shipped_suites():
    for suite in (SMOKE, REPO / "scenarios" / "paper" / "single.toml"):
        res = _invoke("validate", str(suite))
        assert res.exit_code == 0, res.output


def test_validate_reports_every_problem_with_file_and_line(tmp_path):
    bad = tmp_path / "bad.toml"
    bad.write_text(
        '[suite]\nname = "x"\nsolvers = ["astr"]\n\n[[scenario]]\nname = "a"\n'
        'instnaces = 3\n[scenario.map]\ngenerator = "random"\nheight = 8\nwidth = 8\n'
        "[scenario.agents]\ncount = 2\n"
    )
    res = CliRunner().invoke(main, ["validate", str(bad)])
    assert res.exit_code == 1, res.output
    assert f"{bad}:3" in res.output and "astar" in res.output
    assert f"{bad}:7" in res.output and "instances" in res.output


def test_validate_names_a_broken_map_file_and_row(tmp_path):
    (tmp_path / "m.map").write_text("type octile\nheight 2\nwidth 3\nmap\n...\n..\n")
    suite = tmp_path / "s.toml"
    suite.write_text(
        '[suite]\nname = "x"\nsolvers = ["astar"]\n\n[[scenario]]\nname = "a"\n'
        '[scenario.map]\nfile = "m.map"\n[scenario.agents]\ncount = 1\n'
    )
    res = CliRunner().invoke(main, ["validate", str(suite)])
    assert res.exit_code == 1, res.output
    assert "m.map:6" in res.output


def test_generate_writes_map_and_scen_that_a_suite_can_use(tmp_path):
    res = _invoke(
        "generate",
        "--family",
        "random",
        "--height",
        "12",
        "--width",
        "12",
        "--agents",
        "3",
        "--instances",
        "2",
        "--seed",
        "5",
        "--name",
        "g",
        "--out-dir",
        str(tmp_path),
    )
    assert res.exit_code == 0, res.output
    assert (tmp_path / "g.map").exists() and (tmp_path / "g.scen").exists()
    suite = tmp_path / "s.toml"
    suite.write_text(
        '[suite]\nname = "x"\nsolvers = ["global-replanning"]\n\n[[scenario]]\nname = "a"\n'
        'instances = 2\nmax_steps = 60\n[scenario.map]\nfile = "g.map"\n'
        '[scenario.agents]\ncount = 3\nscen = "g.scen"\n'
    )
    assert _invoke("validate", str(suite)).exit_code == 0
    out = tmp_path / "r"
    res = _invoke("run", "--scenario", str(suite), "--out", str(out), "-q")
    assert res.exit_code == 0, res.output
    assert len(pd.read_parquet(out / "runs.parquet")) == 2


def test_generate_rejects_bad_density():
    res = CliRunner().invoke(main, ["generate", "--family", "random", "--static-density", "1.5"])
    assert res.exit_code == 2 and "static-density" in res.output
