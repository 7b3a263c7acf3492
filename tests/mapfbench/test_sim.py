"""Tests pinning the simulator: conflict rollback, collisions, arrivals, done and validation."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mapfbench.dynamic import DynamicObstacles
from mapfbench.grid import MOVES, Grid
from mapfbench.observation import BLOCKED, EMPTY
from mapfbench.problem import Problem
from mapfbench.sim import Simulator

U, D, L, R, I = 0, 1, 2, 3, 4  # noqa: E741 - I for Idle reads best in action rows


def grid_of(*rows: str) -> Grid:
    """A grid from text rows: ``@`` is a static obstacle, anything else free."""
    return Grid(np.array([[ch == "@" for ch in row] for row in rows], dtype=bool))


def make(
    rows: tuple[str, ...] | list[str],
    starts: list[tuple[int, int]],
    goals: list[tuple[int, int]] | None = None,
    **kw: object,
) -> Simulator:
    """A simulator on a text map; goals default to a far corner nobody reaches."""
    grid = grid_of(*rows)
    if goals is None:
        free = [tuple(p) for p in grid.free_cells().tolist()]
        spare = [p for p in reversed(free) if p not in starts]
        assert len(spare) >= len(starts), "give the test map spare cells for goals"
        goals = spare[: len(starts)]
    dynamic = kw.pop("dynamic", None)
    kw.setdefault("max_steps", 50)
    kw.setdefault("at_goal", "stay")
    problem = Problem(grid, np.array(starts), np.array(goals), name="unit", **kw)  # type: ignore[arg-type]
    return Simulator(problem, dynamic=dynamic)  # type: ignore[arg-type]


def pos(sim: Simulator) -> list[tuple[int, int]]:
    return [tuple(p) for p in sim.positions.tolist()]


# -- conflicts --------------------------------------------------------------------------
def test_vertex_conflict_rolls_back_both_movers_with_one_collision_each() -> None:
    sim = make(["...."], [(0, 0), (0, 2)])
    sim.step(np.array([R, L]))
    assert pos(sim) == [(0, 0), (0, 2)]
    assert sim.collisions.tolist() == [1, 1]
    assert sim.step_conflicts == 2
    assert sim.executed_actions().tolist() == [[I], [I]]


def test_vertex_conflict_of_three_movers_rolls_back_all() -> None:
    sim = make(["...", "...", "..."], [(0, 1), (1, 0), (1, 2)])
    sim.step(np.array([D, R, L]))  # all into the centre
    assert pos(sim) == [(0, 1), (1, 0), (1, 2)]
    assert sim.collisions.tolist() == [1, 1, 1]


def test_mover_into_staying_agent_is_rolled_back_and_stayer_keeps_its_cell() -> None:
    sim = make(["...."], [(0, 0), (0, 1)])
    sim.step(np.array([R, I]))
    assert pos(sim) == [(0, 0), (0, 1)]
    assert sim.collisions.tolist() == [1, 0]
    assert sim.step_conflicts == 1


def test_swap_conflict_rolls_back_both() -> None:
    sim = make(["...."], [(0, 1), (0, 2)])
    sim.step(np.array([R, L]))
    assert pos(sim) == [(0, 1), (0, 2)]
    assert sim.collisions.tolist() == [1, 1]


def test_following_into_a_vacated_cell_is_allowed() -> None:
    sim = make([".....", "....."], [(0, 0), (0, 1), (0, 2)])
    sim.step(np.array([R, R, R]))
    assert pos(sim) == [(0, 1), (0, 2), (0, 3)]
    assert sim.collisions.tolist() == [0, 0, 0]
    assert sim.step_conflicts == 0
    assert sim.executed_actions()[:, 0].tolist() == [R, R, R]


def test_rotation_of_four_agents_in_a_2x2_block_is_allowed() -> None:
    # 0 1     clockwise: 0 right, 1 down, 2 left, 3 up
    # 3 2
    sim = make(["...", "...", "..."], [(0, 0), (0, 1), (1, 1), (1, 0)])
    sim.step(np.array([R, D, L, U]))
    assert pos(sim) == [(0, 1), (1, 1), (1, 0), (0, 0)]
    assert sim.collisions.tolist() == [0, 0, 0, 0]


def test_rotation_is_rolled_back_as_a_whole_when_one_member_is_blocked() -> None:
    sim = make(["....", "....", "...."], [(0, 0), (0, 1), (1, 1), (1, 0), (0, 2)])
    # agent 4 enters (0, 1) too: a vertex conflict with agent 0 breaks the cycle
    sim.step(np.array([R, D, L, U, L]))
    assert pos(sim) == [(0, 0), (0, 1), (1, 1), (1, 0), (0, 2)]
    assert sim.collisions.tolist() == [1, 1, 1, 1, 1]


def test_rollback_propagates_along_a_chain_of_followers() -> None:
    # A is blocked by the wall, B follows A, C follows B: all stay, each counts one.
    sim = make(["@.....", "......"], [(0, 1), (0, 2), (0, 3), (0, 5)])
    sim.step(np.array([L, L, L, L]))  # agent 3 moves freely into the empty (0, 4)
    assert pos(sim) == [(0, 1), (0, 2), (0, 3), (0, 4)]
    assert sim.collisions.tolist() == [1, 1, 1, 0]
    assert sim.step_conflicts == 3


def test_chain_behind_a_swap_is_rolled_back() -> None:
    sim = make([".....", "....."], [(0, 0), (0, 1), (0, 2)])
    sim.step(np.array([R, R, L]))  # 1 and 2 swap, 0 follows 1
    assert pos(sim) == [(0, 0), (0, 1), (0, 2)]
    assert sim.collisions.tolist() == [1, 1, 1]


def test_static_collisions_off_the_map_and_into_walls_count() -> None:
    sim = make([".@", ".."], [(0, 0)])
    sim.step(np.array([U]))  # off the map
    sim.step(np.array([R]))  # into the wall
    sim.step(np.array([L]))  # off the map
    sim.step(np.array([I]))
    assert pos(sim) == [(0, 0)]
    assert sim.collisions.tolist() == [3]
    assert sim.step_conflicts == 0
    assert sim.executed_actions().tolist() == [[I, I, I, I]]


def test_idle_never_counts_a_collision() -> None:
    sim = make(["...."], [(0, 0), (0, 1)])
    sim.step(np.array([I, I]))
    assert sim.collisions.tolist() == [0, 0]


# -- arrivals ---------------------------------------------------------------------------
def test_disappear_agent_leaves_and_its_cell_is_free_from_the_next_step() -> None:
    sim = make(["...."], [(0, 0), (0, 2)], goals=[(0, 1), (0, 3)], at_goal="disappear")
    sim.step(np.array([R, I]))
    assert sim.arrival_step.tolist() == [1, -1]
    assert sim.in_world.tolist() == [False, True]
    assert sim.active.tolist() == [False, True]
    assert sim.observe().entity_map()[0].tolist() == [EMPTY, EMPTY, 1, EMPTY]
    sim.step(np.array([R, L]))  # agent 1 enters the cell agent 0 left
    assert pos(sim) == [(0, 1), (0, 1)]  # agent 0 keeps its last cell as position
    assert sim.collisions.tolist() == [0, 0]
    assert sim.reached().tolist() == [True, False]
    assert sim.executed_actions().tolist() == [[R, I], [I, L]]


def test_disappear_arrival_and_entry_in_the_same_step_is_a_vertex_conflict() -> None:
    sim = make(["..."], [(0, 0), (0, 2)], goals=[(0, 1), (0, 0)], at_goal="disappear")
    sim.step(np.array([R, L]))
    assert sim.arrival_step.tolist() == [-1, -1]
    assert sim.collisions.tolist() == [1, 1]


def test_disappear_agent_starting_on_its_goal_has_arrived_at_step_zero() -> None:
    sim = make(["..."], [(0, 0), (0, 1)], goals=[(0, 0), (0, 2)], at_goal="disappear")
    assert sim.arrival_step.tolist() == [0, -1]
    assert sim.in_world.tolist() == [False, True]
    sim.step(np.array([I, L]))  # its cell is free
    assert pos(sim)[1] == (0, 0)


def test_stay_arrival_step_is_the_last_entry_and_leaving_resets_it() -> None:
    sim = make(["..."], [(0, 0)], goals=[(0, 1)], at_goal="stay")
    sim.step(np.array([R]))
    assert sim.arrival_step.tolist() == [1]
    assert sim.reached().tolist() == [True]
    assert sim.in_world.tolist() == [True]
    sim.step(np.array([I]))
    assert sim.arrival_step.tolist() == [1]
    sim.step(np.array([U]))  # blocked by the border: still on the goal
    assert sim.arrival_step.tolist() == [1]
    sim.step(np.array([R]))
    assert sim.arrival_step.tolist() == [-1]
    assert sim.reached().tolist() == [False]
    sim.step(np.array([L]))
    assert sim.arrival_step.tolist() == [5]


def test_stay_agent_on_its_goal_blocks_others() -> None:
    sim = make(["..."], [(0, 0), (0, 2)], goals=[(0, 1), (0, 0)], at_goal="stay")
    sim.step(np.array([R, I]))
    sim.step(np.array([I, L]))
    assert pos(sim) == [(0, 1), (0, 2)]
    assert sim.collisions.tolist() == [0, 1]


# -- collision="fail" -------------------------------------------------------------------
def test_fail_mode_first_collision_fails_the_agent_and_removes_it_after_the_step() -> None:
    sim = make(["@..."], [(0, 1), (0, 2)], goals=[(0, 3), (0, 1)], collision="fail")
    sim.step(np.array([L, L]))  # 0 hits the wall, 1 follows it and is rolled back
    assert sim.failed.tolist() == [True, True]
    assert sim.in_world.tolist() == [False, False]
    assert sim.collisions.tolist() == [1, 1]
    assert sim.reached().tolist() == [False, False]
    assert sim.done


def test_fail_mode_failed_agent_frees_its_cell_and_is_ignored() -> None:
    sim = make(["....."], [(0, 0), (0, 3)], goals=[(0, 4), (0, 1)], collision="fail")
    sim.step(np.array([U, I]))
    assert sim.failed.tolist() == [True, False]
    assert sim.observe().entity_map()[0, 0] == EMPTY
    sim.step(np.array([R, L]))  # agent 0's action is ignored
    sim.step(np.array([R, L]))
    assert pos(sim) == [(0, 0), (0, 1)]
    assert sim.collisions.tolist() == [1, 0]
    assert sim.arrival_step.tolist() == [-1, 3]


def test_fail_mode_failed_agent_on_its_goal_has_not_reached() -> None:
    sim = make(["..."], [(0, 0)], goals=[(0, 0)], collision="fail", at_goal="stay")
    assert sim.reached().tolist() == [True]
    sim.step(np.array([U]))
    assert sim.failed.tolist() == [True]
    assert sim.reached().tolist() == [False]
    assert sim.arrival_step.tolist() == [-1]


def test_block_mode_never_fails() -> None:
    sim = make(["@.."], [(0, 1)])
    for _ in range(5):
        sim.step(np.array([L]))
    assert sim.failed.tolist() == [False]
    assert sim.collisions.tolist() == [5]


# -- done -------------------------------------------------------------------------------
def test_done_at_max_steps() -> None:
    sim = make(["...."], [(0, 0)], goals=[(0, 3)], max_steps=2)
    sim.step(np.array([I]))
    assert not sim.done
    sim.step(np.array([I]))
    assert sim.done
    assert sim.t == 2


def test_done_when_every_agent_disappeared() -> None:
    sim = make(["...."], [(0, 0), (0, 3)], goals=[(0, 1), (0, 1)], at_goal="disappear")
    sim.step(np.array([R, I]))
    assert not sim.done
    sim.step(np.array([I, L]))
    assert not sim.done
    sim.step(np.array([I, L]))  # the shared goal is free again
    assert sim.arrival_step.tolist() == [1, 3]
    assert sim.done


def test_done_in_stay_mode_needs_everyone_on_goal_at_once() -> None:
    sim = make(["...."], [(0, 0), (0, 3)], goals=[(0, 1), (0, 2)], at_goal="stay")
    sim.step(np.array([R, I]))
    assert not sim.done
    sim.step(np.array([L, L]))  # 0 leaves while 1 arrives
    assert not sim.done
    sim.step(np.array([R, I]))
    assert sim.done
    assert sim.reached().tolist() == [True, True]


def test_done_when_the_rest_failed_and_the_others_are_home() -> None:
    sim = make(["....", "@..."], [(0, 0), (1, 1)], goals=[(0, 1), (1, 3)], collision="fail")
    sim.step(np.array([R, L]))
    assert sim.failed.tolist() == [False, True]
    assert sim.done


def test_not_done_while_an_agent_is_away() -> None:
    sim = make(["...."], [(0, 0)], goals=[(0, 3)])
    assert not sim.done


# -- actions ----------------------------------------------------------------------------
def test_executed_actions_read_idle_for_blocked_moves_and_grow_with_t() -> None:
    sim = make(["...", "..."], [(0, 0), (1, 0)])
    assert sim.executed_actions().shape == (2, 0)
    sim.step(np.array([R, U]))  # 1 follows 0 into its vacated cell
    sim.step(np.array([L, R]))  # a swap: both rolled back
    sim.step(np.array([D, R]))  # 0 leaves (0, 1), 1 follows
    sim.step(np.array([I, D]))  # 1 runs into 0, who stays
    acts = sim.executed_actions()
    assert acts.dtype == np.int8
    assert acts.tolist() == [[R, I, D, I], [U, I, R, I]]


def test_executed_actions_replay_to_the_final_positions() -> None:
    rng = np.random.default_rng(3)
    sim = make(["....", ".@..", "....", "..@."], [(0, 0), (2, 2), (3, 3)])
    start = sim.positions
    for _ in range(20):
        sim.step(rng.integers(0, 5, size=3))
    replay = start + MOVES[sim.executed_actions()].sum(axis=1)
    assert replay.tolist() == sim.positions.tolist()


def test_inactive_agents_actions_are_ignored() -> None:
    sim = make(["...."], [(0, 0), (0, 3)], goals=[(0, 1), (0, 0)], at_goal="disappear")
    sim.step(np.array([R, I]))
    assert not sim.active[0]
    sim.step(np.array([99, L]))  # garbage for the agent that left is fine
    assert pos(sim)[1] == (0, 2)
    assert sim.executed_actions()[0].tolist() == [R, I]


def test_intended_actions_are_those_given_idle_once_an_agent_left() -> None:
    sim = make(["...."], [(0, 0), (0, 3)], goals=[(0, 1), (0, 0)], at_goal="disappear")
    sim.step(np.array([R, R]))  # agent 1 runs off the map: executed Idle, intended Right
    sim.step(np.array([99, L]))  # agent 0 left the world: its garbage reads Idle
    sim.step(np.array([L, L]))
    assert sim.intended_actions().dtype == np.int8
    assert sim.intended_actions().tolist() == [[R, I, I], [R, L, L]]
    assert sim.executed_actions().tolist() == [[R, I, I], [I, L, L]]


def test_intended_actions_grow_past_max_steps_with_the_executed_ones() -> None:
    sim = make(["...."], [(0, 0)], goals=[(0, 3)], max_steps=2)
    for a in (R, L, R, R, U):
        sim.step(np.array([a]))
    assert sim.intended_actions().tolist() == [[R, L, R, R, U]]
    assert sim.executed_actions().tolist() == [[R, L, R, R, I]]


def test_outcome_is_the_final_state_as_one_record() -> None:
    sim = make(
        ["...", "..."], [(0, 0), (1, 0)], goals=[(0, 2), (1, 1)], collision="fail", max_steps=9
    )
    sim.step(np.array([R, U]))  # agent 1 runs into agent 0's start while 0 leaves: allowed
    sim.step(np.array([R, U]))  # agent 1 off the map: fails
    out = sim.outcome()
    assert out.steps == sim.t == 2
    assert out.reached.tolist() == sim.reached().tolist() == [True, False]
    assert out.arrival_step.tolist() == sim.arrival_step.tolist() == [2, -1]
    assert out.collisions.tolist() == [0, 1]
    assert out.failed.tolist() == [False, True]
    assert out.executed.tolist() == sim.executed_actions().tolist() == [[R, R], [U, I]]
    assert out.intended.tolist() == sim.intended_actions().tolist() == [[R, R], [U, U]]
    assert out.dynamic is None  # not recorded
    sim.step(np.array([I, I]))  # the record is a copy: later steps leave it as it was
    assert out.steps == 2 and out.executed.shape == (2, 2)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(st.integers(0, 2**16))
def test_replaying_the_intended_actions_reproduces_the_run(seed: int) -> None:
    rng = np.random.default_rng(seed)
    grid = Grid(rng.random((7, 7)) < 0.15)
    free = grid.free_cells()
    cells = free[rng.choice(len(free), size=6, replace=False)]
    problem = Problem(
        grid, cells[:3], cells[3:], 15, at_goal="disappear", dynamic_count=3, seed=seed
    )
    first = Simulator(problem, record_dynamic=True)
    while not first.done:
        first.step(rng.integers(0, 5, size=3))
    want = first.outcome()
    again = Simulator(problem, record_dynamic=True)
    for t in range(want.steps):
        again.step(want.intended[:, t])
    got = again.outcome()
    assert got.executed.tolist() == want.executed.tolist()
    assert got.arrival_step.tolist() == want.arrival_step.tolist()
    assert got.collisions.tolist() == want.collisions.tolist()
    assert want.dynamic is not None and got.dynamic is not None
    assert got.dynamic.tolist() == want.dynamic.tolist()


@pytest.mark.parametrize(
    "actions",
    [np.array([5, 4]), np.array([-1, 4]), np.array([4]), np.array([4, 4, 4]), np.array([1.5, 4.0])],
)
def test_invalid_actions_raise_value_error(actions: np.ndarray) -> None:
    sim = make(["...."], [(0, 0), (0, 3)])
    with pytest.raises(ValueError, match="unit"):
        sim.step(actions)
    assert sim.t == 0


def test_integral_float_and_list_actions_are_accepted() -> None:
    sim = make(["...."], [(0, 0), (0, 3)])
    sim.step(np.array([3.0, 2.0]))
    sim.step([3, 2])  # type: ignore[arg-type]
    assert pos(sim) == [(0, 1), (0, 2)]


# -- validation -------------------------------------------------------------------------
@pytest.mark.parametrize(
    ("starts", "goals", "at_goal", "message"),
    [
        ([(0, 1)], [(0, 0)], "stay", r"agent 0 start \(0, 1\) is a static obstacle"),
        ([(0, 0)], [(0, 1)], "stay", r"agent 0 goal \(0, 1\) is a static obstacle"),
        ([(0, 5)], [(0, 0)], "stay", r"agent 0 start \(0, 5\) is off"),
        (
            [(0, 0), (0, 2), (0, 0)],
            [(0, 2), (0, 3), (1, 0)],
            "stay",
            "agents 0 and 2 share the start",
        ),
        ([(0, 0), (0, 2)], [(1, 1), (1, 1)], "stay", "agents 0 and 1 share the goal"),
    ],
)
def test_invalid_problem_raises_value_error_naming_it(
    starts: list[tuple[int, int]], goals: list[tuple[int, int]], at_goal: str, message: str
) -> None:
    problem = Problem(
        grid_of(".@..", "...."),
        np.array(starts),
        np.array(goals),
        10,
        at_goal=at_goal,  # type: ignore[arg-type]
        name="suite/s#3",
    )
    with pytest.raises(ValueError, match=rf"^suite/s#3: {message}"):
        Simulator(problem)


def test_shared_goals_are_fine_in_disappear_mode() -> None:
    problem = Problem(grid_of("...."), np.array([(0, 0), (0, 3)]), np.array([(0, 1), (0, 1)]), 10)
    Simulator(problem)


def test_too_many_dynamic_obstacles_raise_value_error_naming_the_problem() -> None:
    problem = Problem(
        grid_of("...."), np.array([(0, 0)]), np.array([(0, 1)]), 10, dynamic_count=3, name="tiny"
    )
    with pytest.raises(ValueError, match=r"^tiny: cannot place 3 dynamic obstacles"):
        Simulator(problem)


def test_given_obstacle_on_an_agent_start_raises() -> None:
    grid = grid_of("....")
    obstacles = DynamicObstacles(grid, [[(0, 0), (0, 1)]])
    with pytest.raises(ValueError, match="agent's start"):
        make(["...."], [(0, 0)], dynamic=obstacles)


# -- dynamic obstacles in the simulator ------------------------------------------------
def test_agents_and_obstacles_have_ids_in_the_entity_map() -> None:
    grid = grid_of(".....")
    obstacles = DynamicObstacles(grid, [[(0, 3), (0, 4)]])
    sim = make(["....."], [(0, 0), (0, 1)], dynamic=obstacles)
    emap = sim.observe().entity_map()
    assert emap.tolist() == [[0, 1, EMPTY, 2, EMPTY]]
    sim.step(np.array([I, I]))
    assert sim.observe().entity_map().tolist() == [[0, 1, EMPTY, EMPTY, 2]]


def test_agent_and_obstacle_conflict_rolls_back_both_and_counts_for_the_agent() -> None:
    grid = grid_of(".....")
    obstacles = DynamicObstacles(grid, [[(0, 3), (0, 2), (0, 1)]])
    sim = make(["....."], [(0, 1)], dynamic=obstacles)
    sim.step(np.array([R]))  # both want (0, 2)
    assert pos(sim) == [(0, 1)]
    assert sim.dynamic is not None
    assert sim.dynamic.positions.tolist() == [[0, 3]]
    assert sim.collisions.tolist() == [1]


def test_agent_may_follow_an_obstacle() -> None:
    grid = grid_of(".....")
    obstacles = DynamicObstacles(grid, [[(0, 1), (0, 2), (0, 3)]])
    sim = make(["....."], [(0, 0)], dynamic=obstacles)
    sim.step(np.array([R]))
    assert pos(sim) == [(0, 1)]
    assert sim.collisions.tolist() == [0]


def test_given_obstacles_are_copied() -> None:
    grid = grid_of(".....")
    obstacles = DynamicObstacles(grid, [[(0, 3), (0, 4)]])
    sim = make(["....."], [(0, 0)], dynamic=obstacles)
    sim.step(np.array([I]))
    assert obstacles.positions.tolist() == [[0, 3]]


def test_record_dynamic_keeps_every_step() -> None:
    rng = np.random.default_rng(0)
    blocked = rng.random((12, 12)) < 0.15
    blocked[0, 0] = blocked[11, 11] = False
    problem = Problem(Grid(blocked), np.array([(0, 0)]), np.array([(11, 11)]), 30, dynamic_count=6)
    sim = Simulator(problem, record_dynamic=True)
    assert Simulator(problem).dynamic_trajectory() is None
    for _ in range(5):
        sim.step(np.array([I]))
    traj = sim.dynamic_trajectory()
    assert traj is not None
    assert traj.shape == (6, 6, 2)
    assert sim.dynamic is not None
    assert traj[-1].tolist() == sim.dynamic.positions.tolist()
    assert traj[0].tolist() == sim.dynamic.starts.tolist()
    assert (np.abs(np.diff(traj, axis=0)).sum(axis=2) <= 1).all()


def test_same_problem_gives_the_same_obstacles_and_draws_whatever_the_solver() -> None:
    rng = np.random.default_rng(1)
    blocked = rng.random((15, 15)) < 0.15
    blocked[0, 0] = blocked[14, 14] = False
    problem = Problem(
        Grid(blocked), np.array([(0, 0)]), np.array([(14, 14)]), 30, dynamic_count=10, seed=5
    )
    a, b = Simulator(problem), Simulator(problem)
    assert a.dynamic is not None and b.dynamic is not None
    assert np.array_equal(a.dynamic.trajectory_cells, b.dynamic.trajectory_cells)
    # The wait-or-reverse uniforms are drawn every step, so they match across runs even
    # though the agent acts differently.
    for _ in range(10):
        a.step(np.array([I]))
        b.step(np.array([R]))
    assert np.array_equal(a._u, b._u)
    other = Problem(problem.grid, problem.starts, problem.goals, 30, dynamic_count=10, seed=6)
    c = Simulator(other)
    assert c.dynamic is not None
    assert not np.array_equal(c.dynamic.starts, a.dynamic.starts)


def test_generated_obstacles_avoid_agent_starts_and_goals() -> None:
    grid = grid_of("....", "....", "....")
    starts, goals = [(0, 0), (1, 1)], [(2, 3), (0, 3)]
    problem = Problem(grid, np.array(starts), np.array(goals), 10, dynamic_count=8, seed=2)
    sim = Simulator(problem)
    assert sim.dynamic is not None
    taken = {tuple(p) for p in sim.dynamic.starts.tolist()}
    assert len(taken) == 8
    assert not taken & set(starts + goals)


# -- observations -----------------------------------------------------------------------
def test_observation_is_a_snapshot() -> None:
    sim = make(["...."], [(0, 0)])
    obs = sim.observe()
    sim.step(np.array([R]))
    assert obs.entity_map()[0].tolist() == [0, EMPTY, EMPTY, EMPTY]
    assert obs.positions.tolist() == [[0, 0]]
    assert obs.t == 0


def test_local_observation_windows() -> None:
    sim = make(["...", ".@.", "..."], [(0, 0), (2, 2)])
    win = sim.observe("local", radius=1).window(0)
    assert win.tolist() == [
        [BLOCKED, BLOCKED, BLOCKED],
        [BLOCKED, 0, EMPTY],
        [BLOCKED, EMPTY, BLOCKED],
    ]


# -- property-based ---------------------------------------------------------------------
def reference_resolve(
    grid: Grid, cur: list[int], desired: list[int]
) -> tuple[list[int], list[bool]]:
    """The rules of docs/semantics.md written plainly, independent of the simulator's vectorization.

    ``desired`` holds each entity's wanted cell (-1 for a move off the map or into a
    wall). Returns the new cells and, per entity, whether a move it wanted did not happen.
    """
    prop = [c if d < 0 else d for c, d in zip(cur, desired, strict=True)]
    moving = [p != c for p, c in zip(prop, cur, strict=True)]
    while True:
        final = [p if mv else c for p, c, mv in zip(prop, cur, moving, strict=True)]
        back: set[int] = set()
        by_cell: dict[int, list[int]] = {}
        for i, f in enumerate(final):
            by_cell.setdefault(f, []).append(i)
        for members in by_cell.values():
            if len(members) > 1:
                back.update(i for i in members if moving[i])
        where = {c: i for i, c in enumerate(cur)}
        for i, f in enumerate(final):
            j = where.get(f)
            if moving[i] and j is not None and j != i and moving[j] and final[j] == cur[i]:
                back.update((i, j))
        if not back:
            break
        for i in back:
            moving[i] = False
    final = [p if mv else c for p, c, mv in zip(prop, cur, moving, strict=True)]
    blocked = [d != c and not mv for d, c, mv in zip(desired, cur, moving, strict=True)]
    return final, blocked


@st.composite
def worlds(draw: st.DrawFn) -> tuple[Problem, list[np.ndarray]]:
    h = draw(st.integers(2, 6))
    w = draw(st.integers(2, 6))
    blocked = np.array(draw(st.lists(st.booleans(), min_size=h * w, max_size=h * w))).reshape(h, w)
    blocked &= np.array(draw(st.lists(st.booleans(), min_size=h * w, max_size=h * w))).reshape(h, w)
    grid = Grid(blocked)
    free = grid.free_cells()
    if len(free) < 2:
        blocked[:] = False
        grid = Grid(blocked)
        free = grid.free_cells()
    n = draw(st.integers(1, min(6, len(free) - 1)))
    order = draw(st.permutations(range(len(free))))
    starts = free[list(order[:n])]
    goal_idx = draw(st.lists(st.integers(0, len(free) - 1), min_size=n, max_size=n, unique=True))
    goals = free[goal_idx]
    m = draw(st.integers(0, len(free) - len(np.unique(np.concatenate([starts, goals]), axis=0))))
    at_goal = draw(st.sampled_from(["stay", "disappear"]))
    collision = draw(st.sampled_from(["block", "fail"]))
    seed = draw(st.integers(0, 2**16))
    steps = draw(st.integers(1, 12))
    actions = [
        np.array(draw(st.lists(st.integers(0, 4), min_size=n, max_size=n))) for _ in range(steps)
    ]
    problem = Problem(
        grid,
        starts,
        goals,
        20,
        at_goal=at_goal,  # type: ignore[arg-type]
        collision=collision,  # type: ignore[arg-type]
        dynamic_count=min(m, 8),
        seed=seed,
    )
    return problem, actions


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(worlds())
def test_random_worlds_follow_the_rules(world: tuple[Problem, list[np.ndarray]]) -> None:
    problem, actions = world
    sim = Simulator(problem)
    grid = problem.grid
    n = problem.num_agents
    w = grid.width
    table = grid.neighbor_table
    for act in actions:
        if sim.done:
            break
        before_in = sim.in_world
        before_cells = sim.cells
        dyn_before = sim.dynamic.cells if sim.dynamic is not None else np.zeros(0, dtype=np.int64)
        dyn_prop = sim.dynamic.proposed_cells() if sim.dynamic is not None else dyn_before
        collisions_before = sim.collisions

        # Reference joint move over the entities in the world.
        ids = [i for i in range(n) if before_in[i]] + list(range(n, n + len(dyn_before)))
        cur = [int(before_cells[i]) if i < n else int(dyn_before[i - n]) for i in ids]
        desired = []
        for i, c in zip(ids, cur, strict=True):
            if i < n:
                desired.append(c if act[i] == I else int(table[c, act[i]]))
            else:
                desired.append(int(dyn_prop[i - n]))
        final, blocked = reference_resolve(grid, cur, desired)

        sim.step(act)

        got = [int(sim.cells[i]) if i < n else int(sim.dynamic_cells[i - n]) for i in ids]
        assert got == final
        # No two entities share a cell, no swap, at most one cell per step, onto free cells.
        assert len(set(got)) == len(got)
        start_of = {c: k for k, c in enumerate(cur)}
        for k, (a, b) in enumerate(zip(cur, got, strict=True)):
            j = start_of.get(b)
            assert j is None or j == k or got[j] != a, "swap"
            (ra, ca), (rb, cb) = divmod(a, w), divmod(b, w)
            assert abs(ra - rb) + abs(ca - cb) <= 1
            assert not grid.blocked[rb, cb]
        # Collisions: one per agent that wanted to move and did not.
        delta = sim.collisions - collisions_before
        expect = np.zeros(n, dtype=np.int64)
        for i, b in zip(ids, blocked, strict=True):
            if i < n and b:
                expect[i] = 1
        assert delta.tolist() == expect.tolist()
        assert sim.step_conflicts == int(expect.sum())
        # Failed agents are out; nobody off the world counts as reached in fail mode.
        if problem.collision == "fail":
            assert not (sim.failed & sim.in_world).any()
        else:
            assert not sim.failed.any()

        # The entity map holds exactly the entities in the world at their cells.
        obs = sim.observe()
        emap = obs.entity_map().ravel()
        expect_map = np.full(grid.size, EMPTY, dtype=np.int64)
        inw = sim.in_world
        expect_map[sim.cells[inw]] = np.flatnonzero(inw)
        if sim.dynamic is not None:
            expect_map[sim.dynamic_cells] = n + np.arange(sim.dynamic.count)
        assert emap.tolist() == expect_map.tolist()
        # Local windows are crops of the map with walls and the border as BLOCKED.
        r = 2
        wins = sim.observe("local", radius=r).windows()
        codes = np.where(grid.blocked, BLOCKED, expect_map.reshape(grid.shape))
        padded = np.pad(codes, r, constant_values=BLOCKED)
        for i, (pr, pc) in enumerate(sim.positions.tolist()):
            assert wins[i].tolist() == padded[pr : pr + 2 * r + 1, pc : pc + 2 * r + 1].tolist()

    # Arrival bookkeeping agrees with the rules at the end.
    goal_cells = problem.goals[:, 0] * w + problem.goals[:, 1]
    on_goal = sim.cells == goal_cells
    if problem.at_goal == "disappear":
        arrived = sim.arrival_step >= 0
        assert not (arrived & sim.in_world).any()
        assert (on_goal[arrived]).all()
    else:
        assert ((sim.arrival_step >= 0) == (on_goal & ~sim.failed)).all()
    replay = problem.starts + MOVES[sim.executed_actions()].sum(axis=1)
    assert replay.tolist() == sim.positions.tolist()
