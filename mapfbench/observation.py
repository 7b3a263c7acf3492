"""What a policy may see at one time step: global or local views of the current world."""

from __future__ import annotations

from typing import Literal

import numpy as np

from mapfbench.errors import VisibilityError
from mapfbench.grid import Grid

__all__ = ["BLOCKED", "EMPTY", "Observability", "Observation"]

Observability = Literal["global", "local"]

EMPTY = -1
"""Window value of a free, unoccupied cell."""
BLOCKED = -2
"""Window value of a static obstacle or a cell outside the map."""


class Observation:
    """The world at time ``t`` as a policy may observe it (docs/semantics.md, "What solvers see").

    Entities have ids: agents ``0 .. n-1`` (in problem order) and uncontrolled dynamic
    obstacles ``n .. n+m-1``. Nobody sees future positions.

    Every policy knows the static map, its agents' own positions and goals. A ``global``
    policy also reads :meth:`entity_map`, the current cell of every entity. A ``local``
    policy reads only :meth:`window` / :meth:`windows`, square fields of view of half-size
    ``radius`` around each agent, which show static obstacles, free cells and the ids of
    entities inside the view.

    Parameters
    ----------
    t : int
        The current time step (0 before the first move).
    grid : Grid
        The static map.
    positions : numpy.ndarray, shape (n, 2)
        Current cell of each agent (its last cell for agents no longer in the world).
    goals : numpy.ndarray, shape (n, 2)
        Goal of each agent.
    active : numpy.ndarray of bool, shape (n,)
        Agents still in the world and still deciding (not arrived in ``disappear`` mode,
        not failed).
    entity_map : numpy.ndarray of int64, shape (H, W)
        Entity id standing in each cell now, ``EMPTY`` where none.
    observability : {"global", "local"}
    radius : int, optional
        Half-size of the local field of view (a 15x15 FOV has radius 7). Required for
        ``local``.
    """

    __slots__ = (
        "_entity_map",
        "_padded",
        "active",
        "goals",
        "grid",
        "observability",
        "positions",
        "radius",
        "t",
    )

    def __init__(
        self,
        t: int,
        grid: Grid,
        positions: np.ndarray,
        goals: np.ndarray,
        active: np.ndarray,
        entity_map: np.ndarray,
        observability: Observability = "global",
        radius: int | None = None,
    ) -> None:
        if observability not in ("global", "local"):
            raise ValueError(f"observability must be 'global' or 'local', got {observability!r}")
        if observability == "local" and (radius is None or radius < 0):
            raise ValueError("a local observation needs a non-negative radius")
        self.t = t
        self.grid = grid
        self.positions = positions
        self.goals = goals
        self.active = active
        self.observability: Observability = observability
        self.radius = radius
        self._entity_map = entity_map
        self._padded: tuple[int, np.ndarray] | None = None

    @property
    def num_agents(self) -> int:
        return int(self.positions.shape[0])

    def entity_map(self) -> np.ndarray:
        """Entity id in each cell now (``EMPTY`` where none); global observability only."""
        if self.observability != "global":
            raise VisibilityError("entity_map() is global information; this policy is local")
        return self._entity_map

    def occupied(self) -> np.ndarray:
        """Bool map of cells holding any entity now; global observability only."""
        return self.entity_map() != EMPTY

    def _padded_codes(self, r: int) -> np.ndarray:
        if self._padded is None or self._padded[0] != r:
            codes = np.where(self.grid.blocked, BLOCKED, self._entity_map)
            self._padded = (r, np.pad(codes, r, mode="constant", constant_values=BLOCKED))
        return self._padded[1]

    def windows(self, agents: np.ndarray | None = None, radius: int | None = None) -> np.ndarray:
        """Fields of view centred on agents, shape (k, 2r+1, 2r+1), int64.

        Values: ``BLOCKED`` (static obstacle or off the map), ``EMPTY``, or an entity id
        (the agent itself at the centre). Row ``i`` of the window is map row
        ``position_row - r + i``.

        Parameters
        ----------
        agents : array of int, optional
            Agent indices; all agents when omitted.
        radius : int, optional
            Half-size; at most the declared radius for local policies (default: declared
            radius, or 7 for global policies).

        Raises
        ------
        VisibilityError
            If a local policy asks for more than its declared radius.
        """
        r = self.radius if radius is None else radius
        if r is None:
            r = 7
        if self.observability == "local" and self.radius is not None and r > self.radius:
            raise VisibilityError(f"radius {r} exceeds this policy's field of view {self.radius}")
        idx = np.arange(self.num_agents) if agents is None else np.asarray(agents, dtype=np.int64)
        padded = self._padded_codes(r)
        k = 2 * r + 1
        offs = np.arange(k)
        rows = self.positions[idx, 0][:, None] + offs[None, :]  # padded coordinates
        cols = self.positions[idx, 1][:, None] + offs[None, :]
        return padded[rows[:, :, None], cols[:, None, :]]

    def window(self, agent: int, radius: int | None = None) -> np.ndarray:
        """Field of view of one agent, shape (2r+1, 2r+1); see :meth:`windows`."""
        return self.windows(np.array([agent]), radius)[0]

    def visible_entities(self, agent: int, radius: int | None = None) -> np.ndarray:
        """Entities inside an agent's view other than itself, rows ``(id, row, col)``."""
        win = self.window(agent, radius)
        r = (win.shape[0] - 1) // 2
        rr, cc = np.nonzero(win >= 0)
        ids = win[rr, cc]
        keep = ids != agent
        base = self.positions[agent] - r
        return np.stack([ids[keep], rr[keep] + base[0], cc[keep] + base[1]], axis=1)
