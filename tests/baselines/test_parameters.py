"""Every baseline solver refuses a parameter outside its domain at construction, in one line."""

from __future__ import annotations

import doctest
import math
import tracemalloc
from pathlib import Path

import numpy as np
import pytest

from baselines.orca import DiscreteORCA
from mapfbench import solvers
from mapfbench.errors import SolverError
from mapfbench.solvers import SolverSpec

EXAMPLE = Path(__file__).resolve().parents[2] / "examples" / "mapfbench-example-solver"

BASELINES = (
    "astar",
    "cbs",
    "ecbs",
    "global-replanning",
    "hca",
    "lacam",
    "local-replanning",
    "orca",
    "pibt",
)

PROBABILITY = "must be a finite number in [0, 1) (a probability below 1), got"
SEED = "seed must be an integer of at least 0 (numpy seeds are non-negative), got -1"
W = "w must be a finite number at least 1 (the suboptimality bound), got"
ORCA_SPEEDS = "must be a finite number in [0, 1) (below max_speed), got"


@pytest.mark.parametrize(
    ("spec", "fragment"),
    [
        ("astar:seed=-1", SEED),
        ("ecbs:w=0.5", f"{W} 0.5"),
        ("ecbs:w=0", f"{W} 0.0"),
        ("ecbs:w=nan", f"{W} nan"),
        ("ecbs:w=inf", f"{W} inf"),
        ("ecbs:heuristic=cg", "heuristic must be one of 'wdg', 'dg', 'none' (ECBS's"),
        ("cbs:heuristic=WDG", "heuristic must be one of 'none', 'cg', 'dg', 'wdg' (CBS's"),
        ("cbs:heuristic=", "heuristic must be one of 'none', 'cg', 'dg', 'wdg'"),
        ("hca:window=-1", "window must be an integer of at least 0 (0 for full HCA*), got -1"),
        ("hca:restarts=-1", "restarts must be an integer of at least 0 (priority orders"),
        ("hca:seed=-1", SEED),
        ("global-replanning:seed=-1", SEED),
        ("pibt:seed=-1", SEED),
        ("lacam:seed=-1", SEED),
        ("global-replanning:backoff=-0.1", f"backoff {PROBABILITY} -0.1"),
        ("local-replanning:backoff=1", f"backoff {PROBABILITY} 1.0"),
        ("local-replanning:backoff=nan", f"backoff {PROBABILITY} nan"),
        ("local-replanning:fov=4", "fov must be odd (the side of a square view centred"),
        ("local-replanning:fov=1", "fov must be an integer of at least 3 (the side of"),
        ("local-replanning:fov=-15", "fov must be an integer of at least 3"),
        ("local-replanning:fov=4000000001", "fov=4000000001 (a 4000000001 x 4000000001 view"),
        ("orca:neighbor_dist=0.5", "neighbor_dist must be a finite number at least 1 (the"),
        ("orca:neighbor_dist=nan", "neighbor_dist must be a finite number at least 1"),
        ("orca:neighbor_dist=inf", "neighbor_dist must be a finite number at least 1"),
        ("orca:neighbor_dist=2e9", "neighbor_dist=2000000000.0 (a 4000000001 x 4000000001"),
        ("orca:max_neighbors=0", "max_neighbors must be an integer of at least 1, got 0"),
        ("orca:time_horizon=0", "time_horizon must be a finite number greater than 0, got 0.0"),
        ("orca:time_horizon=inf", "time_horizon must be a finite number greater than 0"),
        ("orca:time_horizon_obst=-1", "time_horizon_obst must be a finite number greater than"),
        ("orca:max_speed=nan", "max_speed must be a finite number greater than 0, got nan"),
        ("orca:agent_radius=0.5", "agent_radius must be a finite number in (0, 0.5) (robots"),
        ("orca:agent_radius=0", "agent_radius must be a finite number in (0, 0.5)"),
        ("orca:idle_speed=nan", f"idle_speed {ORCA_SPEEDS} nan"),
        ("orca:idle_speed=1", f"idle_speed {ORCA_SPEEDS} 1.0"),
        ("orca:perturbation=-0.1", f"perturbation {ORCA_SPEEDS} -0.1"),
        ("orca:backoff=inf", f"backoff {PROBABILITY} inf"),
        ("orca:seed=-1", SEED),
    ],
)
def test_a_value_outside_its_domain_is_one_solver_error(spec, fragment):
    with pytest.raises(SolverError) as caught:
        solvers.make(spec)
    message = str(caught.value)
    assert message.startswith(f"solver {solvers.parse_spec(spec).label!r}: ")
    assert fragment in message
    assert "\n" not in message


@pytest.mark.parametrize(
    ("name", "key", "value", "fragment"),
    [
        # values a Python caller (or a hand-built spec) can pass, which no spec text gives
        ("hca", "window", math.inf, "window must be an integer of at least 0"),
        ("hca", "window", math.nan, "window must be an integer of at least 0"),
        ("hca", "restarts", 2.5, "restarts must be an integer of at least 0"),
        ("local-replanning", "fov", 15.0, "fov must be an integer of at least 3"),
        ("orca", "max_neighbors", True, "max_neighbors must be an integer of at least 1"),
        ("ecbs", "w", "1.5", "w must be a finite number at least 1"),
        ("orca", "agent_radius", None, "agent_radius must be a finite number in (0, 0.5)"),
        ("cbs", "bypass", "false", "bypass must be true or false, got 'false'"),
        ("ecbs", "explicit", "no", "explicit must be true or false, got 'no'"),
        ("orca", "permitted_moves", 2, "permitted_moves must be true or false, got 2"),
        ("cbs", "heuristic", None, "heuristic must be one of 'none', 'cg', 'dg', 'wdg' (CBS's"),
    ],
)
def test_a_hand_built_spec_is_checked_alike(name, key, value, fragment):
    with pytest.raises(SolverError, match=r"^solver ") as caught:
        solvers.make(SolverSpec(name, ((key, value),)))
    assert fragment in str(caught.value)


@pytest.mark.parametrize(
    "spec",
    [
        *BASELINES,
        "astar:seed=1099511627776",
        "ecbs:w=1",
        "ecbs:w=1e6",
        "ecbs:heuristic=none",
        "cbs:heuristic=none,bypass=false,prioritize=false",
        "cbs:heuristic=cg",
        "cbs:corridor=false",
        "hca:window=1,restarts=0",
        "local-replanning:fov=3,backoff=0",
        "global-replanning:backoff=0.999",
        "orca:neighbor_dist=1,max_neighbors=1,idle_speed=0,perturbation=0",
        "orca:max_speed=2,idle_speed=1.5,time_horizon=1e6,time_horizon_obst=0.01",
        "orca:agent_radius=0.01,neighbor_dist=9.5,permitted_moves=false",
    ],
)
def test_defaults_and_edge_values_still_construct(spec):
    solver = solvers.make(spec)
    for key, value in solvers.parse_spec(spec).params:
        assert getattr(solver, key) == value


@pytest.mark.parametrize(
    ("name", "key", "value"),
    [
        ("hca", "seed", np.int64(3)),
        ("hca", "window", np.int32(4)),
        ("ecbs", "w", np.float32(1.5)),
        ("ecbs", "w", 2),
        ("cbs", "bypass", 0),
        ("orca", "permitted_moves", np.bool_(False)),
    ],
)
def test_numpy_scalars_and_integer_flags_still_construct(name, key, value):
    solver = solvers.make(SolverSpec(name, ((key, value),)))
    assert getattr(solver, key) == value
    assert type(getattr(solver, key)) in (int, float, bool)


def test_every_registered_baseline_is_covered():
    found = {n for n, info in solvers.available().items() if info.source.startswith("baselines")}
    assert found == set(BASELINES)


def test_orca_builds_its_obstacle_table_only_within_reach():
    # A long sensing range costs the views it needs at run time, not a table over the whole
    # view at construction (a 2001 x 2001 view: about 200 MB of scratch arrays before).
    tracemalloc.start()
    try:
        policy = solvers.make("orca:neighbor_dist=1000")
        peak = tracemalloc.get_traced_memory()[1]
    finally:
        tracemalloc.stop()
    assert peak < 10 * 2**20
    default = solvers.make("orca")
    assert isinstance(policy, DiscreteORCA) and isinstance(default, DiscreteORCA)
    assert policy.radius == 1000 and default.radius is not None
    assert np.array_equal(policy._obs_rows - 1000, default._obs_rows - default.radius)
    assert np.array_equal(policy._obs_offsets, default._obs_offsets)


@pytest.mark.parametrize("patience", [-1, math.nan, 1.5, True, "2"])
def test_the_example_plugin_checks_its_parameter(patience, monkeypatch):
    monkeypatch.syspath_prepend(str(EXAMPLE))
    from mapfbench_example import GreedyDescent

    with pytest.raises(ValueError, match=r"^patience must be an integer of at least 0, got "):
        GreedyDescent(patience=patience)
    assert GreedyDescent(patience=0).patience == 0


def test_the_helpers_examples_hold():
    import mapfbench.parameters

    result = doctest.testmod(mapfbench.parameters)
    assert result.attempted >= 5 and result.failed == 0
