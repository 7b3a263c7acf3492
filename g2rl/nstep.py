"""N-step returns: turn K environments' one-step transitions into n-step replay transitions."""

from __future__ import annotations

from typing import Any, NamedTuple

import numpy as np

__all__ = ["NStepBuffer", "NStepTransitions"]


class NStepTransitions(NamedTuple):
    """Completed n-step transitions, ready for :meth:`PrioritizedReplay.add`."""

    state: np.ndarray
    """(M, ...) uint8: S_t."""
    action: np.ndarray
    """(M,) int64: a_t."""
    reward: np.ndarray
    """(M,) float32: ``sum_{i < h} gamma**i R_{t+1+i}``."""
    next_state: np.ndarray
    """(M, ...) uint8: S_{t+h}, the state the target bootstraps from."""
    terminal: np.ndarray
    """(M,) bool: the goal was reached at step t+h (no bootstrap)."""
    horizon: np.ndarray
    """(M,) int64: h, between 1 and n (shorter where the episode ended first)."""


class NStepBuffer:
    """Pending transitions of K environments, released as n-step transitions.

    Step t of environment i adds ``(S_t, a_t, R_{t+1})``. When an environment holds n of
    them, the oldest leaves as ``(S_t, a_t, sum_i gamma^i R_{t+1+i}, S_{t+n}, terminal=False,
    h=n)``. When its episode ends, every pending transition leaves at once with the rewards
    up to the end and the episode's last S' (``terminal`` if the goal was reached, so the
    target is the return alone; a time-out still bootstraps from S', it is not a terminal
    state). With ``n = 1`` this is the one-step transition of equation (2).

    Multi-step targets are the standard DQN extension of Rainbow (Hessel et al. 2018); the
    paper does not use them (docs/g2rl.md, "The third round of runs").

    Parameters
    ----------
    envs : int
        K, the environments stepped together.
    n : int
        Steps per return (>= 1).
    gamma : float
        Discount, in [0, 1].
    """

    def __init__(self, envs: int, n: int, gamma: float) -> None:
        if envs < 1:
            raise ValueError(f"envs must be >= 1, got {envs}")
        if n < 1:
            raise ValueError(f"n must be >= 1, got {n}")
        if not 0.0 <= gamma <= 1.0:
            raise ValueError(f"gamma must be in [0, 1], got {gamma}")
        self.envs = int(envs)
        self.n = int(n)
        self.gamma = float(gamma)
        self._pending: list[list[tuple[np.ndarray, int, float]]] = [[] for _ in range(self.envs)]

    def pending(self, env: int) -> int:
        """Transitions of ``env`` not yet released."""
        return len(self._pending[env])

    def push(
        self,
        state: np.ndarray,
        action: np.ndarray,
        reward: np.ndarray,
        next_state: np.ndarray,
        terminal: np.ndarray,
        done: np.ndarray,
    ) -> NStepTransitions:
        """Add one step of all K environments; return the transitions it completes.

        Parameters
        ----------
        state, next_state : numpy.ndarray, shape (K, ...)
            S_t and S_{t+1} of each environment (``next_state`` is the episode's last S'
            where ``done``, not the first state of the next episode).
        action, reward, terminal, done : numpy.ndarray, shape (K,)
            ``terminal``: the goal was reached; ``done``: the episode ended (goal or not).
        """
        k = self.envs
        if state.shape[0] != k or next_state.shape != state.shape:
            raise ValueError(
                f"expected states and next states of {k} environments with equal shapes,"
                f" got {state.shape} and {next_state.shape}"
            )
        out: list[tuple[np.ndarray, int, float, int, bool, int]] = []  # (S, a, G, env, term, h)
        for i in range(k):
            pend = self._pending[i]
            pend.append((state[i].copy(), int(action[i]), float(reward[i])))
            if bool(done[i]):
                self._release(i, len(pend), bool(terminal[i]), out)
                pend.clear()
            elif len(pend) == self.n:
                self._release(i, 1, False, out)
                del pend[0]
        if not out:
            return NStepTransitions(
                state=np.zeros((0, *state.shape[1:]), dtype=state.dtype),
                action=np.zeros(0, dtype=np.int64),
                reward=np.zeros(0, dtype=np.float32),
                next_state=np.zeros((0, *state.shape[1:]), dtype=state.dtype),
                terminal=np.zeros(0, dtype=bool),
                horizon=np.zeros(0, dtype=np.int64),
            )
        envs = np.array([o[3] for o in out], dtype=np.int64)
        return NStepTransitions(
            state=np.stack([o[0] for o in out]),
            action=np.array([o[1] for o in out], dtype=np.int64),
            reward=np.array([o[2] for o in out], dtype=np.float32),
            next_state=next_state[envs],
            terminal=np.array([o[4] for o in out], dtype=bool),
            horizon=np.array([o[5] for o in out], dtype=np.int64),
        )

    def _release(
        self,
        env: int,
        count: int,
        terminal: bool,
        out: list[tuple[np.ndarray, int, float, int, bool, int]],
    ) -> None:
        """Release the ``count`` oldest pending transitions of ``env``, oldest first."""
        pend = self._pending[env]
        rewards = [r for _, _, r in pend]
        for j in range(count):
            ret = 0.0
            for r in reversed(rewards[j:]):  # sum_i gamma^i R_{t+1+i}
                ret = r + self.gamma * ret
            s, a, _ = pend[j]
            out.append((s, a, ret, env, terminal, len(pend) - j))

    # -- persistence (exact resume) ------------------------------------------------------
    def state_dict(self) -> dict[str, Any]:
        return {
            "envs": self.envs,
            "n": self.n,
            "gamma": self.gamma,
            "pending": [[(s.copy(), a, r) for s, a, r in p] for p in self._pending],
        }

    def load_state_dict(self, state: dict[str, Any]) -> None:
        if (state["envs"], state["n"], state["gamma"]) != (self.envs, self.n, self.gamma):
            raise ValueError(
                f"n-step state of {state['envs']} envs, n={state['n']}, gamma={state['gamma']}"
                f" cannot load into one of {self.envs} envs, n={self.n}, gamma={self.gamma}"
            )
        self._pending = [
            [(np.asarray(s), int(a), float(r)) for s, a, r in p] for p in state["pending"]
        ]
