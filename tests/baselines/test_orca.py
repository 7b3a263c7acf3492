"""Tests of the Discrete-ORCA policy."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from baselines.orca import DiscreteORCA
from mapfbench import solvers
from mapfbench.errors import VisibilityError
from mapfbench.grid import Grid
from mapfbench.observation import EMPTY, Observation
from mapfbench.problem import Problem
from mapfbench.runner import run_suite
from mapfbench.scenario import load_suite
from mapfbench.sim import Simulator
from tests.baselines.instances import grid_of

UP, DOWN, LEFT, RIGHT, IDLE = 0, 1, 2, 3, 4


def _free(height: int, width: int) -> Grid:
    return Grid(np.zeros((height, width), dtype=bool))


def _problem(grid: Grid, starts, goals, *, seed: int = 0, max_steps: int = 60, **kw) -> Problem:
    return Problem(grid, np.array(starts), np.array(goals), max_steps=max_steps, seed=seed, **kw)


def _run(policy: DiscreteORCA, problem: Problem) -> Simulator:
    """Run ``policy`` on ``problem`` as the runner does; the finished simulator."""
    sim = Simulator(problem)
    policy.reset(problem)
    n = problem.num_agents
    while not sim.done:
        obs = sim.observe(policy.observability, policy.radius)
        with pytest.raises(VisibilityError):
            obs.entity_map()  # a local policy only ever sees its view
        actions = policy.act(obs)
        assert actions.shape == (n,) and np.issubdtype(actions.dtype, np.integer)
        assert ((actions >= 0) & (actions <= 4)).all()
        sim.step(actions)
    return sim


def _obs(problem: Problem, t: int, positions, others=(), radius: int = 4) -> Observation:
    """A hand-made local observation: agents at ``positions``, more entities at ``others``."""
    pos = np.array(positions, dtype=np.int64).reshape(-1, 2)
    emap = np.full(problem.grid.shape, EMPTY, dtype=np.int64)
    for i, (r, c) in enumerate(pos):
        emap[r, c] = i
    for j, (r, c) in enumerate(others):
        emap[r, c] = len(pos) + j
    active = np.ones(len(pos), dtype=bool)
    return Observation(t, problem.grid, pos, problem.goals, active, emap, "local", radius)


def _random_instance(seed: int, size: int = 14, density: float = 0.25, agents: int = 1, **kw):
    rng = np.random.default_rng(seed)
    grid = Grid(rng.random((size, size)) < density)
    cells = np.argwhere(grid.largest_component())
    pick = cells[rng.choice(len(cells), size=2 * agents, replace=False)]
    return Problem(grid, pick[:agents], pick[agents:], seed=seed, **kw)


# -- construction ------------------------------------------------------------------------
def test_registered_as_orca_with_its_parameters():
    info = solvers.get("orca")
    assert info.factory is DiscreteORCA
    assert info.kind == "policy" and info.observability == "local"
    assert set(info.parameters) == {
        "neighbor_dist",
        "max_neighbors",
        "time_horizon",
        "time_horizon_obst",
        "agent_radius",
        "max_speed",
        "idle_speed",
        "perturbation",
        "backoff",
        "permitted_moves",
        "seed",
    }
    made = solvers.make("orca:neighbor_dist=2.5,agent_radius=0.45,permitted_moves=false")
    assert isinstance(made, DiscreteORCA)
    assert made.agent_radius == 0.45 and not made.permitted_moves


@pytest.mark.parametrize(("dist", "radius"), [(1.0, 1), (2.5, 3), (4.0, 4), (7.2, 8)])
def test_view_half_size_covers_the_neighbour_distance(dist, radius):
    policy = DiscreteORCA(neighbor_dist=dist)
    assert policy.radius == radius and isinstance(policy.radius, int)


@pytest.mark.parametrize(
    ("kwargs", "match"),
    [
        ({"agent_radius": 0.5}, "agent_radius"),
        ({"agent_radius": 0.0}, "agent_radius"),
        ({"neighbor_dist": 0.5}, "neighbor_dist"),
        ({"max_neighbors": 0}, "max_neighbors"),
        ({"max_neighbors": 2.5}, "max_neighbors"),
        ({"time_horizon": 0.0}, "time_horizon"),
        ({"time_horizon_obst": -1.0}, "time_horizon_obst"),
        ({"max_speed": float("inf")}, "max_speed"),
        ({"idle_speed": 1.0}, "idle_speed"),
        ({"perturbation": -0.1}, "perturbation"),
        ({"backoff": 1.0}, "backoff"),
        ({"seed": -1}, "seed"),
    ],
)
def test_bad_parameters_are_refused(kwargs, match):
    with pytest.raises(ValueError, match=match):
        DiscreteORCA(**kwargs)


# -- the scenarios ---------------------------------------------------------------
@pytest.mark.parametrize("gap", range(2, 11))
def test_two_robots_head_on_in_free_space_pass_without_a_collision(gap):
    for seed in range(4):
        problem = _problem(
            _free(9, 13),
            [(4, 1), (4, 1 + gap)],
            [(4, 1 + gap), (4, 1)],
            seed=seed,
            at_goal="disappear",
        )
        sim = _run(DiscreteORCA(), problem)
        assert sim.reached().all(), f"seed {seed}"
        assert sim.collisions.sum() == 0, f"seed {seed}"
        assert sim.arrival_step.max() <= gap + 4  # a sidestep and back, or a short wait


def test_plain_angle_rounding_sends_head_on_robots_into_one_cell():
    # Why moves are checked against the half-planes: ORCA's velocity turns less than 45
    # degrees before the robots meet, so rounding its angle keeps both on a collision
    # course (the simulator then rolls them back).
    for seed in range(4):
        problem = _problem(
            _free(9, 13), [(4, 1), (4, 5)], [(4, 5), (4, 1)], seed=seed, at_goal="disappear"
        )
        sim = _run(DiscreteORCA(permitted_moves=False), problem)
        assert sim.collisions.sum() > 0


def _crossing(arm: int, seed: int) -> Problem:
    size, mid, end = 2 * arm + 1, arm, 2 * arm
    starts = [(mid, 0), (mid, end), (0, mid), (end, mid)]
    goals = [(mid, end), (mid, 0), (end, mid), (0, mid)]
    return _problem(_free(size, size), starts, goals, seed=seed, at_goal="disappear")


@pytest.mark.parametrize("arm", [2, 3, 4, 5])
def test_four_robots_crossing_at_a_point_all_arrive(arm):
    for seed in range(4):
        sim = _run(DiscreteORCA(), _crossing(arm, seed))
        assert sim.reached().all(), f"seed {seed}"
        assert sim.arrival_step.max() <= 2 * arm + 6


@pytest.mark.parametrize("arm", [2, 3, 4, 5])
def test_four_robots_crossing_arrive_with_plain_angle_rounding_too(arm):
    # Slower and with collisions, but the back-off breaks the symmetric retries.
    for seed in range(4):
        sim = _run(DiscreteORCA(permitted_moves=False), _crossing(arm, seed))
        assert sim.reached().all(), f"seed {seed}"


def test_four_robots_crossing_at_a_point_do_not_collide():
    problem = _problem(
        _free(7, 7),
        [(3, 0), (3, 6), (0, 3), (6, 3)],
        [(3, 6), (3, 0), (6, 3), (0, 3)],
        at_goal="disappear",
    )
    sim = _run(DiscreteORCA(), problem)
    assert sim.reached().all() and sim.collisions.sum() == 0


# -- single robot: preferred velocity, static obstacles ----------------------------------
@pytest.mark.parametrize("seed", range(8))
def test_alone_it_follows_a_shortest_path_and_never_hits_a_wall(seed):
    problem = _random_instance(seed, density=0.3, max_steps=200)
    sim = _run(DiscreteORCA(), problem)
    s, g = problem.starts[0], problem.goals[0]
    assert sim.reached()[0]
    assert sim.arrival_step[0] == problem.grid.distance_map((g[0], g[1]))[s[0], s[1]]
    assert sim.collisions[0] == 0  # a move into a static obstacle would count one


def test_two_opposite_shortest_next_cells_still_give_a_move():
    # Around the blocked centre: up and down are both on shortest paths to the goal.
    problem = _problem(grid_of(["...", ".@.", "..."]), [(1, 0)], [(1, 2)], max_steps=20)
    policy = DiscreteORCA()
    policy.reset(problem)
    assert policy.act(_obs(problem, 0, [(1, 0)])).tolist()[0] in (UP, DOWN)
    assert _run(DiscreteORCA(), problem).arrival_step[0] == 4


def test_a_velocity_into_a_wall_falls_back_to_the_next_best_free_move():
    policy = DiscreteORCA()
    policy.reset(_problem(grid_of(["...", ".@.", "..."]), [(0, 1)], [(2, 1)]))
    pos = np.array([[0, 1], [0, 0], [0, 1]])
    vel = np.array([[0.9, 0.2], [-0.9, -0.3], [0.01, 0.01]])
    # down is blocked: right (dot 0.2) wins; up and left are off the map: Idle; too slow.
    assert policy._discretize(vel, pos, None).tolist() == [RIGHT, IDLE, IDLE]
    assert policy.stats()["wall_fallbacks"] == 1


# -- sensing -------------------------------------------------------------------------------
def test_neighbour_velocity_is_estimated_from_its_previous_position():
    # A heads right; an uncontrolled entity 2 cells ahead either came toward A or stood.
    problem = _problem(_free(7, 9), [(3, 0)], [(3, 8)], dynamic_count=1)
    approaching, standing = DiscreteORCA(perturbation=0.0), DiscreteORCA(perturbation=0.0)
    for policy, before in ((approaching, (3, 4)), (standing, (3, 3))):
        policy.reset(problem)
        policy.act(_obs(problem, 0, [(3, 0)], others=[before]))
        policy.act(_obs(problem, 1, [(3, 1)], others=[(3, 3)]))
    fast, slow = approaching.last_velocity[0], standing.last_velocity[0]
    # An entity coming at A takes a bigger bite out of its velocity than a standing one.
    assert np.hypot(*(fast - [0, 1])) > np.hypot(*(slow - [0, 1])) + 0.1


def test_a_neighbour_seen_for_the_first_time_counts_as_standing():
    problem = _problem(_free(7, 9), [(3, 0)], [(3, 8)], dynamic_count=1)
    fresh, standing = DiscreteORCA(perturbation=0.0), DiscreteORCA(perturbation=0.0)
    fresh.reset(problem)
    fresh.act(_obs(problem, 0, [(3, 0)], others=[(0, 8)]))  # out of view at t = 0
    fresh.act(_obs(problem, 1, [(3, 1)], others=[(3, 3)]))
    standing.reset(problem)
    standing.act(_obs(problem, 0, [(3, 0)], others=[(3, 3)]))
    standing.act(_obs(problem, 1, [(3, 1)], others=[(3, 3)]))
    np.testing.assert_allclose(fresh.last_velocity, standing.last_velocity)


def test_uncontrolled_entities_get_all_of_the_avoidance():
    # The same head-on course against a robot (which avoids too) or a dynamic obstacle.
    robots = _problem(_free(7, 9), [(3, 0), (3, 4)], [(3, 8), (3, 0)])
    entity = _problem(_free(7, 9), [(3, 0)], [(3, 8)], dynamic_count=1)
    shared, alone = DiscreteORCA(perturbation=0.0), DiscreteORCA(perturbation=0.0)
    shared.reset(robots)
    shared.act(_obs(robots, 0, [(3, 0), (3, 4)]))
    shared.act(_obs(robots, 1, [(3, 1), (3, 3)]))
    alone.reset(entity)
    alone.act(_obs(entity, 0, [(3, 0)], others=[(3, 4)]))
    alone.act(_obs(entity, 1, [(3, 1)], others=[(3, 3)]))
    change_shared = np.hypot(*(shared.last_velocity[0] - [0, 1]))
    change_alone = np.hypot(*(alone.last_velocity[0] - [0, 1]))
    assert change_alone == pytest.approx(2 * change_shared, rel=1e-6)


def test_entities_beyond_the_neighbour_distance_are_ignored():
    problem = _problem(_free(9, 12), [(4, 0)], [(4, 11)], dynamic_count=1)
    near, far = DiscreteORCA(neighbor_dist=2.0), DiscreteORCA(neighbor_dist=2.0)
    near.reset(problem)
    near.act(_obs(problem, 0, [(4, 0)], others=[(4, 2)], radius=2))
    far.reset(problem)
    far.act(_obs(problem, 0, [(4, 0)], others=[(5, 2)], radius=2))  # sqrt 5 > 2 away
    assert near.last_velocity[0, 1] < 0.99
    assert far.last_velocity[0, 1] == pytest.approx(1.0, abs=0.02)


def test_inactive_robots_idle_and_are_not_seen():
    problem = _problem(_free(5, 5), [(2, 0), (2, 2)], [(2, 4), (0, 0)])
    policy = DiscreteORCA()
    policy.reset(problem)
    pos = np.array([[2, 0], [2, 2]])
    emap = np.full((5, 5), EMPTY, dtype=np.int64)
    emap[2, 0] = 0  # robot 1 has left the world
    obs = Observation(
        0, problem.grid, pos, problem.goals, np.array([True, False]), emap, "local", policy.radius
    )
    assert policy.act(obs).tolist() == [RIGHT, IDLE]
    assert policy.last_velocity[0, 1] == pytest.approx(1.0, abs=0.02)


# -- crowds, reproducibility, the runner ---------------------------------------------------
def test_a_crowd_among_obstacles_mostly_arrives():
    problem = _random_instance(
        3, size=20, density=0.15, agents=20, max_steps=150, at_goal="disappear"
    )
    policy = DiscreteORCA()
    sim = _run(policy, problem)
    assert sim.reached().sum() >= 18
    stats = policy.stats()
    assert set(stats) == {"lp_fallbacks", "wall_fallbacks", "orca_redirects", "backoff_waits"}
    assert stats["orca_redirects"] > 0


def test_runs_among_dynamic_obstacles():
    reached = 0
    for seed in range(10):
        problem = _random_instance(seed, size=16, density=0.1, dynamic_count=12, max_steps=100)
        reached += bool(_run(DiscreteORCA(), problem).reached()[0])
    assert reached >= 8


def test_same_problem_and_seed_give_the_same_actions_and_other_seeds_differ():
    problem = _random_instance(5, size=16, agents=12, max_steps=60, at_goal="disappear")
    policy = DiscreteORCA()
    first = _run(policy, problem).executed_actions()
    again = _run(policy, problem).executed_actions()  # reset() clears every memory
    fresh = _run(DiscreteORCA(), problem).executed_actions()
    other = _run(DiscreteORCA(seed=1), problem).executed_actions()
    np.testing.assert_array_equal(first, again)
    np.testing.assert_array_equal(first, fresh)
    assert not np.array_equal(first, other)


def test_runs_through_the_runner_on_the_smoke_suite(tmp_path):
    suite = load_suite(Path(__file__).resolve().parents[2] / "scenarios" / "smoke.toml")
    summary = run_suite(suite, tmp_path / "out", solvers=[solvers.parse_spec("orca")], jobs=1)
    runs = pd.read_parquet(tmp_path / "out" / "runs.parquet")
    assert len(runs) > 0 and summary is not None
    assert set(runs["status"]) == {"ok"}, runs[["scenario", "status", "message"]]
    assert (runs["step_time_ms_mean"] > 0).all()
