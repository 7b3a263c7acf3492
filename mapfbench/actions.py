"""The five actions of a robot on the grid: their one order, their moves and their letters."""

from __future__ import annotations

from enum import IntEnum

import numpy as np

__all__ = [
    "ACTIONS",
    "ACTION_LETTERS",
    "ACTION_NAMES",
    "IDLE",
    "MOVES",
    "Action",
    "action_of_move",
    "actions_of_moves",
    "path_actions",
]


class Action(IntEnum):
    """An agent's action in the paper's order (section "Problem Description").

    The order is part of every file and network of the project: action ids index
    :data:`MOVES`, the Q-values of a G2RL network and the MAPF Tracker's letters of
    :data:`ACTION_LETTERS`.

    Examples
    --------
    >>> Action.LEFT.move, Action.LEFT.letter
    ((0, -1), 'l')
    >>> Action(4).name
    'IDLE'
    """

    UP = 0
    DOWN = 1
    LEFT = 2
    RIGHT = 3
    IDLE = 4

    @property
    def move(self) -> tuple[int, int]:
        """The displacement ``(drow, dcol)``."""
        dr, dc = MOVES[self.value]
        return int(dr), int(dc)

    @property
    def letter(self) -> str:
        """The MAPF Tracker's letter (``u d l r w``)."""
        return ACTION_LETTERS[self.value]


MOVES = np.array([[-1, 0], [1, 0], [0, -1], [0, 1], [0, 0]], dtype=np.int64)
"""Displacement ``(drow, dcol)`` of each action, indexed by action id."""

ACTION_NAMES = tuple(a.name.lower() for a in Action)
"""``("up", "down", "left", "right", "idle")``."""

ACTION_LETTERS = "udlrw"
"""The MAPF Tracker's letter of each action, indexed by action id (``w`` waits)."""

ACTIONS = tuple(int(a) for a in Action)
"""The action ids ``0..4``."""

IDLE: int = int(Action.IDLE)
"""The id of Idle, as a plain ``int`` for numpy."""

# Action of a displacement, indexed by (drow + 1, dcol + 1); diagonals are no action (-1).
_ACTION_OF_MOVE = np.full((3, 3), -1, dtype=np.int64)
_ACTION_OF_MOVE[MOVES[:, 0] + 1, MOVES[:, 1] + 1] = np.arange(len(MOVES))


def action_of_move(drow: int, dcol: int) -> int | None:
    """The action that displaces an agent by ``(drow, dcol)``, or ``None`` for no single move.

    Examples
    --------
    >>> action_of_move(1, 0), action_of_move(0, 0), action_of_move(1, 1)
    (1, 4, None)
    """
    if not (-1 <= drow <= 1 and -1 <= dcol <= 1):
        return None
    a = int(_ACTION_OF_MOVE[drow + 1, dcol + 1])
    return None if a < 0 else a


def actions_of_moves(moves: np.ndarray, other: int = IDLE) -> np.ndarray:
    """Action ids of an array of displacements ``(..., 2)``; ``other`` where none fits.

    Examples
    --------
    >>> actions_of_moves(np.array([[0, 1], [-1, 0], [2, 0], [0, 0]])).tolist()
    [3, 0, 4, 4]
    """
    moves = np.asarray(moves, dtype=np.int64)
    if moves.shape[-1:] != (2,):
        raise ValueError(f"expected displacements of shape (..., 2), got {moves.shape}")
    unit = (np.abs(moves) <= 1).all(axis=-1)
    safe = np.where(unit[..., None], moves, 0) + 1
    codes = _ACTION_OF_MOVE[safe[..., 0], safe[..., 1]]
    return np.where(unit & (codes >= 0), codes, other)


def path_actions(path: np.ndarray, t: int) -> int:
    """The action that takes a path from its cell at ``t`` to its cell at ``t + 1``.

    Idle past the path's end and for any step that is not a single move.

    Examples
    --------
    >>> path_actions(np.array([[0, 0], [0, 1]]), 0), path_actions(np.array([[0, 0]]), 0)
    (3, 4)
    """
    if t + 1 >= len(path):
        return IDLE
    d = path[t + 1] - path[t]
    a = action_of_move(int(d[0]), int(d[1]))
    return IDLE if a is None else a
