"""scenarios/paper/ablation_fov.toml and ablation_nt.toml: the paper's ablations, on the single
suite's random-map instances, one `g2rl` run per shipped ablation model."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from mapfbench.scenario import build_problem, load_suite

ROOT = Path(__file__).resolve().parents[1]
PAPER = ROOT / "scenarios" / "paper"
MODELS = {
    "ablation_fov.toml": ["fov7", "fov9", "fov11", "fov13", "fov15"],
    "ablation_nt.toml": ["nt1", "nt2", "nt3", "nt4"],
}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_the_suite_runs_each_model_as_the_paper_executes_it_and_g2rl_beside(name: str) -> None:
    suite = load_suite(PAPER / name)
    specs = list(suite.solvers)
    assert [s.name for s in specs] == ["g2rl"] * (len(MODELS[name]) + 1)
    checkpoints = [dict(s.params).get("checkpoint") for s in specs]
    assert checkpoints == [f"shipped:ablation/{m}.pt" for m in MODELS[name]] + [None]
    assert [s.name for s in suite.scenarios] == ["random-50", "random-100", "random-150"]
    assert {s.instances for s in suite.scenarios} == {100}


@pytest.mark.parametrize("name", sorted(MODELS))
def test_the_instances_are_the_single_suites_random_groups(name: str) -> None:
    single = load_suite(PAPER / "single.toml")
    ablation = load_suite(PAPER / name)
    assert (ablation.seed, ablation.time_limit) == (single.seed, single.time_limit)
    by_name = {s.name: s for s in single.scenarios}
    for scenario in ablation.scenarios:
        twin = by_name[scenario.name]
        fields = {f.name for f in dataclasses.fields(scenario)} - {"line", "solvers"}
        assert {f: getattr(scenario, f) for f in fields} == {f: getattr(twin, f) for f in fields}
        for i in (0, 57, 99):
            a = build_problem(ablation, scenario, i)
            b = build_problem(single, twin, i)
            assert np.array_equal(a.grid.blocked, b.grid.blocked)
            assert np.array_equal(a.starts, b.starts) and np.array_equal(a.goals, b.goals)
            assert (a.seed, a.max_steps, a.world, a.dynamic_count) == (
                b.seed,
                b.max_steps,
                b.world,
                b.dynamic_count,
            )
