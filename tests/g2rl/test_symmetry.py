"""The grid symmetries turn states and actions together."""

from __future__ import annotations

import numpy as np
import pytest

from g2rl.replay import ReplayBatch
from g2rl.symmetry import N_SYMMETRIES, augment_batch, transform_actions, transform_states
from mapfbench.grid import IDLE, MOVES

FOV, CENTRE = 9, 4


def _marked(action: int, steps: int = 2) -> np.ndarray:
    """A (1, 2, fov, fov, 4) state whose guidance channel marks the cell ``steps`` moves away."""
    s = np.zeros((1, 2, FOV, FOV, 4), dtype=np.uint8)
    dr, dc = MOVES[action]
    s[0, :, CENTRE + steps * dr, CENTRE + steps * dc, 3] = 255
    return s


@pytest.mark.parametrize("code", range(N_SYMMETRIES))
@pytest.mark.parametrize("action", range(IDLE))
def test_the_turned_action_points_at_the_turned_cell(code: int, action: int) -> None:
    turned = transform_states(_marked(action), code)
    (row, col), *rest = np.argwhere(turned[0, 1, :, :, 3])
    assert not rest
    moved = transform_actions(np.array([action]), code)[0]
    assert (row - CENTRE, col - CENTRE) == tuple(2 * MOVES[moved])


def test_the_eight_symmetries_are_distinct_permutations_and_keep_idle() -> None:
    rng = np.random.default_rng(0)
    state = rng.integers(0, 256, size=(1, 2, FOV, FOV, 4), dtype=np.uint8)
    views = {transform_states(state, c).tobytes() for c in range(N_SYMMETRIES)}
    assert len(views) == N_SYMMETRIES
    np.testing.assert_array_equal(transform_states(state, 0), state)
    for code in range(N_SYMMETRIES):
        table = transform_actions(np.arange(5), code)
        assert sorted(table.tolist()) == [0, 1, 2, 3, 4]
        assert table[IDLE] == IDLE
        # the robot's own cell, the centre, stays where it is
        centre = np.zeros_like(state)
        centre[0, :, CENTRE, CENTRE] = 7
        np.testing.assert_array_equal(transform_states(centre, code), centre)


def test_bad_codes_and_shapes_are_refused() -> None:
    with pytest.raises(ValueError, match=r"0\.\.7"):
        transform_states(_marked(0), 8)
    with pytest.raises(ValueError, match=r"0\.\.7"):
        transform_actions(np.array([0]), -1)
    with pytest.raises(ValueError, match=r"\(B, T, fov, fov, C\)"):
        transform_states(np.zeros((2, FOV, FOV, 4), dtype=np.uint8), 1)


def test_augment_batch_turns_both_states_and_the_action_of_each_transition() -> None:
    actions = np.array([0, 1, 2, 3, 0, 1, 2, 3, 4, 0, 1, 2], dtype=np.int64)
    b = len(actions)
    state = np.concatenate([_marked(int(a) if a < IDLE else 0, 1) for a in actions])
    next_state = np.concatenate([_marked(int(a) if a < IDLE else 0, 3) for a in actions])
    batch = ReplayBatch(
        idx=np.arange(b, dtype=np.int64) + 100,
        state=state,
        action=actions,
        reward=np.linspace(-0.1, 0.1, b).astype(np.float32),
        next_state=next_state,
        terminal=np.arange(b) % 2 == 0,
        horizon=np.ones(b, dtype=np.int64),
        weight=np.full(b, 0.5, dtype=np.float32),
    )
    out = augment_batch(batch, np.random.default_rng(3))
    for name in ("idx", "reward", "terminal", "horizon", "weight"):
        np.testing.assert_array_equal(getattr(out, name), getattr(batch, name))
    assert out.state.shape == state.shape and out.state.dtype == state.dtype
    turned = 0
    for i, a in enumerate(actions.tolist()):
        if a == IDLE:
            assert out.action[i] == IDLE
            continue
        for view, steps in ((out.state, 1), (out.next_state, 3)):
            (row, col), *_ = np.argwhere(view[i, 0, :, :, 3])
            assert (row - CENTRE, col - CENTRE) == tuple(steps * MOVES[out.action[i]])
        turned += int(out.action[i] != a)
    assert turned > 0  # not all drawn as the identity
    np.testing.assert_array_equal(batch.state, state)  # the sampled batch is left as it was


def test_without_transposes_only_the_four_reflections_are_drawn() -> None:
    # a vertical move stays vertical under reflections: the marked cell keeps its column
    actions = np.zeros(64, dtype=np.int64)  # all Up
    state = np.concatenate([_marked(0, 2)] * 64)
    batch = ReplayBatch(
        idx=np.arange(64, dtype=np.int64),
        state=state,
        action=actions,
        reward=np.zeros(64, dtype=np.float32),
        next_state=state.copy(),
        terminal=np.zeros(64, dtype=bool),
        horizon=np.ones(64, dtype=np.int64),
        weight=np.ones(64, dtype=np.float32),
    )
    out = augment_batch(batch, np.random.default_rng(0), transpose=False)
    assert set(out.action.tolist()) == {0, 1}  # Up or Down, never Left or Right
    assert (out.state[:, 0, :, CENTRE, 3] > 0).any(axis=1).all()
    turned = augment_batch(batch, np.random.default_rng(0))
    assert {2, 3} & set(turned.action.tolist())  # with transposes, some turn sideways
