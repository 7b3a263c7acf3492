"""The eight symmetries of the square grid, turning states and actions together."""

from __future__ import annotations

import numpy as np

from g2rl.replay import ReplayBatch
from mapfbench.actions import MOVES, actions_of_moves

__all__ = ["N_SYMMETRIES", "augment_batch", "transform_actions", "transform_states"]

N_SYMMETRIES = 8
"""Codes 0..7: bit 0 transposes (rows <-> columns), bit 1 reverses the rows, bit 2 the
columns, applied in that order. Code 0 is the identity."""


def _check_code(code: int) -> None:
    if not 0 <= code < N_SYMMETRIES:
        raise ValueError(f"symmetry code must be in 0..{N_SYMMETRIES - 1}, got {code}")


def transform_states(states: np.ndarray, code: int) -> np.ndarray:
    """Apply symmetry ``code`` to the views of states shaped ``(B, T, fov, fov, C)``.

    Every frame of every state turns alike, about its centre cell (the robot's), so the
    frame history stays a history of the same motion seen turned. Returns a new array.
    """
    _check_code(code)
    s = np.asarray(states)
    if s.ndim != 5 or s.shape[2] != s.shape[3]:
        raise ValueError(f"states must have shape (B, T, fov, fov, C), got {s.shape}")
    if code & 1:
        s = s.swapaxes(2, 3)
    if code & 2:
        s = s[:, :, ::-1]
    if code & 4:
        s = s[:, :, :, ::-1]
    return np.ascontiguousarray(s)


def _action_table(code: int) -> np.ndarray:
    moves = MOVES.copy()  # (dr, dc) of Up, Down, Left, Right, Idle
    if code & 1:
        moves = moves[:, ::-1]
    if code & 2:
        moves[:, 0] = -moves[:, 0]
    if code & 4:
        moves[:, 1] = -moves[:, 1]
    # action a becomes the action whose move is a's move turned
    return actions_of_moves(moves)


_ACTION_TABLES = np.stack([_action_table(c) for c in range(N_SYMMETRIES)])


def transform_actions(actions: np.ndarray, code: int) -> np.ndarray:
    """The actions (0 Up, 1 Down, 2 Left, 3 Right, 4 Idle) that symmetry ``code`` maps them to."""
    _check_code(code)
    return _ACTION_TABLES[code][np.asarray(actions, dtype=np.int64)]


def augment_batch(
    batch: ReplayBatch, rng: np.random.Generator, transpose: bool = True
) -> ReplayBatch:
    """The batch with each transition turned by its own uniformly drawn symmetry.

    With ``transpose`` False only the four reflections (codes 0, 2, 4, 6: none swaps rows
    and columns) are drawn, so a map whose obstacles lie one way (the warehouse's shelves)
    keeps that orientation.

    S, S' and the action turn together; rewards, terminal flags, horizons, weights and the
    replay slots stay, so the new TD errors still update the slots' priorities. The world is
    the same under these symmetries (moves, collisions and equation (1) do not prefer a
    direction), so a turned transition is as likely a transition as the stored one.
    """
    if transpose:
        codes = rng.integers(0, N_SYMMETRIES, size=len(batch.action))
    else:
        codes = 2 * rng.integers(0, N_SYMMETRIES // 2, size=len(batch.action))
    state = np.empty_like(batch.state)
    next_state = np.empty_like(batch.next_state)
    action = np.empty_like(batch.action)
    for code in np.unique(codes).tolist():
        rows = np.flatnonzero(codes == code)
        state[rows] = transform_states(batch.state[rows], code)
        next_state[rows] = transform_states(batch.next_state[rows], code)
        action[rows] = transform_actions(batch.action[rows], code)
    return batch._replace(state=state, action=action, next_state=next_state)
