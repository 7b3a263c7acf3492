"""Types of the compiled search core (src/core/*.cpp), built by ``pip install``."""

from collections.abc import Callable, Iterator, Sequence, Set

import numpy as np
import numpy.typing as npt

class SearchEnv:
    """One problem's successors and the distance maps of the agents planned so far."""

    def __init__(self, moves: Sequence[Sequence[int]], cells: int, agents: int) -> None: ...
    @staticmethod
    def from_table(table: npt.NDArray[np.int64], agents: int) -> SearchEnv:
        """The successors from ``Grid.neighbor_table`` (the same as ``Env.moves``)."""
    def has_h(self, agent: int) -> bool: ...
    def set_h(self, agent: int, h: npt.NDArray[np.integer] | Sequence[int]) -> None: ...

class CountTable:
    """A ConflictTable's ``V``, ``E`` and ``rest`` as agent counts."""

    def __init__(self, cells: int) -> None: ...
    def add(self, path: Sequence[int]) -> None: ...
    def remove(self, path: Sequence[int]) -> None: ...
    def set_rest(self, cell: int, t: int) -> None: ...
    def del_rest(self, cell: int) -> None: ...

class MapView:
    """A read-only view of one of a ``Reservations``' maps (the searches read it in place)."""

    def __len__(self) -> int: ...
    def __contains__(self, key: int) -> bool: ...
    def __iter__(self) -> Iterator[int]: ...
    def get(self, key: int, default: int | None = None) -> int | None: ...

class Reservations:
    """``baselines.hca.Reservations``'s table: reserved states, reversed moves, resting goals."""

    def __init__(self, env: SearchEnv) -> None: ...
    def reserve(self, path: Sequence[int], t0: int, rest: bool) -> None: ...
    def last(self, cell: int) -> int:
        """The last reserved time of ``cell`` (-1: never)."""
    @property
    def rest_max(self) -> int: ...
    @property
    def max_t(self) -> int: ...
    @property
    def vertex(self) -> MapView: ...
    @property
    def edge(self) -> MapView: ...
    @property
    def rest(self) -> MapView: ...

def search(
    env: SearchEnv,
    agent: int,
    goal: int,
    s: int,
    t0: int,
    gmax: int,
    hold: int,
    S: int,
    L: int,
    h0: int,
    cmax: int,
    vertex: Set[int] | MapView,
    edge: Set[int] | MapView,
    rest: dict[int, int] | MapView | None,
    cat: CountTable | None,
    catmax: int,
    rest_conflicts: bool,
    stay: bool,
    w: float,
    flex: int,
    has_t_end: bool,
    t_end: int,
    has_deadline: bool,
    deadline: float,
    budget: int,
    clock: Callable[[], float],
    /,
) -> tuple[int, tuple[int, ...] | None, int, int]:
    """The loop of ``baselines.spacetime.plan_path``: (code, path, f_min, expanded), code 0
    found, 1 no path, 2 deadline passed."""

class PathIndex:
    """The index of a ``ConflictTable``: agents per vertex and move key, ``detect``."""

    def __init__(self, cells: int, agents: int, stay: bool) -> None: ...
    @property
    def counts(self) -> CountTable: ...
    def add(self, agent: int, path: Sequence[int]) -> None: ...
    def remove(self, agent: int) -> None: ...
    def detect(self, agent: int, max_t: int) -> list[tuple[int, int, int, int, int, int]]:
        """``ConflictTable.detect``."""
    def contents(
        self,
    ) -> tuple[dict[int, list[int]], dict[int, list[int]], dict[int, tuple[int, int]]]:
        """The agents at each vertex key and move key, and the resting agents."""

def mdd_levels(
    env: SearchEnv,
    agent: int,
    goal: int,
    s: int,
    stay: bool,
    cost: int,
    vertex: Set[int],
    edge: Set[int],
    cmax: int,
    rest: dict[int, int] | None,
    /,
) -> list[list[int]] | None:
    """The search of ``baselines.mdd.mdd_levels``."""

def dependent(
    env: SearchEnv,
    levels_a: Sequence[Sequence[int]],
    edge_a: Set[int],
    goal_a: int,
    levels_b: Sequence[Sequence[int]],
    edge_b: Set[int],
    goal_b: int,
    stay: bool,
    /,
) -> bool:
    """``baselines.mdd.dependent``."""

class PIBTGraph:
    """A grid's neighbour lists and scratch space for PIBT steps; the counters."""

    inherits: int
    backtracks: int
    swaps: int
    steps: int
    def __init__(self, nbrs: Sequence[Sequence[int]]) -> None: ...
    @staticmethod
    def from_table(table: npt.NDArray[np.int64]) -> PIBTGraph:
        """The neighbour lists from ``Grid.neighbor_table`` (as ``Grid.neighbor_lists``)."""

def pibt_step(
    graph: PIBTGraph,
    dist: npt.NDArray[np.int64],
    cur: Sequence[int],
    active: Sequence[bool],
    priority: npt.NDArray[np.float64],
    goals: Sequence[int],
    blocked: Set[int],
    tie: npt.NDArray[np.float64],
    swap: bool,
    /,
) -> list[int]:
    """``PIBTCore.step``; ``priority`` is updated in place."""

def pibt_rollout(
    graph: PIBTGraph,
    dist: npt.NDArray[np.int64],
    cur: Sequence[int],
    active: Sequence[bool],
    priority: npt.NDArray[np.float64],
    goals: Sequence[int],
    ties: npt.NDArray[np.float64],
    swap: bool,
    disappear: bool,
    /,
) -> tuple[int, npt.NDArray[np.int32], list[int], list[bool]]:
    """``PIBTCore.rollout``'s loop for at most ``len(ties)`` steps: (steps taken, the cell
    each agent moved to per step, -1 once it left; the cells and flags after them)."""

def distance_maps(
    blocked: npt.NDArray[np.bool_], sources: npt.NDArray[np.int64]
) -> npt.NDArray[np.int64]:
    """``Grid.distance_maps`` by breadth-first search, flat: (len(sources), H * W)."""

def pibt_generate(
    graph: PIBTGraph,
    dist: npt.NDArray[np.int64],
    cur: Sequence[int],
    order: Sequence[int],
    goals: Sequence[int],
    who: Sequence[int],
    where: Sequence[int],
    tie: npt.NDArray[np.float64],
    swap: bool,
    /,
) -> list[int] | None:
    """``ConstrainedPIBT.generate``; ``graph.steps`` counts the calls whose constraints
    did not collide."""

def lacam_search(
    graph: PIBTGraph,
    dist: npt.NDArray[np.int64],
    goals: Sequence[int],
    start: Sequence[int],
    priority: npt.NDArray[np.float64],
    rng: np.random.Generator,
    star: bool,
    swap: bool,
    clock: Callable[[], float],
    deadline: float | None,
) -> tuple[
    npt.NDArray[np.int64] | None,
    npt.NDArray[np.int64] | None,
    float | None,
    int,
    int,
    bool,
    int,
]:
    """``LaCAM._search``: the final plan's and the first's configurations (T, agents), the
    clock when the first was found, the configurations explored, the constraint nodes,
    whether the stack emptied and the final loss."""

def min_vertex_cover(edges: Sequence[tuple[int, int]], exact_limit: int, /) -> int:
    """``baselines.mdd.min_vertex_cover`` (components of at most 64 agents solved exactly)."""

def min_weighted_vertex_cover(
    weights: Sequence[tuple[tuple[int, int], int]], exact_limit: int, /
) -> int:
    """``baselines.mdd.min_weighted_vertex_cover``, the weights as the dict's items."""

def classify_into(
    prio: dict[tuple[int, int, int, int, int, int], int],
    conflicts: Sequence[tuple[int, int, int, int, int, int]],
    paths: object,
    cons: object,
    slow: Callable[[int, tuple[int, int, int, int, int, int]], bool],
    /,
) -> None:
    """``baselines.mdd.classify_all``'s loop; ``slow`` is ``cardinal_for`` for a cache miss."""

def conflict_pairs(
    conflicts: Sequence[tuple[int, int, int, int, int, int]],
    prio: dict[tuple[int, int, int, int, int, int], int],
    cons: object,
    cache: dict[object, float] | None,
    miss: Callable[[int, int, bool], float] | None,
    /,
) -> list[tuple[int, int, object]]:
    """The agent pairs of CBS's heuristics with their cardinality, or (``cache``) their delta."""

def differing(mine: Sequence[object], paths: Sequence[object], /) -> list[int]:
    """The agents whose path objects differ (``ConflictTable.sync``)."""
