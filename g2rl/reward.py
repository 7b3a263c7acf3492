"""G2RL rewards: remaining guidance of each robot, equation (1) and the naive reward."""

from __future__ import annotations

from collections.abc import Sequence
from typing import TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from g2rl.config import G2RLConfig

__all__ = [
    "DISTANCE_METRICS",
    "GuidanceProgress",
    "g2rl_reward",
    "goal_reward",
    "naive_reward",
    "step_reward",
]

DISTANCE_METRICS = ("manhattan", "euclidean")
"""Distances D_r of the naive reward (``config.naive_distance``)."""

_NONE = -1  # index-map value of cells that are not on a robot's guidance


class GuidanceProgress:
    """The remaining global guidance of k robots (section "Global Guidance and Reward Function").

    Each robot's guidance is a path ``g_0 (start), g_1, ..., g_L (goal)``. The robot
    stands on ``g_0`` when the guidance is set, so ``g_0`` counts as collected. When the
    robot reaches a remaining cell ``g_i`` (``i > p``, ``p`` the index of the last
    collected cell), the cells ``g_{p+1} .. g_i`` are removed: those between where it
    left the path (just after ``g_p``) and where it rejoins it, ``g_i`` included. Their
    number ``N_e = i - p`` is what equation (1) pays (``r1 + N_e x r3``); removed cells are
    never paid again and read as free in later frames. Following the path pays ``N_e = 1``
    per step; leaving at ``g_0`` and rejoining at ``g_7`` pays ``N_e = 7`` (the paper's
    figure), so every way of reaching ``g_i`` from the start collects ``i x r3``.

    The rows may be k robots of one world (the multi-robot solver) or k separate
    training worlds: all that is shared is the map shape.

    Parameters
    ----------
    k : int
        Robots.
    shape : (H, W)
        Map shape.
    radius : int
        Half-size of the field of view (for :meth:`window` and :meth:`in_view`).

    Notes
    -----
    Each robot has an index map over the map padded by ``radius`` (the index of each
    guidance cell on its path, -1 elsewhere). The remaining guidance is the cells with an
    index above ``p``, so collecting cells only moves ``p``; a window of the remaining
    guidance is one gather for all robots at once.
    """

    __slots__ = (
        "_cap",
        "_cells",
        "_cols",
        "_index",
        "_length",
        "_offsets",
        "_progress",
        "_rows",
        "height",
        "k",
        "radius",
        "width",
    )

    def __init__(self, k: int, shape: tuple[int, int], radius: int) -> None:
        if k < 1:
            raise ValueError(f"guidance progress needs at least one robot, got k={k}")
        h, w = int(shape[0]), int(shape[1])
        if h < 1 or w < 1:
            raise ValueError(f"map shape must be positive, got {shape}")
        if radius < 0:
            raise ValueError(f"radius must be non-negative, got {radius}")
        self.k = int(k)
        self.height, self.width = h, w
        self.radius = int(radius)
        hp, wp = h + 2 * self.radius, w + 2 * self.radius
        self._index = np.full((self.k, hp * wp), _NONE, dtype=np.int32)
        self._cap = 0
        self._cells = np.zeros((self.k, 0), dtype=np.int64)  # padded flat ids of g_0..g_L
        self._rows = np.zeros((self.k, 0), dtype=np.int64)
        self._cols = np.zeros((self.k, 0), dtype=np.int64)
        self._length = np.full(self.k, -1, dtype=np.int64)  # L; -1: no guidance set
        self._progress = np.zeros(self.k, dtype=np.int64)  # p
        f = 2 * self.radius + 1
        self._offsets = (np.arange(f)[:, None] * wp + np.arange(f)[None, :]).astype(np.int64)

    # -- setting guidance ---------------------------------------------------------------
    def _grow(self, need: int) -> None:
        cap = max(need, 2 * self._cap, 16)
        for name in ("_cells", "_rows", "_cols"):
            old = getattr(self, name)
            new = np.zeros((self.k, cap), dtype=np.int64)
            new[:, : old.shape[1]] = old
            setattr(self, name, new)
        self._cap = cap

    def reset(self, robots: Sequence[int] | np.ndarray, paths: Sequence[np.ndarray]) -> None:
        """Give ``robots`` new guidance; each stands on its path's first cell.

        Parameters
        ----------
        robots : sequence of int
            Rows to reset.
        paths : sequence of numpy.ndarray, each of shape (L + 1, 2)
            Guidance of each robot, start first (:func:`g2rl.guidance.global_guidance`).

        Raises
        ------
        ValueError
            If a path is empty, leaves the map, jumps (consecutive cells not
            4-neighbours) or visits a cell twice.
        """
        idx = np.asarray(robots, dtype=np.int64).reshape(-1)
        if len(idx) != len(paths):
            raise ValueError(f"{len(idx)} robots but {len(paths)} paths")
        r, wp = self.radius, self.width + 2 * self.radius
        for j, path in zip(idx.tolist(), paths, strict=True):
            if not 0 <= j < self.k:
                raise ValueError(f"robot {j} is not one of 0..{self.k - 1}")
            arr = np.asarray(path, dtype=np.int64).reshape(-1, 2)
            n = len(arr)
            if n == 0:
                raise ValueError(f"robot {j}: empty guidance path")
            rows, cols = arr[:, 0], arr[:, 1]
            if (
                (rows < 0).any()
                or (rows >= self.height).any()
                or (cols < 0).any()
                or (cols >= self.width).any()
            ):
                raise ValueError(f"robot {j}: guidance leaves the {self.height}x{self.width} map")
            if n > 1 and (np.abs(np.diff(arr, axis=0)).sum(axis=1) != 1).any():
                raise ValueError(f"robot {j}: consecutive guidance cells must be 4-neighbours")
            padded = (rows + r) * wp + (cols + r)
            if len(np.unique(padded)) != n:
                raise ValueError(f"robot {j}: the guidance visits a cell twice")
            old = int(self._length[j])
            if old >= 0:
                self._index[j, self._cells[j, : old + 1]] = _NONE
            if n > self._cap:
                self._grow(n)
            self._cells[j, :n] = padded
            self._rows[j, :n] = rows
            self._cols[j, :n] = cols
            self._index[j, padded] = np.arange(n, dtype=np.int32)
            self._length[j] = n - 1
            self._progress[j] = 0

    # -- state --------------------------------------------------------------------------
    def _rows_of(self, robots: np.ndarray | Sequence[int] | None) -> np.ndarray:
        if robots is None:
            return np.arange(self.k)
        return np.asarray(robots, dtype=np.int64).reshape(-1)

    @property
    def length(self) -> np.ndarray:
        """Guidance length L of each robot (cells after the start), -1 if unset (a copy)."""
        return self._length.copy()

    @property
    def progress(self) -> np.ndarray:
        """Index p of each robot's last collected guidance cell (a copy)."""
        return self._progress.copy()

    @property
    def remaining(self) -> np.ndarray:
        """Guidance cells each robot has not collected yet, ``L - p`` (0 if unset)."""
        return np.maximum(self._length - self._progress, 0)

    def path(self, robot: int) -> np.ndarray:
        """The whole guidance of ``robot`` as ``(row, col)`` rows, shape (L + 1, 2)."""
        n = int(self._length[robot]) + 1
        return np.stack([self._rows[robot, :n], self._cols[robot, :n]], axis=1)

    def remaining_cells(self, robot: int) -> np.ndarray:
        """The guidance cells ``robot`` has not collected, in path order, shape (m, 2)."""
        return self.path(robot)[int(self._progress[robot]) + 1 :]

    # -- stepping -----------------------------------------------------------------------
    def _padded_flat(self, positions: np.ndarray) -> np.ndarray:
        pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
        r = self.radius
        return (pos[:, 0] + r) * (self.width + 2 * r) + (pos[:, 1] + r)

    def advance(
        self, positions: np.ndarray, robots: np.ndarray | Sequence[int] | None = None
    ) -> np.ndarray:
        """Collect the guidance at the robots' new cells; N_e of each robot.

        Parameters
        ----------
        positions : numpy.ndarray of int, shape (n, 2)
            Cell of each robot after the step, c_r(t+1) (on the map).
        robots : array of int, optional
            Rows the positions belong to (all when omitted).

        Returns
        -------
        numpy.ndarray of int64, shape (n,)
            N_e: the guidance cells removed by this step, 0 where the robot is not on a
            remaining guidance cell (off the path, on a removed cell, or after a
            collision, which leaves it where it was).
        """
        idx = self._rows_of(robots)
        flat = self._padded_flat(positions)
        if flat.shape != idx.shape:
            raise ValueError(f"expected {len(idx)} positions, got {len(flat)}")
        at = self._index[idx, flat].astype(np.int64)
        p = self._progress[idx]
        hit = at > p
        self._progress[idx] = np.where(hit, at, p)
        return np.where(hit, at - p, 0)

    def window(
        self, positions: np.ndarray, robots: np.ndarray | Sequence[int] | None = None
    ) -> np.ndarray:
        """Remaining guidance cells in each robot's field of view (the local segment G*_t).

        Returns
        -------
        numpy.ndarray of bool, shape (n, 2r+1, 2r+1)
            Row ``i`` of a window is map row ``position_row - r + i``, as in
            :meth:`mapfbench.observation.Observation.windows`.
        """
        idx = self._rows_of(robots)
        pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
        if len(pos) != len(idx):
            raise ValueError(f"expected {len(idx)} positions, got {len(pos)}")
        # top-left of the window in padded coordinates is the position itself
        top_left = pos[:, 0] * (self.width + 2 * self.radius) + pos[:, 1]
        flat = self._index.reshape(-1)
        base = idx * self._index.shape[1] + top_left
        vals = flat[base[:, None, None] + self._offsets[None, :, :]]
        return np.greater(vals, self._progress[idx][:, None, None])

    def in_view(
        self, positions: np.ndarray, robots: np.ndarray | Sequence[int] | None = None
    ) -> np.ndarray:
        """True where some remaining guidance cell is inside the field of view, shape (n,)."""
        return np.asarray(self.window(positions, robots).any(axis=(1, 2)))

    def distance(
        self,
        positions: np.ndarray,
        robots: np.ndarray | Sequence[int] | None = None,
        metric: str = "manhattan",
    ) -> np.ndarray:
        """Distance D_r from each robot to its nearest remaining guidance cell (naive reward).

        Straight-line distances on the grid, ignoring obstacles: ``manhattan`` (L1, the
        robot's step count on a free map) or ``euclidean``. 0 for a robot with no
        remaining guidance (it stands on its goal).

        Returns
        -------
        numpy.ndarray of float64, shape (n,)
        """
        if metric not in DISTANCE_METRICS:
            raise ValueError(f"distance metric must be one of {DISTANCE_METRICS}, got {metric!r}")
        idx = self._rows_of(robots)
        pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
        if len(pos) != len(idx):
            raise ValueError(f"expected {len(idx)} positions, got {len(pos)}")
        if self._cap == 0:
            return np.zeros(len(idx))
        slot = np.arange(self._cap)
        valid = (slot[None, :] > self._progress[idx][:, None]) & (
            slot[None, :] <= self._length[idx][:, None]
        )
        dr = self._rows[idx] - pos[:, 0, None]
        dc = self._cols[idx] - pos[:, 1, None]
        if metric == "manhattan":
            d = (np.abs(dr) + np.abs(dc)).astype(np.float64)
        else:
            d = np.sqrt((dr * dr + dc * dc).astype(np.float64))
        d = np.where(valid, d, np.inf).min(axis=1)
        return np.where(np.isfinite(d), d, 0.0)


def g2rl_reward(removed: np.ndarray, collided: np.ndarray, config: G2RLConfig) -> np.ndarray:
    """Equation (1) of the paper for each robot's step.

    ``r1`` onto a free cell off the remaining guidance; ``r1 + r2`` on a collision (a move
    into a static obstacle, off the map, or rolled back by a conflict with a dynamic
    obstacle: the simulator's collision count); ``r1 + N_e x r3`` on reaching a
    remaining guidance cell (``removed`` = N_e > 0).

    Parameters
    ----------
    removed : numpy.ndarray of int, shape (n,)
        N_e from :meth:`GuidanceProgress.advance`.
    collided : numpy.ndarray of bool, shape (n,)
    config : G2RLConfig
        ``r1``, ``r2``, ``r3``.

    Returns
    -------
    numpy.ndarray of float32, shape (n,)
    """
    ne = np.asarray(removed, dtype=np.float64)
    hit = np.asarray(collided, dtype=bool)
    r = np.where(hit, config.r1 + config.r2, config.r1 + ne * config.r3)
    return r.astype(np.float32)


def naive_reward(
    removed: np.ndarray, distance: np.ndarray, collided: np.ndarray, config: G2RLConfig
) -> np.ndarray:
    """The paper's naive reward (section "Single-Robot Path Planning Results").

    ``naive_on_path`` (0.01) when the robot's next cell is on the remaining guidance,
    otherwise ``r1 + D_r x r4`` with D_r the distance to the nearest remaining guidance
    cell. The paper gives no collision term; ``config.naive_collision`` adds ``r2`` on a
    collision.

    Returns
    -------
    numpy.ndarray of float32, shape (n,)
    """
    on_path = np.asarray(removed) > 0
    d = np.asarray(distance, dtype=np.float64)
    r = np.where(on_path, config.naive_on_path, config.r1 + d * config.r4)
    if config.naive_collision:
        r = r + np.where(np.asarray(collided, dtype=bool), config.r2, 0.0)
    return r.astype(np.float32)


def goal_reward(config: G2RLConfig, remaining: np.ndarray) -> np.ndarray:
    """The reward of stepping onto the goal with ``remaining`` guidance cells uncollected.

    The goal is the guidance's last cell, so the step collects all of them (N_e =
    ``remaining``) and ends the episode: it is the exact return of that move, with nothing
    to bootstrap. ``r1 + N_e x r3`` for equation (1), ``naive_on_path`` for the naive reward.
    """
    ne = np.asarray(remaining, dtype=np.int64)
    if config.reward == "g2rl":
        return g2rl_reward(ne, np.zeros(ne.shape, dtype=bool), config)
    zero = np.zeros(ne.shape)
    return naive_reward(np.maximum(ne, 1), zero, zero.astype(bool), config)


def step_reward(
    config: G2RLConfig,
    progress: GuidanceProgress,
    positions: np.ndarray,
    removed: np.ndarray,
    collided: np.ndarray,
    robots: np.ndarray | Sequence[int] | None = None,
) -> np.ndarray:
    """The reward ``config.reward`` names, after :meth:`GuidanceProgress.advance`."""
    if config.reward == "g2rl":
        return g2rl_reward(removed, collided, config)
    d = progress.distance(positions, robots, config.naive_distance)
    return naive_reward(removed, d, collided, config)
