"""The constraints of one agent in one constraint-tree node: cells, moves, goals it must avoid."""

from __future__ import annotations

from collections.abc import Iterable
from collections.abc import Set as AbstractSet
from typing import Any

__all__ = ["Constraints"]


class Constraints:
    """The constraints of one agent in one CT node (immutable; shared between nodes).

    Parameters
    ----------
    goal : int
        The agent's goal cell (for the holding time).
    cells : int
        Number of grid cells ``N`` (for decoding keys).
    vertex : set of int
        ``t * N + cell``: the agent may not be in ``cell`` at time ``t``.
    edge : set of int
        ``(t * N + u) * N + v``: the agent may not move ``u -> v`` arriving at ``t``.
    rest : dict, optional
        ``cell -> t0``: the cell is blocked at every time ``>= t0`` (HCA*: higher-priority
        agents resting at their goals; target reasoning: a goal another agent holds).
    max_len : int, optional
        The path may take at most this many steps (target reasoning).
    """

    __slots__ = (
        "_mdd",
        "edge",
        "goal",
        "goal_last",
        "max_len",
        "max_t",
        "opt",
        "rest",
        "rest_max",
        "vertex",
    )

    def __init__(
        self,
        goal: int,
        cells: int,
        vertex: AbstractSet[int] = frozenset(),
        edge: AbstractSet[int] = frozenset(),
        rest: dict[int, int] | None = None,
        max_len: int | None = None,
    ) -> None:
        self.goal = goal
        self.vertex = vertex
        self.edge = edge
        self.rest = rest or None
        self.rest_max = max(rest.values()) if rest else -1
        self.max_len = max_len if max_len is not None else 1 << 30
        n = cells
        vt = max((k // n for k in vertex), default=-1)
        et = max((k // (n * n) for k in edge), default=-1)
        self.max_t = max(vt, et)
        self.goal_last = max((k // n for k in vertex if k % n == goal), default=-1)
        self.opt: int | None = None  # optimal path cost, once a solver computed it
        self._mdd: dict[object, Any] = {}

    def _copy(self) -> Constraints:
        out = Constraints.__new__(Constraints)
        out.goal = self.goal
        out.vertex = self.vertex
        out.edge = self.edge
        out.rest = self.rest
        out.rest_max = self.rest_max
        out.max_len = self.max_len
        out.max_t = self.max_t
        out.goal_last = self.goal_last
        out.opt = None
        out._mdd = {}
        return out

    def with_vertex(self, cells: int, cell: int, t: int) -> Constraints:
        """These constraints plus "not in ``cell`` at time ``t``"."""
        out = self._copy()
        out.vertex = self.vertex | {t * cells + cell}
        out.max_t = max(self.max_t, t)
        if cell == self.goal:
            out.goal_last = max(self.goal_last, t)
        return out

    def with_range(self, cells: int, cell: int, t: int) -> Constraints:
        """These constraints plus "not in ``cell`` at any time ``0 .. t``" (corridor
        reasoning)."""
        out = self._copy()
        out.vertex = self.vertex | {s * cells + cell for s in range(t + 1)}
        out.max_t = max(self.max_t, t)
        if cell == self.goal:
            out.goal_last = max(self.goal_last, t)
        return out

    def with_vertices(self, cells: int, visits: Iterable[tuple[int, int]]) -> Constraints:
        """These constraints plus "not in ``cell`` at time ``t``" for each ``(cell, t)`` of
        ``visits`` (rectangle reasoning's barriers)."""
        out = self._copy()
        visits = list(visits)
        out.vertex = self.vertex | {t * cells + cell for cell, t in visits}
        out.max_t = max(self.max_t, max((t for _, t in visits), default=-1))
        held = [t for cell, t in visits if cell == self.goal]
        if held:
            out.goal_last = max(self.goal_last, *held)
        return out

    def with_edge(self, cells: int, u: int, v: int, t: int) -> Constraints:
        """These constraints plus "no move ``u -> v`` arriving at time ``t``"."""
        out = self._copy()
        out.edge = self.edge | {(t * cells + u) * cells + v}
        out.max_t = max(self.max_t, t)
        return out

    def with_rest(self, cell: int, t: int) -> Constraints:
        """These constraints plus "not in ``cell`` at any time ``>= t``"."""
        out = self._copy()
        rest = dict(self.rest) if self.rest else {}
        rest[cell] = min(t, rest.get(cell, t))
        out.rest = rest
        out.rest_max = max(rest.values())
        return out

    def with_max_len(self, length: int) -> Constraints:
        """These constraints plus "at most ``length`` steps"."""
        out = self._copy()
        out.max_len = min(self.max_len, length)
        return out

    def __len__(self) -> int:
        return len(self.vertex) + len(self.edge) + len(self.rest or ())
