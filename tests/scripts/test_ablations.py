"""scripts/ablations.py: the paper's FOV and N_t ablations, ours beside the paper's."""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import pandas as pd
import pytest

from tests.mapfbench.test_report import agent_row, run_row, write_results
from tests.scripts import load_script

ablations = load_script("ablations")

FOV7 = "g2rl:checkpoint=shipped:ablation/fov7.pt"
FOV9 = "g2rl:checkpoint=/tmp/models/fov9.pt"
NT1 = "g2rl:checkpoint=shipped:ablation/nt1.pt"


# -- labels --------------------------------------------------------------------------------


def test_a_model_is_named_by_its_checkpoint_file_in_any_directory() -> None:
    assert ablations.model_of(FOV7, "fov") == 7
    assert ablations.model_of(FOV9, "fov") == 9
    assert ablations.model_of("g2rl:checkpoint=runs/a/fov15.pt@ablation-fov", "fov") == 15
    assert ablations.model_of("g2rl:checkpoint=shipped:ablation/nt3.pt,threads=1", "nt") == 3


def test_other_labels_are_no_model_of_the_kind() -> None:
    assert ablations.model_of(NT1, "fov") is None  # the other ablation
    assert ablations.model_of(FOV7, "nt") is None
    assert ablations.model_of("g2rl", "fov") is None  # the main model has a row of its own
    assert ablations.model_of("g2rl:checkpoint=/tmp/myfov7.pt", "fov") is None
    assert ablations.model_of("g2rl:checkpoint=/tmp/fov7.pt.bak", "fov") is None
    assert ablations.is_main("g2rl") and ablations.is_main("g2rl@ablation-fov")
    assert not ablations.is_main(FOV7) and not ablations.is_main("g2rl-naive")


def test_model_labels_keep_the_kind_in_increasing_order() -> None:
    labels = ["g2rl", FOV9, NT1, FOV7, "astar"]
    assert ablations.model_labels(labels, ablations.KINDS["fov"]) == {7: FOV7, 9: FOV9}
    assert ablations.model_labels(labels, ablations.KINDS["nt"]) == {1: NT1}


# -- the table, on a small results directory ----------------------------------------------

COSTS = {
    # scenario: solver: moving cost of instances 0..3 (every robot arrives)
    "random-50": {FOV7: [1.6, 1.5, 1.4, 1.5], FOV9: [1.45, 1.35, 1.25, 1.35], "g2rl": [1.2] * 4},
    "random-100": {FOV7: [1.45, 1.35, 1.45, 1.35], FOV9: [1.35, 1.25, 1.35, 1.25]},
}
"""FOV 7 and 9 (and the main model on random-50) on two groups, nothing on random-150; FOV 9
is 0.15 cheaper than 7 on each random-50 pair, 0.10 on each random-100 pair."""


def _results(tmp_path: Path, costs: dict[str, dict[str, list[float]]]) -> Path:
    runs: list[dict[str, Any]] = []
    agents: list[dict[str, Any]] = []
    for scenario, by_solver in costs.items():
        for solver, values in by_solver.items():
            for i, cost in enumerate(values):
                runs.append(
                    run_row(scenario, i, solver, n_agents=1, map="random", moving_cost_mean=cost)
                )
                agents.append(agent_row(scenario, i, solver, 0, 10, cost))
    return write_results(tmp_path / "ablation-fov", runs, agents)


@pytest.fixture
def fov_results(tmp_path: Path) -> Path:
    costs = {sc: {**by, NT1: [9.0] * 4} for sc, by in COSTS.items()}  # an nt model: ignored
    return _results(tmp_path, costs)


def _row(text: str, start: str) -> list[str]:
    line = next(ln for ln in text.splitlines() if ln.startswith(start))
    return [c.strip() for c in line.strip("|").split("|")]


def test_the_table_puts_each_model_beside_the_papers_figure(
    fov_results: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ablations.main(["fov", str(fov_results)])
    text = capsys.readouterr().out
    assert "| group | FOV | moving cost: ours (std) | paper | ours - paper |" in text
    # FOV 7 on random-50: mean 1.50, population std 0.0707; the paper's 1.49
    assert _row(text, "| Random-50 | 7 |")[2:] == ["1.50 (0.07)", "1.49", "+0.01", "100%", "4"]
    assert _row(text, "| Random-100 | 9 |")[2:5] == ["1.30 (0.05)", "1.25", "+0.05"]
    assert _row(text, "| Random-50 | 11 |")[2:] == ["—", "1.32", "—", "—", "—"]  # not run
    # the main model after the group's models, with the paper's main model (FOV 15)
    assert _row(text, "| Random-50 | g2rl.pt |")[2:4] == ["1.20 (0.00)", "1.21"]
    assert _row(text, "| Random-150 | 7 |")[2] == "—"
    groups = [ln.split("|")[1].strip() for ln in text.splitlines() if ln.startswith("| Random")]
    assert list(dict.fromkeys(groups)) == ["Random-50", "Random-100", "Random-150"]
    models = [ln.split("|")[2].strip() for ln in text.splitlines() if ln.startswith("| Random-50")]
    assert models == ["7", "9", "11", "13", "15", "g2rl.pt"]
    assert "9.00" not in text  # the nt model's runs are in no row


def test_the_paired_rows_are_the_larger_model_minus_the_smaller(
    fov_results: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    ablations.main(["fov", str(fov_results), "--seed", "3"])
    text = capsys.readouterr().out
    row = _row(text, "| 9 - 7 | Random-50 |")
    assert row[2:] == ["4", "-0.150 [-0.150, -0.150]", "FOV 9 lower"]
    pooled = _row(text, "| 9 - 7 | **all** |")
    assert pooled[2] == "8" and pooled[3].startswith("-0.125 [") and pooled[4] == "FOV 9 lower"
    assert "| 11 - 9 | — | 0 | — | not run (needs FOV 11, FOV 9) |" in text
    assert "Within 0.05 of the paper's moving cost: 4 of 5 cells with both figures." in text
    assert "- Random-50: 7 yes (+0.010), 9 yes (+0.000), 11 —" in text
    assert "- Random-100: 7 no (+0.070), 9 yes (+0.050), 11 —" in text  # 0.05: within


def test_the_figure_draws_ours_and_the_papers_lines(tmp_path: Path, fov_results: Path) -> None:
    pytest.importorskip("matplotlib")
    png = tmp_path / "img" / "fov.png"
    ablations.main(["fov", str(fov_results), "--figure", str(png)])
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    kind = ablations.KINDS["fov"]
    rs = ablations.load_results(str(fov_results))
    labels = list(dict.fromkeys(rs.runs["solver"]))
    cells = ablations.ablation_cells(
        ablations.summarize(rs),
        ablations.model_labels(labels, kind),
        "g2rl",
        kind,
        pd.read_csv(kind.paper_file),
    )
    legend = [t.get_text() for t in ablations.draw_figure(cells, kind).legends[0].texts]
    # three paper lines; ours on the two groups that ran; the main model where it ran
    assert legend == [
        "Random-50: ours",
        "Random-50: paper",
        "Random-50: g2rl.pt",
        "Random-100: ours",
        "Random-100: paper",
        "Random-150: paper",
    ]


# -- the findings, on made-up paired tables ------------------------------------------------


def _paired(difference: float, low: float, high: float) -> pd.DataFrame:
    """A paired table with just its pooled moving-cost row."""
    return pd.DataFrame(
        [
            {
                "scenario": "all",
                "metric": "moving_cost_mean",
                "pairs": 300,
                "difference": difference,
                "ci_low": low,
                "ci_high": high,
                "verdict": "",
            }
        ]
    )


STEPS = [(9, 7), (11, 9), (13, 11)]


def test_a_clearly_falling_series_holds() -> None:
    tables = {s: _paired(-0.05, -0.07, -0.03) for s in STEPS}
    tables[13, 7] = _paired(-0.15, -0.18, -0.12)
    verdict = ablations.falls_verdict(tables, STEPS, (13, 7))
    assert verdict.holds is True and verdict.word == "holds"
    assert "-0.150 [-0.180, -0.120] below 0" in verdict.why


def test_a_rising_step_is_named_as_not_holding() -> None:
    tables = {s: _paired(-0.05, -0.07, -0.03) for s in STEPS}
    tables[11, 9] = _paired(0.03, 0.01, 0.05)
    tables[13, 7] = _paired(-0.07, -0.10, -0.04)  # below 0 all the same
    verdict = ablations.falls_verdict(tables, STEPS, (13, 7))
    assert verdict.holds is False
    assert "11 - 9 rises" in verdict.why and "9 - 7" not in verdict.why
    assert "13 - 7" not in verdict.why  # its interval is fine


def test_a_span_interval_reaching_zero_does_not_hold() -> None:
    tables = {s: _paired(-0.01, -0.03, 0.01) for s in STEPS}
    tables[13, 7] = _paired(-0.03, -0.06, 0.002)
    verdict = ablations.falls_verdict(tables, STEPS, (13, 7))
    assert verdict.holds is False and "13 - 7 interval" in verdict.why


def test_a_missing_comparison_cannot_tell() -> None:
    tables = {(9, 7): _paired(-0.05, -0.07, -0.03), (11, 9): None}
    verdict = ablations.falls_verdict(tables, STEPS, (13, 7))
    assert verdict.holds is None and verdict.word == "cannot tell"
    assert "11 - 9, 13 - 11, 13 - 7" in verdict.why


def test_an_interval_containing_zero_changes_little() -> None:
    verdict = ablations.little_verdict(_paired(-0.04, -0.09, 0.01), (15, 13))
    assert verdict.holds is True and "contains 0" in verdict.why
    small = ablations.little_verdict(_paired(0.015, 0.01, 0.02), (15, 13))
    assert small.holds is True and "|difference| ≤ 0.02" in small.why
    big = ablations.little_verdict(_paired(-0.05, -0.07, -0.03), (15, 13))
    assert big.holds is False


def test_nt_one_is_clearly_worse_only_when_the_interval_is_below_zero() -> None:
    kind = ablations.KINDS["nt"]
    tables: dict[tuple[int, int], pd.DataFrame | None] = {
        c: None for c in ablations.comparisons(kind)
    }
    tables[4, 1] = _paired(-0.2, -0.25, -0.15)
    tables[4, 3] = _paired(-0.03, -0.05, -0.01)
    lines = ablations.findings(tables, kind)
    assert lines[0].startswith('- "N_t = 1 is clearly worse than 4" (paper): **holds**')
    assert lines[1].startswith('- "3 to 4 changes little" (paper): **does not hold**')
    tables[4, 1] = _paired(-0.2, -0.4, 0.01)
    assert "**does not hold**" in ablations.findings(tables, kind)[0]


# -- bad input -----------------------------------------------------------------------------


def test_results_without_a_model_of_the_kind_exit_2_with_one_line(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    results = _results(tmp_path, {"random-50": {"g2rl": [1.2], NT1: [1.3]}})
    with pytest.raises(SystemExit) as exc:
        ablations.main(["fov", str(results)])
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and str(results) in err
    assert err.startswith("ablations.py: error: no fov model in ")
    assert f"labels: g2rl, {NT1}" in err


def test_an_unknown_kind_is_an_argparse_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        ablations.main(["height", "results/x"])
    assert exc.value.code == 2 and "invalid choice: 'height'" in capsys.readouterr().err


def test_no_results_is_a_usage_error(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exc:
        ablations.main(["nt"])
    assert exc.value.code == 2 and "results directories" in capsys.readouterr().err


def test_the_half_width_is_the_normal_interval_of_the_mean() -> None:
    half = ablations._half_width(pd.Series([0.2, 0.0, math.nan]), pd.Series([4, 1, 0]))
    assert half[0] == pytest.approx(1.96 * 0.1) and half[1] == 0 and math.isnan(half[2])
