"""The learned example solver: trained in the env, saved, loaded and run by the runner."""

from __future__ import annotations

import json
import sys
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("gymnasium", reason="gymnasium is not installed (extra 'env')")

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "mapfbench-example-solver"
sys.path.insert(0, str(EXAMPLE))

from mapfbench_example import tabular  # noqa: E402
from mapfbench_example.train import SUITE, train  # noqa: E402

from mapfbench.job import Job, run_job  # noqa: E402
from mapfbench.scenario import load_suite  # noqa: E402
from mapfbench.solvers import parse_spec, register  # noqa: E402


def test_the_tabular_agent_is_local_of_radius_one() -> None:
    assert (tabular.TabularAgent.observability, tabular.TabularAgent.radius) == ("local", 1)


def test_training_learns_and_the_saved_table_loads(tmp_path: Path) -> None:
    q = train(episodes=5, seed=0)
    assert q.shape == (tabular.N_STATES, tabular.N_ACTIONS) and np.abs(q).sum() > 0
    path = tmp_path / "q.json"
    path.write_text(json.dumps(q.tolist()))
    assert np.allclose(tabular.load_table(path), q)


def test_the_shipped_table_runs_in_the_runner() -> None:
    assert tabular.TABLE.exists()
    register("test-tabular")(tabular.TabularAgent)
    suite = load_suite(SUITE)
    (scenario,) = suite.scenarios
    result = run_job(Job(suite, scenario, 0, parse_spec("test-tabular"), time_limit=20.0))
    assert result.run["status"] == "ok", result.run["message"]
