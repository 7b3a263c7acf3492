"""scripts/validate_checkpoints.py: checkpoints compared on validation pairs of a suite."""

from __future__ import annotations

import pandas as pd
import pytest

from tests.scripts import load_script

validate_script = load_script("validate_checkpoints")


def _runs() -> pd.DataFrame:
    return pd.DataFrame(
        {
            "solver": ["a", "a", "a", "b", "b", "b"],
            "scenario": ["s-50", "s-50", "s-100", "s-50", "s-50", "s-100"],
            "success": [True, False, True, True, True, None],
            "moving_cost_mean": [1.2, None, 1.4, 1.1, 1.3, None],
        }
    )


def test_table_has_success_per_scenario_in_suite_order() -> None:
    table = validate_script.validation_table(_runs(), ["s-50", "s-100"])
    assert list(table.columns[:2]) == ["s-50", "s-100"]
    assert table.loc["a", "s-50"] == 50.0
    assert table.loc["a", "s-100"] == 100.0
    # a missing success (a run that errored) is a failure
    assert table.loc["b", "s-100"] == 0.0
    assert table.loc["a", "successes"] == 2 and table.loc["b", "successes"] == 2
    assert table.loc["a", "runs"] == 3


def test_moving_cost_is_the_mean_over_successful_runs() -> None:
    table = validate_script.validation_table(_runs())
    assert table.loc["a", "moving_cost"] == pytest.approx(1.3)
    assert table.loc["b", "moving_cost"] == pytest.approx(1.2)


def test_the_suites_own_seed_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        validate_script.main(
            ["g2rl/checkpoints/g2rl.pt", "--seed", "2021", "--out", "unused", "--limit", "1"]
        )
    assert exc.value.code == 2
    assert "suite's own seed" in capsys.readouterr().err


def test_a_missing_checkpoint_is_refused(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        validate_script.main(["no/such.pt", "--out", "unused", "--limit", "1"])
    assert exc.value.code == 2
    assert "no such checkpoint: no/such.pt" in capsys.readouterr().err
