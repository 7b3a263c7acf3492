"""Tests pinning the rewards: the paper's figure example, collisions, the naive reward."""

from __future__ import annotations

import numpy as np
import pytest

from g2rl.config import G2RLConfig
from g2rl.observation import encode_frames, local_windows
from g2rl.reward import GuidanceProgress, g2rl_reward, goal_reward, naive_reward, step_reward
from mapfbench.dynamic import DynamicObstacles
from mapfbench.grid import Grid
from mapfbench.problem import Problem
from mapfbench.sim import Simulator

U, D, L, R, I = 0, 1, 2, 3, 4  # noqa: E741
CFG = G2RLConfig()
R1, R2, R3 = CFG.r1, CFG.r2, CFG.r3

# The paper's reward figure: the guidance runs left along row 1, turns down at column 3
# and goes on left along row 2; a dynamic obstacle stands in front of the robot.
FIGURE_PATH = np.array(
    [[1, 9], [1, 8], [1, 7], [1, 6], [1, 5], [1, 4], [1, 3], [2, 3], [2, 2], [2, 1], [2, 0]]
)


def grid_of(*rows: str) -> Grid:
    return Grid(np.array([[ch == "@" for ch in row] for row in rows], dtype=bool))


def world(
    grid: Grid, start: tuple[int, int], obstacles: list[list[tuple[int, int]]] | None = None
) -> Simulator:
    dyn = DynamicObstacles(grid, obstacles) if obstacles else None
    goal = tuple(int(x) for x in np.argwhere(~grid.blocked)[-1])
    problem = Problem(grid, np.array([start]), np.array([goal]), max_steps=100, at_goal="stay")
    return Simulator(problem, dynamic=dyn)


def run(
    sim: Simulator, progress: GuidanceProgress, actions: list[int], config: G2RLConfig = CFG
) -> tuple[list[float], list[int], list[np.ndarray]]:
    """Rewards, N_e and frames of each step, as the training environment computes them."""
    rewards, removed, frames = [], [], []
    for a in actions:
        sim.step(np.array([a]))
        pos = sim.positions
        ne = progress.advance(pos)
        r = step_reward(config, progress, pos, ne, np.array([sim.step_conflicts > 0]))
        win = local_windows(sim.problem.grid.blocked, sim.entity_map, pos, progress.radius)
        frames.append(encode_frames(win, np.array([0]), progress.window(pos))[0])
        rewards.append(float(r[0]))
        removed.append(int(ne[0]))
    return rewards, removed, frames


def test_reward_of_the_papers_figure_example() -> None:
    grid = Grid(np.zeros((4, 12), dtype=bool))
    sim = world(grid, (1, 9), obstacles=[[(1, 8)]])  # an obstacle in front that stays
    progress = GuidanceProgress(1, grid.shape, 7)
    progress.reset([0], [FIGURE_PATH])
    # t=0: down to avoid the obstacle; t=1..6: left beside the path; at t=7 it is on g_7.
    rewards, removed, frames = run(sim, progress, [D, L, L, L, L, L, L])
    assert tuple(sim.positions[0]) == (2, 3)
    assert rewards[:6] == pytest.approx([R1] * 6)
    assert rewards[6] == pytest.approx(R1 + 7 * R3)
    assert removed == [0, 0, 0, 0, 0, 0, 7]
    # the skipped cells g_1..g_7 are gone: free (white) cells with guidance 0 from now on
    guide = frames[-1][..., 3]
    r0, c0 = 2 - 7, 3 - 7  # map cell (r, c) is window pixel (r - r0, c - c0)
    for r, c in FIGURE_PATH[:8].tolist():
        assert guide[r - r0, c - c0] == 0
    for r, c in FIGURE_PATH[8:].tolist():
        assert guide[r - r0, c - c0] == 255
    assert progress.remaining_cells(0).tolist() == FIGURE_PATH[8:].tolist()
    # each cell is paid once: stepping back onto a removed cell is a plain step off the path
    rewards, removed, _ = run(sim, progress, [U, D])
    assert rewards == pytest.approx([R1, R1]) and removed == [0, 0]


def test_following_the_guidance_pays_r3_per_cell_and_every_route_pays_the_same() -> None:
    grid = Grid(np.zeros((4, 12), dtype=bool))
    progress = GuidanceProgress(1, grid.shape, 7)
    progress.reset([0], [FIGURE_PATH])
    follow = [L, L, L, L, L, L, D]
    rewards, removed, _ = run(world(grid, (1, 9)), progress, follow)
    assert rewards == pytest.approx([R1 + R3] * 7) and removed == [1] * 7
    progress.reset([0], [FIGURE_PATH])
    detour, _, _ = run(world(grid, (1, 9)), progress, [D, L, L, L, L, L, L])
    # same guidance reward for reaching g_7, whichever way
    assert sum(rewards) - 7 * R1 == pytest.approx(sum(detour) - 7 * R1)


def test_collisions_cost_r1_plus_r2_and_collect_nothing() -> None:
    grid = grid_of(
        "....",
        ".@..",
        "....",
    )
    progress = GuidanceProgress(1, grid.shape, 2)
    progress.reset([0], [np.array([[0, 0], [0, 1], [0, 2], [0, 3]])])
    # an obstacle shuttles between (2, 1) and (2, 2)
    sim = world(grid, (0, 0), obstacles=[[(2, 2), (2, 1)]])
    rewards, removed, _ = run(sim, progress, [U, L, I])  # off the map (twice), then idle
    assert rewards == pytest.approx([R1 + R2, R1 + R2, R1]) and removed == [0, 0, 0]
    assert sim.collisions.tolist() == [2]
    rewards, removed, _ = run(sim, progress, [D, R])  # down (free), then into the static obstacle
    assert rewards == pytest.approx([R1, R1 + R2]) and removed == [0, 0]
    assert sim.collisions.tolist() == [3]


def test_a_move_into_a_dynamic_obstacle_is_a_collision_and_the_cell_is_not_collected() -> None:
    grid = Grid(np.zeros((3, 5), dtype=bool))
    progress = GuidanceProgress(1, grid.shape, 2)
    progress.reset([0], [np.array([[1, 0], [1, 1], [1, 2], [1, 3], [1, 4]])])
    sim = world(grid, (1, 0), obstacles=[[(1, 1)]])  # stands on g_1 for ever
    rewards, removed, _ = run(sim, progress, [R])
    assert rewards == pytest.approx([R1 + R2]) and removed == [0]
    assert progress.remaining_cells(0).tolist()[0] == [1, 1]
    # around it, rejoining at g_2: N_e = 2 (g_1 is skipped and removed)
    rewards, removed, _ = run(sim, progress, [D, R, R, U])
    assert removed == [0, 0, 0, 2]
    assert rewards == pytest.approx([R1, R1, R1, R1 + 2 * R3])


def test_a_rollback_by_a_moving_obstacle_is_a_collision() -> None:
    grid = Grid(np.zeros((1, 4), dtype=bool))
    progress = GuidanceProgress(1, grid.shape, 1)
    progress.reset([0], [np.array([[0, 0], [0, 1], [0, 2], [0, 3]])])
    sim = world(grid, (0, 0), obstacles=[[(0, 2), (0, 1)]])  # both enter (0, 1): vertex conflict
    rewards, removed, _ = run(sim, progress, [R])
    assert tuple(sim.positions[0]) == (0, 0)
    assert rewards == pytest.approx([R1 + R2]) and removed == [0]


def test_g2rl_reward_is_vectorized() -> None:
    r = g2rl_reward(np.array([0, 3, 0, 1]), np.array([False, False, True, False]), CFG)
    assert r.dtype == np.float32
    assert r.tolist() == pytest.approx([R1, R1 + 3 * R3, R1 + R2, R1 + R3])


# -- naive reward ---------------------------------------------------------------------------
def test_naive_reward_distance_term_uses_the_nearest_remaining_guidance_cell() -> None:
    grid = Grid(np.zeros((8, 8), dtype=bool))
    progress = GuidanceProgress(1, grid.shape, 7)
    path = np.array([[0, 0], [0, 1], [0, 2], [0, 3], [0, 4], [0, 5]])
    progress.reset([0], [path])
    cfg = CFG.replace(reward="naive")
    # from (3, 0): nearest remaining is (0, 1) at Manhattan 4 ((0, 0) is collected)
    pos = np.array([[3, 0]])
    assert progress.distance(pos).tolist() == [4.0]
    r = step_reward(cfg, progress, pos, np.array([0]), np.array([False]))
    assert r.tolist() == pytest.approx([cfg.r1 + 4 * cfg.r4])
    assert progress.distance(np.array([[4, 4]]), metric="euclidean").tolist() == [4.0]
    assert progress.distance(np.array([[4, 7]]), metric="euclidean") == pytest.approx([20**0.5])
    assert progress.distance(np.array([[4, 7]])).tolist() == [6.0]
    # collecting (0, 1) and (0, 2) moves the nearest cell on
    assert progress.advance(np.array([[0, 2]])).tolist() == [2]
    assert progress.distance(pos).tolist() == [6.0]
    on = step_reward(
        cfg, progress, np.array([[0, 3]]), progress.advance(np.array([[0, 3]])), np.array([False])
    )
    assert on.tolist() == pytest.approx([cfg.naive_on_path])
    with pytest.raises(ValueError, match="metric"):
        progress.distance(pos, metric="chebyshev")


def test_naive_reward_collision_term_is_a_setting() -> None:
    cfg = CFG.replace(reward="naive")
    plain = naive_reward(np.array([0, 0]), np.array([2.0, 2.0]), np.array([True, False]), cfg)
    assert plain.tolist() == pytest.approx([cfg.r1 + 2 * cfg.r4] * 2)
    cfg = cfg.replace(naive_collision=True)
    hit = naive_reward(np.array([0, 0]), np.array([2.0, 2.0]), np.array([True, False]), cfg)
    assert hit.tolist() == pytest.approx([cfg.r1 + 2 * cfg.r4 + cfg.r2, cfg.r1 + 2 * cfg.r4])


# -- bookkeeping ----------------------------------------------------------------------------
def test_guidance_rows_are_independent_and_reset_clears_the_old_path() -> None:
    progress = GuidanceProgress(2, (5, 5), 1)
    progress.reset([0, 1], [np.array([[0, 0], [0, 1], [0, 2]]), np.array([[4, 4], [4, 3]])])
    assert progress.length.tolist() == [2, 1] and progress.remaining.tolist() == [2, 1]
    assert progress.advance(np.array([[0, 2], [4, 4]])).tolist() == [2, 0]
    assert progress.remaining.tolist() == [0, 1]
    assert not progress.in_view(np.array([[0, 2]]), [0]).any()
    progress.reset([0], [np.array([[2, 2], [2, 3]])])
    win = progress.window(np.array([[1, 2]]), [0])[0]
    assert win.sum() == 1 and win[2, 2]  # only (2, 3); the old path left no trace
    assert progress.advance(np.array([[0, 1]]), [0]).tolist() == [0]


def test_guidance_window_at_the_border() -> None:
    progress = GuidanceProgress(1, (3, 3), 2)
    progress.reset([0], [np.array([[0, 0], [0, 1], [1, 1], [2, 1], [2, 2]])])
    win = progress.window(np.array([[0, 0]]))[0]
    expected = np.zeros((5, 5), dtype=bool)
    expected[2, 3] = expected[3, 3] = expected[4, 3] = expected[4, 4] = True
    assert np.array_equal(win, expected)


@pytest.mark.parametrize(
    ("path", "message"),
    [
        (np.zeros((0, 2)), "empty"),
        (np.array([[0, 0], [0, 2]]), "4-neighbours"),
        (np.array([[0, 0], [0, 1], [0, 0]]), "twice"),
        (np.array([[0, 0], [-1, 0]]), "leaves"),
    ],
)
def test_guidance_paths_are_validated(path: np.ndarray, message: str) -> None:
    progress = GuidanceProgress(1, (3, 3), 1)
    with pytest.raises(ValueError, match=message):
        progress.reset([0], [path])


def test_goal_reward_is_the_reward_of_collecting_the_remaining_guidance() -> None:
    config = G2RLConfig()
    np.testing.assert_allclose(goal_reward(config, np.array([1, 7])), [-0.01 + 0.1, -0.01 + 0.7])
    naive = G2RLConfig(reward="naive")
    np.testing.assert_allclose(goal_reward(naive, np.array([1, 7])), [0.01, 0.01])
