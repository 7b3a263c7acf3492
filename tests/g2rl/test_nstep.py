"""N-step returns: what leaves the buffer, when, with which return, horizon and next state."""

from __future__ import annotations

import numpy as np
import pytest

from g2rl.nstep import NStepBuffer

SHAPE = (2, 3, 3, 4)


def _states(values: list[int]) -> np.ndarray:
    return np.stack([np.full(SHAPE, v, dtype=np.uint8) for v in values])


def _push(buf: NStepBuffer, t: int, reward: list[float], terminal: list[bool], done: list[bool]):
    k = len(reward)
    return buf.push(
        _states([10 * t + i for i in range(k)]),
        np.full(k, t % 5),
        np.array(reward, dtype=np.float32),
        _states([10 * (t + 1) + i for i in range(k)]),
        np.array(terminal),
        np.array(done),
    )


def test_one_step_buffer_passes_transitions_through() -> None:
    buf = NStepBuffer(envs=2, n=1, gamma=0.9)
    out = _push(buf, 0, [0.5, -0.1], [False, True], [False, True])
    np.testing.assert_allclose(out.reward, [0.5, -0.1])
    assert out.horizon.tolist() == [1, 1] and out.terminal.tolist() == [False, True]
    assert [int(s[0, 0, 0, 0]) for s in out.next_state] == [10, 11]


def test_a_transition_leaves_after_n_steps_with_the_discounted_return() -> None:
    buf = NStepBuffer(envs=1, n=3, gamma=0.5)
    assert len(_push(buf, 0, [1.0], [False], [False]).action) == 0
    assert len(_push(buf, 1, [2.0], [False], [False]).action) == 0
    out = _push(buf, 2, [4.0], [False], [False])
    assert out.reward.tolist() == [pytest.approx(1.0 + 0.5 * 2.0 + 0.25 * 4.0)]
    assert out.horizon.tolist() == [3] and out.terminal.tolist() == [False]
    assert int(out.state[0, 0, 0, 0, 0]) == 0 and int(out.next_state[0, 0, 0, 0, 0]) == 30
    assert buf.pending(0) == 2
    out = _push(buf, 3, [8.0], [False], [False])
    assert out.reward.tolist() == [pytest.approx(2.0 + 0.5 * 4.0 + 0.25 * 8.0)]


def test_an_episode_end_releases_every_pending_transition_up_to_the_end() -> None:
    buf = NStepBuffer(envs=1, n=5, gamma=0.5)
    _push(buf, 0, [1.0], [False], [False])
    _push(buf, 1, [2.0], [False], [False])
    out = _push(buf, 2, [4.0], [True], [True])  # the goal: no bootstrap for any of them
    np.testing.assert_allclose(out.reward, [1.0 + 1.0 + 1.0, 2.0 + 2.0, 4.0])
    assert out.horizon.tolist() == [3, 2, 1] and out.terminal.all()
    assert [int(s[0, 0, 0, 0]) for s in out.next_state] == [30, 30, 30]
    assert buf.pending(0) == 0


def test_a_time_out_releases_them_bootstrapping_from_the_last_state() -> None:
    buf = NStepBuffer(envs=1, n=4, gamma=1.0)
    _push(buf, 0, [1.0], [False], [False])
    out = _push(buf, 1, [1.0], [False], [True])  # N_m reached: not the goal
    assert out.terminal.tolist() == [False, False] and out.horizon.tolist() == [2, 1]
    np.testing.assert_allclose(out.reward, [2.0, 1.0])


def test_environments_are_independent() -> None:
    buf = NStepBuffer(envs=2, n=2, gamma=1.0)
    _push(buf, 0, [1.0, 10.0], [False, False], [False, True])
    assert (buf.pending(0), buf.pending(1)) == (1, 0)
    out = _push(buf, 1, [2.0, 20.0], [False, False], [False, False])
    assert out.reward.tolist() == [3.0] and int(out.state[0, 0, 0, 0, 0]) == 0


def test_state_round_trip_and_bad_settings() -> None:
    buf = NStepBuffer(envs=1, n=3, gamma=0.9)
    _push(buf, 0, [1.0], [False], [False])
    other = NStepBuffer(envs=1, n=3, gamma=0.9)
    other.load_state_dict(buf.state_dict())
    a = _push(buf, 1, [1.0], [True], [True])
    b = _push(other, 1, [1.0], [True], [True])
    np.testing.assert_array_equal(a.reward, b.reward)
    with pytest.raises(ValueError, match="cannot load"):
        NStepBuffer(envs=1, n=2, gamma=0.9).load_state_dict(buf.state_dict())
    with pytest.raises(ValueError, match="n must"):
        NStepBuffer(envs=1, n=0, gamma=0.9)
