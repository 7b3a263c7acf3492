"""SumTree and prioritized replay (Schaul et al. 2016): sums, sampling, weights, storage."""

from __future__ import annotations

import numpy as np
import pytest

from g2rl.replay import PrioritizedReplay, SumTree

SHAPE = (4, 5, 5, 4)


def _state(k: int, start: int) -> np.ndarray:
    """K distinct states: frame slot j of state i is filled with (start + i + j) % 256."""
    base = (start + np.arange(k))[:, None] + np.arange(4)[None, :]
    return np.broadcast_to(
        (base % 256).astype(np.uint8)[:, :, None, None, None], (k, *SHAPE)
    ).copy()


# -- SumTree ------------------------------------------------------------------------------
@pytest.mark.parametrize("capacity", [1, 2, 5, 8, 13])
def test_sumtree_total_and_every_node_is_the_sum_of_its_children(capacity: int) -> None:
    rng = np.random.default_rng(capacity)
    tree = SumTree(capacity)
    values = rng.random(capacity)
    tree.update(np.arange(capacity), values)
    assert tree.total == pytest.approx(values.sum())
    for _ in range(20):  # random partial updates, some indices repeated
        idx = rng.integers(0, capacity, size=3)
        new = rng.random(3)
        tree.update(idx, new)
        for i, v in zip(idx, new, strict=True):  # in order: a repeated index keeps its last value
            values[i] = v
        np.testing.assert_allclose(tree.leaves, values)
        assert tree.total == pytest.approx(values.sum())
    internal = np.arange(1, tree.size)
    np.testing.assert_array_equal(
        tree.tree[internal], tree.tree[2 * internal] + tree.tree[2 * internal + 1]
    )


def test_sumtree_find_returns_the_leaf_of_the_cumulative_sum() -> None:
    tree = SumTree(5)
    tree.update(np.arange(5), [1.0, 0.0, 2.0, 3.0, 4.0])  # cumsum 1, 1, 3, 6, 10
    values = np.array([0.0, 0.999, 1.0, 2.5, 3.0, 5.99, 6.0, 9.999])
    np.testing.assert_array_equal(tree.find(values), [0, 0, 2, 2, 3, 3, 4, 4])


def test_sumtree_find_never_returns_a_zero_leaf() -> None:
    tree = SumTree(6)  # leaves 6, 7 of the 8-leaf tree are empty padding
    tree.update(np.arange(6), [0.1, 0.2, 0.0, 0.3, 0.0, 0.4])
    v = np.nextafter(tree.total, np.inf) * np.array([0.0, 1.0, 1.0 - 1e-16])
    found = tree.find(v)
    assert np.all(tree.leaves[found] > 0)


def test_sumtree_sampling_frequencies_follow_the_priorities() -> None:
    rng = np.random.default_rng(0)
    p = np.array([1.0, 2.0, 3.0, 4.0, 0.5, 0.0, 5.0])
    tree = SumTree(len(p))
    tree.update(np.arange(len(p)), p)
    n = 200_000
    found = tree.find(rng.random(n) * tree.total)
    freq = np.bincount(found, minlength=len(p)) / n
    expected = p / p.sum()
    # binomial standard deviation <= 0.0012 at n = 200k: 5 sigma
    np.testing.assert_allclose(freq, expected, atol=0.006)
    assert freq[5] == 0.0


def test_sumtree_rejects_bad_input() -> None:
    tree = SumTree(4)
    with pytest.raises(IndexError):
        tree.update(4, 1.0)
    with pytest.raises(ValueError, match=">= 0"):
        tree.update(0, -1.0)
    with pytest.raises(ValueError):
        SumTree(0)


# -- PrioritizedReplay --------------------------------------------------------------------
def test_replay_stores_transitions_with_their_next_states_and_horizons() -> None:
    rb = PrioritizedReplay(16, SHAPE, n_t=4)
    s, s2 = _state(3, 0), _state(3, 100)
    idx = rb.add(
        s, np.array([0, 1, 4]), np.array([0.1, -0.2, 0.3]), s2, [False, True, False], [1, 3, 5]
    )
    assert list(idx) == [0, 1, 2] and len(rb) == 3
    b = rb.sample(64, beta=0.4, rng=np.random.default_rng(1))
    for j, i in enumerate(b.idx):
        np.testing.assert_array_equal(b.state[j], s[i])
        np.testing.assert_array_equal(b.next_state[j], s2[i])
        assert b.action[j] == [0, 1, 4][i]
        assert b.reward[j] == pytest.approx([0.1, -0.2, 0.3][i])
        assert b.terminal[j] == (i == 1)
        assert b.horizon[j] == [1, 3, 5][i]
    assert b.state.dtype == np.uint8 and b.next_state.dtype == np.uint8
    assert b.weight.shape == (64,) and b.weight.dtype == np.float32


def test_horizon_defaults_to_one_and_must_be_positive() -> None:
    rb = PrioritizedReplay(4, SHAPE, n_t=4)
    rb.add(_state(2, 0), [0, 0], [0.0, 0.0], _state(2, 1), [False, False])
    assert rb.horizons[:2].tolist() == [1, 1]
    with pytest.raises(ValueError, match="horizons"):
        rb.add(_state(1, 0), [0], [0.0], _state(1, 1), [False], [0])


def test_replay_is_a_ring_buffer() -> None:
    rb = PrioritizedReplay(5, SHAPE, n_t=4)
    for t in range(3):
        rb.add(_state(2, 10 * t), np.zeros(2), np.full(2, t), _state(2, 1), np.zeros(2))
    assert len(rb) == 5 and rb.pos == 1
    np.testing.assert_array_equal(rb.rewards, [2, 0, 1, 1, 2])  # slot 0 overwritten at t = 2


def test_new_transitions_get_the_largest_priority() -> None:
    rb = PrioritizedReplay(8, SHAPE, n_t=4, alpha=1.0, eps=0.0 + 1e-6)
    rb.add(_state(2, 0), np.zeros(2), np.zeros(2), _state(2, 1), np.zeros(2))
    rb.update_priorities(np.array([0, 1]), np.array([3.0, 0.5]))
    rb.add(_state(1, 0), np.zeros(1), np.zeros(1), _state(1, 1), np.zeros(1))
    assert rb.tree.leaves[2] == pytest.approx(3.0 + 1e-6)


def test_priorities_are_abs_td_plus_eps_to_the_alpha() -> None:
    rb = PrioritizedReplay(4, SHAPE, n_t=4, alpha=0.6, eps=0.01)
    rb.add(_state(4, 0), np.zeros(4), np.zeros(4), _state(4, 1), np.zeros(4))
    td = np.array([-2.0, 0.0, 0.5, 1.0])
    rb.update_priorities(np.arange(4), td)
    np.testing.assert_allclose(rb.tree.leaves, (np.abs(td) + 0.01) ** 0.6)
    assert rb.tree.total == pytest.approx(((np.abs(td) + 0.01) ** 0.6).sum())


def test_sampling_frequencies_are_proportional_to_priority() -> None:
    rb = PrioritizedReplay(6, SHAPE, n_t=4, alpha=1.0, eps=1e-9)
    rb.add(_state(6, 0), np.zeros(6), np.zeros(6), _state(6, 1), np.zeros(6))
    td = np.array([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    rb.update_priorities(np.arange(6), td)
    rng = np.random.default_rng(7)
    counts = np.zeros(6)
    draws = 0
    for _ in range(2000):
        b = rb.sample(32, beta=0.5, rng=rng)
        counts += np.bincount(b.idx, minlength=6)
        draws += 32
    np.testing.assert_allclose(counts / draws, td / td.sum(), atol=0.005)  # > 5 sigma


def test_importance_weights_per_sample() -> None:
    rb = PrioritizedReplay(4, SHAPE, n_t=4, alpha=1.0, eps=1e-9)
    rb.add(_state(4, 0), np.zeros(4), np.zeros(4), _state(4, 1), np.zeros(4))
    p = np.array([1.0, 2.0, 4.0, 8.0])
    rb.update_priorities(np.arange(4), p)
    beta = 0.7
    b = rb.sample(256, beta=beta, rng=np.random.default_rng(3))
    prob = p / p.sum()
    w = (4 * prob) ** -beta
    expected = w[b.idx] / w.max()  # normalised by the largest weight in the buffer
    np.testing.assert_allclose(b.weight, expected, rtol=1e-5)
    assert len(set(np.round(b.weight, 6))) == 4  # one weight per priority, not a scalar
    assert b.weight.max() <= 1.0
    uniform = rb.sample(64, beta=0.0, rng=np.random.default_rng(4))
    np.testing.assert_allclose(uniform.weight, 1.0)  # beta = 0: no correction


def test_stratified_sampling_covers_every_segment() -> None:
    rb = PrioritizedReplay(8, SHAPE, n_t=4)
    rb.add(_state(8, 0), np.zeros(8), np.zeros(8), _state(8, 1), np.zeros(8))
    # equal priorities, batch = buffer: one draw per segment hits every slot once
    b = rb.sample(8, beta=0.4, rng=np.random.default_rng(0))
    assert sorted(b.idx.tolist()) == list(range(8))


def test_save_and_load_round_trip(tmp_path) -> None:
    rb = PrioritizedReplay(10, SHAPE, n_t=3)
    rb.add(
        _state(7, 5),
        np.arange(7) % 5,
        np.linspace(-1, 1, 7),
        _state(7, 9),
        np.arange(7) % 2,
        np.arange(7) % 3 + 1,
    )
    rb.update_priorities(np.arange(7), np.linspace(0, 3, 7))
    rb.save(tmp_path / "replay.npz")
    other = PrioritizedReplay(10, SHAPE, n_t=3)
    other.load(tmp_path / "replay.npz")
    assert (len(other), other.pos, other.max_priority) == (len(rb), rb.pos, rb.max_priority)
    np.testing.assert_array_equal(other.tree.tree, rb.tree.tree)
    a = rb.sample(16, 0.5, np.random.default_rng(2))
    c = other.sample(16, 0.5, np.random.default_rng(2))
    for x, y in zip(a, c, strict=True):
        np.testing.assert_array_equal(x, y)
    with pytest.raises(ValueError, match="cannot load"):
        PrioritizedReplay(11, SHAPE, n_t=3).load(tmp_path / "replay.npz")


def test_replay_rejects_bad_shapes() -> None:
    rb = PrioritizedReplay(4, SHAPE, n_t=4)
    with pytest.raises(ValueError, match="expected states"):
        rb.add(
            np.zeros((1, 4, 7, 7, 4), np.uint8),
            [0],
            [0.0],
            np.zeros((1, 4, 7, 7, 4), np.uint8),
            [0],
        )
    with pytest.raises(ValueError, match="empty"):
        rb.sample(2, 0.4, np.random.default_rng(0))
