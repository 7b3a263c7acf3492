"""Space-time A* for one agent among vertex and swap constraints, and its focal variant.

The low level shared by CBS, ECBS and HCA* (``baselines.cbs``, ``baselines.ecbs``,
``baselines.hca``). Everything works on integer cell ids (``row * W + col``) and flat
Python lists; a state is ``t * N + cell`` with ``N`` the number of cells, a move ``u -> v``
arriving at time ``t`` is ``(t * N + u) * N + v``. The pieces it searches among live in
their own modules and are importable from here too: the instance (:mod:`baselines.env`),
an agent's constraints (:mod:`baselines.constraints`) and the other agents' paths
(:mod:`baselines.conflicts`).

Goal semantics follow the two ``at_goal`` rules of ``docs/semantics.md`` ("One time step"):

- ``stay``: a path ends at the agent's goal and the agent rests there forever, so it may
  only finish after the last vertex constraint on its goal cell (its *holding time*), and
  other agents that enter the goal later conflict with it (*target conflicts*).
- ``disappear``: the agent leaves the world on its first arrival, so a path ends at the
  first visit of the goal and the goal is never an intermediate cell.

Every search is bounded by the problem's ``max_steps``: a plan that arrives later is of no
use to the benchmark, and the bound makes the search space finite.

The search loop of :func:`plan_path` has a C++ twin in ``baselines._core``
(``src/core/spacetime.cpp``), used when it is built; the Python loop here is the reference it
must match path for path (:mod:`baselines.native` chooses, ``tests/test_core_equivalence.py``
compares).
"""

from __future__ import annotations

import heapq
import math
import time

from baselines import native
from baselines.conflicts import EDGE, TARGET, VERTEX, Conflict, ConflictTable, pair_key
from baselines.constraints import Constraints
from baselines.env import (
    Env,
    check_problem,
    exhaustive_unsolvable,
    path_cost,
    path_ends,
    to_positions,
    trimmed_paths,
)

__all__ = [
    "EDGE",
    "FOCAL_BUDGET",
    "TARGET",
    "VERTEX",
    "Conflict",
    "ConflictTable",
    "Constraints",
    "Counters",
    "Env",
    "check_problem",
    "exhaustive_unsolvable",
    "pair_key",
    "path_cost",
    "path_ends",
    "plan_path",
    "to_positions",
    "trimmed_paths",
]

_EPS = 1e-9
FOCAL_BUDGET = 1024
"""Expansions after which a focal search (w > 1) stops putting conflicts first."""
_IDX_BITS = 32
_IDX_MASK = (1 << _IDX_BITS) - 1


class Counters:
    """Mutable search statistics shared by one planner run."""

    __slots__ = ("ll_expanded", "ll_searches")

    def __init__(self) -> None:
        self.ll_expanded = 0
        self.ll_searches = 0


def plan_path(
    env: Env,
    agent: int,
    cons: Constraints,
    *,
    cat: ConflictTable | None = None,
    w: float = 1.0,
    flex: int = 0,
    lower: int = 0,
    start: int | None = None,
    t0: int = 0,
    t_end: int | None = None,
    deadline: float | None = None,
    counters: Counters | None = None,
) -> tuple[tuple[int, ...], int] | None:
    """A path for ``agent`` that satisfies ``cons``, by (focal) space-time A*.

    With ``w == 1`` this is A* that breaks ties among nodes of minimal ``f`` by fewer
    conflicts with the paths in ``cat``, then by larger ``g`` (the low level of CBS). With
    ``w > 1`` it is the focal search of ECBS (Barer et al. 2014): FOCAL holds the open
    nodes with ``f <= w * f_min`` and is ordered by the number of conflicts with ``cat``,
    so the path costs at most ``w`` times the optimum.

    Parameters
    ----------
    env : Env
    agent : int
    cons : Constraints
        Hard constraints (CBS constraints or HCA* reservations).
    cat : ConflictTable, optional
        Soft obstacles: the other agents' paths. The agent's own entry must be absent.
    w : float
        Suboptimality factor of the focal search (1: optimal).
    flex : int
        A focal bound to use when it exceeds ``w * f_min`` (ECBS flex distribution: the
        slack the other agents leave); FOCAL then holds the nodes with
        ``f <= max(w * f_min, flex)``.
    lower : int
        A known lower bound on the path cost (the parent CT node's ``f_min``).
    start, t0 : int
        Start cell and absolute start time (WHCA* plans from the middle of a run);
        defaults: the agent's start at time 0.
    t_end : int, optional
        Absolute time at which the search may stop short of the goal (WHCA* window); the
        returned path then ends at that time wherever the agent is, chosen to minimise
        ``g + distance to goal``.
    deadline : float, optional
        ``time.perf_counter()`` value; ``TimeoutError`` once passed.
    counters : Counters, optional
        Expansions and searches are added to it.

    Returns
    -------
    (path, f_min) or None
        ``path`` is a tuple of cell ids from time ``t0`` on; ``f_min`` is the lowest ``f``
        in OPEN when the goal was selected, a lower bound on the cost of any path that
        satisfies ``cons`` (within the horizon). None if no such path exists.
    """
    N = env.cells
    goal = env.goals[agent]
    stay = env.stay
    s = env.starts[agent] if start is None else start
    gmax = min(env.horizon, cons.max_len) - t0  # no path beyond max_steps
    vset = cons.vertex
    eset = cons.edge
    rest = cons.rest
    cmax = cons.max_t
    hold = cons.goal_last + 1 if stay else 0
    catmax = cat.max_t if cat is not None else -1
    filled = catmax >= 0  # the table holds a path
    if counters is not None:
        counters.ll_searches += 1
    h_s = int(env.dist[agent, s])
    if h_s < 0 or (t0 * N + s) in vset:
        return None
    # After S nothing changes with time: states (cell, t > S) collapse onto (cell, S + 1).
    S = max(cmax, catmax, cons.rest_max, t0, hold)
    if t_end is not None:
        S = max(S, t_end)
    L = max(hold - t0, lower)

    h0 = max(h_s, L)
    if h0 > gmax:
        return None
    budget = FOCAL_BUDGET if w > 1.0 or flex > 0 else -1
    compiled = native.core()
    if compiled is not None and (cat is None or cat.counts is not None) and native.fits(env):
        counts = cat.counts if filled else None  # type: ignore[union-attr]
        code, path, fmin, expanded = compiled.search(
            native.search_env(compiled, env, agent), agent, goal, s, t0, gmax, hold, S, L, h0,
            cmax, vset, eset, rest, counts, catmax, filled and stay, stay, float(w), flex,
            t_end is not None, t_end or 0, deadline is not None, deadline or 0.0, budget,
            time.perf_counter,
        )  # fmt: skip
        if counters is not None:
            counters.ll_expanded += expanded
        if code == 2:
            raise TimeoutError("space-time search passed the deadline")
        return None if code else (path, fmin)

    moves = env.moves
    h = env.h[agent]
    V: dict[int, int] | None = None
    E: dict[int, int] | None = None
    R: dict[int, tuple[int, int]] | None = None
    if filled:
        V, E, R = cat.V, cat.E, cat.rest  # type: ignore[union-attr]
        R = R if stay and R else None
    # Other agents' future visits of this goal: conflicts with resting on it (stay).
    fut = _later_visits(V, N, goal, catmax, S) if stay and V is not None else None

    fbits = max(gmax + 2, 2).bit_length()
    gtop = (1 << fbits) - 1
    sh_g = _IDX_BITS
    sh_f = sh_g + fbits
    sh_c = sh_f + fbits
    shifts = (sh_c, sh_f, sh_g, gtop)
    # Every arrival within the first focal bound meets at least ``base`` of those future
    # visits; charging them to all other nodes too keeps the focal order from exhausting
    # the conflict-free states before it accepts an unavoidable goal conflict.
    base = 0
    if fut is not None:
        base = fut[min(t0 + max(math.floor(w * h0 + _EPS), flex), S + 1)]
    # nodes: (cell, t, g, conf, parent, f, focal conflicts)
    c0 = base
    if fut is not None and s == goal and t0 >= hold:
        c0 = fut[min(t0, S + 1)]
    key0 = (c0 << sh_c) | (h0 << sh_f) | (gtop << sh_g)
    nodes: list[_Node] = [(s, t0, 0, 0, -1, h0, c0)]
    status = bytearray(1)  # 0 open, 1 closed, 2 superseded
    best: dict[int, int] = {t0 * N + s: 0}
    focal = [key0]
    buckets: dict[int, list[int]] = {}
    cnt: dict[int, int] = {h0: 1}
    live = 1
    fmin = h0
    bound = max(math.floor(w * fmin + _EPS), flex)
    expanded = 0
    heappush = heapq.heappush
    heappop = heapq.heappop
    goal_node = -1
    greedy = False
    try:
        while True:
            if cnt.get(fmin, 0) == 0:
                if live == 0:
                    return None
                while cnt.get(fmin, 0) == 0:
                    fmin += 1
                nb = max(math.floor(w * fmin + _EPS), flex)
                if nb > bound:
                    for f in range(bound + 1, nb + 1):
                        waiting = buckets.pop(f, None)
                        if waiting:
                            waiting = [j for j in waiting if not status[j]]
                            for k in _focal_keys(nodes, waiting, greedy, shifts):
                                heappush(focal, k)
                    bound = nb
            if not focal:  # cannot happen while live > 0 and fmin is exact
                return None
            key = heappop(focal)
            i = key & _IDX_MASK
            if status[i]:
                continue
            cell, t, g, conf, _, f, _ = nodes[i]
            if cell == goal and t >= hold:
                goal_node = i
                break
            if t_end is not None and t >= t_end:
                goal_node = i
                break
            status[i] = 1
            live -= 1
            cnt[f] -= 1
            expanded += 1
            if not expanded & 1023 and deadline is not None and time.perf_counter() > deadline:
                raise TimeoutError("space-time search passed the deadline")
            if expanded == budget:
                # Fewest conflicts first can exhaust every low-conflict state before it
                # accepts an unavoidable conflict; past the budget, go deepest-first
                # among minimal f (still inside the bound, so still w-suboptimal).
                greedy = True
                waiting = [j for j in (k & _IDX_MASK for k in focal) if not status[j]]
                focal = _focal_keys(nodes, waiting, greedy, shifts)
                heapq.heapify(focal)
            ng = g + 1
            if ng > gmax:
                continue
            collapsed = t > S
            nt = t if collapsed else t + 1
            check = nt <= cmax
            use_cat = V is not None and nt <= catmax
            for nc in moves[cell]:
                if nc == cell and collapsed:
                    continue
                if check:
                    if (nt * N + nc) in vset:
                        continue
                    if nc != cell and ((nt * N + cell) * N + nc) in eset:
                        continue
                if rest is not None:
                    r0 = rest.get(nc)
                    if r0 is not None and nt >= r0:
                        continue
                hv = h[nc]
                if hv < 0:
                    continue
                if L - ng > hv:
                    hv = L - ng
                nf = ng + hv
                if nf > gmax:
                    continue
                nconf = conf
                if use_cat:
                    m = V.get(nt * N + nc)  # type: ignore[union-attr]
                    if m:
                        nconf += m.bit_count()
                    if nc != cell:
                        m = E.get((nt * N + nc) * N + cell)  # type: ignore[union-attr]
                        if m:
                            nconf += m.bit_count()
                if R is not None:
                    rr = R.get(nc)
                    if rr is not None and nt > rr[0]:
                        nconf += 1
                sk = nt * N + nc
                jj = best.get(sk)
                if jj is not None:
                    j = jj
                    old = nodes[j]
                    og = old[2]
                    if og < ng or (og == ng and old[3] <= nconf):
                        continue
                    if not status[j]:
                        status[j] = 2
                        live -= 1
                        cnt[old[5]] -= 1
                idx = len(nodes)
                fc = nconf + base
                if fut is not None and nc == goal and nt >= hold:
                    fc = nconf + fut[nt]
                # the keys of _focal_keys, inline in the hot loop
                if greedy:
                    k = (nf << sh_c) | ((gtop - ng) << sh_f) | (min(fc, gtop) << sh_g) | idx
                else:
                    k = (fc << sh_c) | (nf << sh_f) | ((gtop - ng) << sh_g) | idx
                nodes.append((nc, nt, ng, nconf, i, nf, fc))
                status.append(0)
                best[sk] = idx
                cnt[nf] = cnt.get(nf, 0) + 1
                live += 1
                if nf <= bound:
                    heappush(focal, k)
                else:
                    b = buckets.get(nf)
                    if b is None:
                        buckets[nf] = [idx]
                    else:
                        b.append(idx)
    finally:
        if counters is not None:
            counters.ll_expanded += expanded
    return _trace(nodes, goal_node), fmin


_Node = tuple[int, int, int, int, int, int, int]
"""A search node: (cell, t, g, conflicts, parent index, f, focal conflicts)."""


def _later_visits(V: dict[int, int], N: int, goal: int, catmax: int, S: int) -> list[int] | None:
    """``fut[t]``: the other agents' visits of ``goal`` after time ``t`` (``S + 2``
    entries), from the conflict table's vertex masks ``V``; None if there are none."""
    visits = [V[t * N + goal].bit_count() if (t * N + goal) in V else 0 for t in range(catmax + 1)]
    if not any(visits):
        return None
    fut = [0] * (S + 2)
    acc = 0
    for t in range(catmax, -1, -1):
        fut[t] = acc
        acc += visits[t]
    return fut


def _focal_keys(
    nodes: list[_Node], indices: list[int], greedy: bool, shifts: tuple[int, int, int, int]
) -> list[int]:
    """The FOCAL keys of ``nodes[j]`` for ``j`` in ``indices``: fewest focal conflicts,
    then least ``f``, then deepest (``greedy``: least ``f``, deepest, fewest conflicts);
    the index in the low bits."""
    sh_c, sh_f, sh_g, gtop = shifts
    if greedy:
        return [
            (nodes[j][5] << sh_c)
            | ((gtop - nodes[j][2]) << sh_f)
            | (min(nodes[j][6], gtop) << sh_g)
            | j
            for j in indices
        ]
    return [
        (nodes[j][6] << sh_c) | (nodes[j][5] << sh_f) | ((gtop - nodes[j][2]) << sh_g) | j
        for j in indices
    ]


def _trace(nodes: list[_Node], i: int) -> tuple[int, ...]:
    """The cells from the start to node ``i``, following the parents."""
    cells = []
    while i >= 0:
        node = nodes[i]
        cells.append(node[0])
        i = node[4]
    cells.reverse()
    return tuple(cells)
