"""Prioritized experience replay (Schaul et al. 2016) on a SumTree, with uint8 states."""

from __future__ import annotations

from pathlib import Path
from typing import Any, NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from g2rl.config import G2RLConfig
from g2rl.observation import FRAME_CHANNELS

__all__ = ["PrioritizedReplay", "ReplayBatch", "SumTree"]


class SumTree:
    """A complete binary tree of sums over ``capacity`` non-negative leaf values.

    Stored as one flat float64 array ``tree`` of ``2 * size`` nodes (``size`` the capacity
    rounded up to a power of two): node 1 is the root, node ``i`` has children ``2i`` and
    ``2i + 1``, leaf ``j`` is node ``size + j``. Updates and searches are vectorized over many
    leaves at once and cost O(log capacity) numpy operations.

    Parameters
    ----------
    capacity : int
        Number of leaves (>= 1).
    """

    def __init__(self, capacity: int) -> None:
        if capacity < 1:
            raise ValueError(f"SumTree capacity must be >= 1, got {capacity}")
        self.capacity = int(capacity)
        self.size = 1 << max(0, (self.capacity - 1).bit_length())
        self.depth = self.size.bit_length() - 1
        self.tree = np.zeros(2 * self.size, dtype=np.float64)

    @property
    def total(self) -> float:
        """Sum of all leaves."""
        return float(self.tree[1])

    @property
    def leaves(self) -> np.ndarray:
        """The leaf values, a view of shape ``(capacity,)``."""
        return self.tree[self.size : self.size + self.capacity]

    def update(self, idx: ArrayLike, values: ArrayLike) -> None:
        """Set leaves ``idx`` to ``values`` (>= 0) and recompute their ancestors.

        With repeated indices the last value wins. Parents are recomputed from their children
        (never updated by differences), so sums do not drift.
        """
        idx = np.atleast_1d(np.asarray(idx, dtype=np.int64))
        values = np.broadcast_to(np.asarray(values, dtype=np.float64), idx.shape)
        if idx.size == 0:
            return
        if idx.min() < 0 or idx.max() >= self.capacity:
            raise IndexError(f"SumTree leaf index out of range 0..{self.capacity - 1}")
        if not np.all(np.isfinite(values)) or values.min() < 0:
            raise ValueError("SumTree values must be finite and >= 0")
        if idx.size > 1:  # keep the last value of a repeated index (explicitly, not by numpy luck)
            idx, last = np.unique(idx[::-1], return_index=True)
            values = values[::-1][last]
        nodes = idx + self.size
        self.tree[nodes] = values
        for _ in range(self.depth):
            nodes = np.unique(nodes >> 1)
            self.tree[nodes] = self.tree[2 * nodes] + self.tree[2 * nodes + 1]

    def find(self, values: ArrayLike) -> np.ndarray:
        """Leaf indices ``j`` with ``cumsum[j-1] <= v < cumsum[j]`` for each ``v`` in ``values``.

        ``values`` should lie in ``[0, total)``. A descent never enters a subtree of sum 0, so
        rounding cannot return a leaf of value 0 while the tree holds a positive one.
        """
        v = np.array(values, dtype=np.float64, copy=True).ravel()
        nodes = np.ones(v.shape, dtype=np.int64)
        for _ in range(self.depth):
            left = 2 * nodes
            left_sum = self.tree[left]
            right = (v >= left_sum) & (self.tree[left + 1] > 0)
            v = np.where(right, v - left_sum, v)
            nodes = left + right
        return nodes - self.size


class ReplayBatch(NamedTuple):
    """A sampled batch of transitions; states are uint8 arrays as stored."""

    idx: np.ndarray
    """(B,) int64 slots, for :meth:`PrioritizedReplay.update_priorities`."""
    state: np.ndarray
    """(B, input_frames, fov, fov, 4) uint8."""
    action: np.ndarray
    """(B,) int64."""
    reward: np.ndarray
    """(B,) float32."""
    next_state: np.ndarray
    """(B, input_frames, fov, fov, 4) uint8: S_{t+h}."""
    terminal: np.ndarray
    """(B,) bool: the goal was reached (Y = R)."""
    horizon: np.ndarray
    """(B,) int64: steps h between S and the next state (the target discounts by gamma**h)."""
    weight: np.ndarray
    """(B,) float32 importance-sampling weights, max 1."""


class PrioritizedReplay:
    """A ring buffer of transitions with proportional prioritized sampling.

    Each transition is ``(S, a, R, S', terminal, h)``: with n-step returns (``g2rl.nstep``)
    R sums h discounted rewards and S' is the state h steps later. A transition costs
    ``2 * input_frames * fov * fov * 4`` bytes (7.2 kB for the paper's sizes: 10^5
    transitions need 720 MB). Arrays are preallocated with ``np.zeros``, whose pages the OS
    maps only when written.

    Priorities follow Schaul et al. (2016), proportional variant: ``p_i = (|delta_i| + eps) **
    alpha``, ``P(i) = p_i / sum_k p_k``; new transitions get the largest priority seen so far.
    Sampling is stratified: the total is cut into ``batch`` equal segments and one value is
    drawn uniformly in each. Importance-sampling weights are ``w_i = (N P(i)) ** -beta``
    divided by the largest weight any stored transition could get, ``(N min_k P(k)) ** -beta``
    (the normalisation of Schaul et al.), so that weights only scale updates down.

    Parameters
    ----------
    capacity : int
        Transitions kept (the oldest are overwritten).
    state_shape : tuple of int
        ``(input_frames, fov, fov, 4)``.
    n_t : int
        History length N_t (recorded; states arrive whole).
    alpha, eps : float
        Priority exponent and the constant added to ``|delta|``.
    """

    def __init__(
        self,
        capacity: int,
        state_shape: tuple[int, ...],
        n_t: int,
        *,
        alpha: float = 0.6,
        eps: float = 1e-3,
    ) -> None:
        if capacity < 1:
            raise ValueError(f"replay capacity must be >= 1, got {capacity}")
        if len(state_shape) != 4 or state_shape[-1] != FRAME_CHANNELS:
            raise ValueError(f"state_shape must be (frames, fov, fov, 4), got {state_shape}")
        if not 1 <= n_t <= state_shape[0]:
            raise ValueError(f"n_t must be in 1..{state_shape[0]}, got {n_t}")
        if alpha < 0 or eps <= 0:
            raise ValueError("alpha must be >= 0 and eps > 0")
        self.capacity = int(capacity)
        self.state_shape = tuple(int(s) for s in state_shape)
        self.n_t = int(n_t)
        self.alpha = float(alpha)
        self.eps = float(eps)
        self.states = np.zeros((self.capacity, *self.state_shape), dtype=np.uint8)
        self.next_states = np.zeros((self.capacity, *self.state_shape), dtype=np.uint8)
        self.actions = np.zeros(self.capacity, dtype=np.int64)
        self.rewards = np.zeros(self.capacity, dtype=np.float32)
        self.terminals = np.zeros(self.capacity, dtype=bool)
        self.horizons = np.ones(self.capacity, dtype=np.int64)
        self.tree = SumTree(self.capacity)
        self.max_priority = 1.0
        self.pos = 0
        self.count = 0

    @classmethod
    def from_config(cls, config: G2RLConfig) -> PrioritizedReplay:
        """The replay of a training run with ``config``'s sizes and PER settings."""
        return cls(
            config.replay_capacity,
            (config.input_frames, config.fov, config.fov, FRAME_CHANNELS),
            config.n_t,
            alpha=config.per_alpha,
            eps=config.per_eps,
        )

    def __len__(self) -> int:
        return self.count

    def add(
        self,
        state: np.ndarray,
        action: ArrayLike,
        reward: ArrayLike,
        next_state: np.ndarray,
        terminal: ArrayLike,
        horizon: ArrayLike = 1,
    ) -> np.ndarray:
        """Store a batch of K transitions at the largest priority so far; returns their slots."""
        state = np.asarray(state)
        next_state = np.asarray(next_state)
        k = state.shape[0]
        if state.shape[1:] != self.state_shape or next_state.shape != state.shape:
            raise ValueError(
                f"expected states and next states of shape (K, {self.state_shape}),"
                f" got {state.shape} and {next_state.shape}"
            )
        h = np.broadcast_to(np.asarray(horizon, dtype=np.int64), (k,))
        if k and h.min() < 1:
            raise ValueError("horizons must be >= 1")
        if k > self.capacity:
            raise ValueError(f"{k} transitions do not fit in a replay of {self.capacity}")
        idx = (self.pos + np.arange(k)) % self.capacity
        self.states[idx] = state
        self.next_states[idx] = next_state
        self.actions[idx] = np.asarray(action, dtype=np.int64).reshape(k)
        self.rewards[idx] = np.asarray(reward, dtype=np.float32).reshape(k)
        self.terminals[idx] = np.asarray(terminal, dtype=bool).reshape(k)
        self.horizons[idx] = h
        self.tree.update(idx, self.max_priority)
        self.pos = int((self.pos + k) % self.capacity)
        self.count = min(self.count + k, self.capacity)
        return idx

    def sample(self, batch: int, beta: float, rng: np.random.Generator) -> ReplayBatch:
        """Draw ``batch`` transitions with probability proportional to priority (stratified)."""
        if self.count == 0:
            raise ValueError("cannot sample from an empty replay")
        if batch < 1:
            raise ValueError(f"batch must be >= 1, got {batch}")
        total = self.tree.total
        bounds = np.arange(batch, dtype=np.float64) * (total / batch)
        values = bounds + rng.random(batch) * (total / batch)
        idx = self.tree.find(np.minimum(values, np.nextafter(total, 0.0)))
        leaves = self.tree.leaves
        prob = leaves[idx] / total
        p_min = leaves[: self.count].min() / total
        weight = (prob / p_min) ** (-beta)  # = (N P(i))^-beta / (N P_min)^-beta
        return ReplayBatch(
            idx=idx,
            state=self.states[idx],
            action=self.actions[idx],
            reward=self.rewards[idx],
            next_state=self.next_states[idx],
            terminal=self.terminals[idx],
            horizon=self.horizons[idx],
            weight=weight.astype(np.float32),
        )

    def update_priorities(self, idx: ArrayLike, td_error: ArrayLike) -> None:
        """Set the priorities of slots ``idx`` to ``(|td_error| + eps) ** alpha``."""
        priority = (np.abs(np.asarray(td_error, dtype=np.float64)) + self.eps) ** self.alpha
        self.tree.update(idx, priority)
        self.max_priority = max(self.max_priority, float(priority.max(initial=0.0)))

    # -- persistence ---------------------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        """Everything in the buffer, as numpy arrays (only the filled slots)."""
        n = self.count
        return {
            "capacity": np.int64(self.capacity),
            "state_shape": np.asarray(self.state_shape, dtype=np.int64),
            "n_t": np.int64(self.n_t),
            "alpha": np.float64(self.alpha),
            "eps": np.float64(self.eps),
            "states": self.states[:n],
            "next_states": self.next_states[:n],
            "actions": self.actions[:n],
            "rewards": self.rewards[:n],
            "terminals": self.terminals[:n],
            "horizons": self.horizons[:n],
            "priorities": self.tree.leaves[:n].copy(),
            "max_priority": np.float64(self.max_priority),
            "pos": np.int64(self.pos),
            "count": np.int64(n),
        }

    def load_state_dict(self, data: dict[str, Any]) -> None:
        """Restore a buffer written by :meth:`state_dict` (same capacity and shapes)."""
        shape = tuple(int(s) for s in np.asarray(data["state_shape"]))
        if int(data["capacity"]) != self.capacity or shape != self.state_shape:
            raise ValueError(
                f"replay of capacity {int(data['capacity'])} and states {shape} cannot load into"
                f" one of capacity {self.capacity} and states {self.state_shape}"
            )
        n = int(data["count"])
        self.states[:n] = data["states"]
        if "next_states" not in data:
            raise ValueError(
                "a replay of one-step transitions with stored frames (before n-step returns)"
                " cannot be resumed by this version"
            )
        self.next_states[:n] = data["next_states"]
        self.actions[:n] = data["actions"]
        self.rewards[:n] = data["rewards"]
        self.terminals[:n] = data["terminals"]
        self.horizons[:n] = data["horizons"]
        self.tree = SumTree(self.capacity)
        self.tree.update(np.arange(n), np.asarray(data["priorities"], dtype=np.float64))
        self.max_priority = float(data["max_priority"])
        self.pos = int(data["pos"])
        self.count = n

    def save(self, path: str | Path) -> None:
        """Write the buffer to an uncompressed ``.npz`` (written to a temporary, then renamed)."""
        path = Path(path)
        tmp = path.with_name(path.name + ".tmp.npz")
        np.savez(tmp, **self.state_dict())
        tmp.replace(path)

    def load(self, path: str | Path) -> None:
        """Read a buffer written by :meth:`save`."""
        with np.load(Path(path)) as data:
            self.load_state_dict(dict(data))
