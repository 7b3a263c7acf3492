"""MDDs, cardinal-conflict classification and the CG heuristic of improved CBS.

:func:`mdd_levels`, :func:`dependent`, :func:`classify_all`'s loop and the two vertex covers
have C++ twins in ``baselines._core`` (``src/core/mdd.cpp``, ``classify.cpp``, ``cover.cpp``),
used when it is built; the Python code here is the reference (:mod:`baselines.native`
chooses, ``tests/test_core_mdd.py`` and ``tests/test_core_cover.py`` compare).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence

from baselines import native
from baselines.conflicts import EDGE, TARGET, Conflict
from baselines.constraints import Constraints
from baselines.env import Env

__all__ = [
    "CARDINAL",
    "NON_CARDINAL",
    "SEMI_CARDINAL",
    "PerAgent",
    "cardinal_for",
    "classify",
    "classify_all",
    "dependent",
    "mdd_levels",
    "min_vertex_cover",
    "min_weighted_vertex_cover",
]

CARDINAL = 2
"""Both children of the split cost more than the parent (Boyarski et al. 2015)."""
SEMI_CARDINAL = 1
"""One child costs more."""
NON_CARDINAL = 0
"""Neither child is known to cost more."""


def mdd_levels(env: Env, agent: int, cons: Constraints, cost: int) -> list[list[int]] | None:
    """The multi-valued decision diagram of ``agent``'s paths of exactly ``cost`` steps.

    Level ``t`` lists the cells the agent can occupy at time ``t`` on some path of that
    cost that satisfies ``cons`` (Sharon et al. 2013). Cached on ``cons``.

    Returns
    -------
    list of list of int, or None
        ``cost + 1`` levels, or None when no such path exists.
    """
    cache = cons._mdd
    if cost in cache:
        return cache[cost]
    N = env.cells
    moves = env.moves
    goal = env.goals[agent]
    stay = env.stay
    vset, eset, cmax = cons.vertex, cons.edge, cons.max_t
    rest = cons.rest or {}
    s = env.starts[agent]
    if (stay and cost <= cons.goal_last) or cost > cons.max_len:
        cache[cost] = None
        return None
    compiled = native.core()
    if compiled is not None and native.fits(env):
        found: list[list[int]] | None = compiled.mdd_levels(
            native.search_env(compiled, env, agent), agent, goal, s, stay, cost, vset, eset,
            cmax, cons.rest,
        )  # fmt: skip
        cache[cost] = found
        return found

    h = env.h[agent]
    fwd: list[set[int]] = [{s}]
    for t in range(1, cost + 1):
        nxt: set[int] = set()
        check = t <= cmax
        base = t * N
        for c in fwd[-1]:
            if not stay and c == goal:
                continue  # a disappearing agent's path ends at its first arrival
            for nc in moves[c]:
                hn = h[nc]
                if hn < 0 or t + hn > cost or nc in nxt:
                    continue
                if not stay and nc == goal and t < cost:
                    continue
                if check and ((base + nc) in vset or (nc != c and ((base + c) * N + nc) in eset)):
                    continue
                if rest:
                    r0 = rest.get(nc)
                    if r0 is not None and t >= r0:
                        continue
                nxt.add(nc)
        if not nxt:
            cache[cost] = None
            return None
        fwd.append(nxt)
    if goal not in fwd[cost]:
        cache[cost] = None
        return None
    levels: list[list[int]] = [[] for _ in range(cost + 1)]
    keep = {goal}
    levels[cost] = [goal]
    for t in range(cost - 1, -1, -1):
        cur: set[int] = set()
        t1 = t + 1
        check = t1 <= cmax
        base = t1 * N
        for c in fwd[t]:
            if not stay and c == goal:
                continue
            for nc in moves[c]:
                if nc not in keep:
                    continue
                # fwd already excluded vertex and rest conflicts of nc at t + 1
                if check and nc != c and ((base + c) * N + nc) in eset:
                    continue
                cur.add(c)
                break
        keep = cur
        levels[t] = sorted(cur)
    cache[cost] = levels
    return levels


def cardinal_for(
    env: Env,
    agent: int,
    path: Sequence[int],
    cons: Constraints,
    conflict: Conflict,
) -> bool:
    """True if constraining ``agent`` on ``conflict`` must lengthen its path.

    ``path`` must be a shortest path for ``cons`` (CBS) or the test is on the MDD of its
    own cost (ECBS, where it is a heuristic). A resting agent in a target conflict always
    pays (it must arrive after the conflict); the other agent pays if no path of its cost
    avoids the cell from the conflict on (the target-reasoning split).
    """
    t, kind, a, _, x, y = conflict
    if kind == TARGET and agent == a:
        return True
    cost = len(path) - 1
    if t > cost:
        return True
    if kind == TARGET:
        # target reasoning bars the cell from t on: does every path of this cost use it?
        key = ("avoid", x, t, cost)
        cache = cons._mdd
        hit = cache.get(key)
        if hit is None:
            hit = cache[key] = mdd_levels(env, agent, cons.with_rest(x, t), cost) is None
        return bool(hit)
    levels = mdd_levels(env, agent, cons, cost)
    if levels is None:
        return False
    if kind == EDGE:
        u, v = (x, y) if agent == a else (y, x)
        return levels[t] == [v] and levels[t - 1] == [u]
    return levels[t] == [x]


PerAgent = Sequence | Mapping
"""Per-agent values: a list over all agents, or a ``{agent: value}`` dict."""


def classify(
    env: Env,
    paths: PerAgent,
    cons: PerAgent,
    conflict: Conflict,
) -> int:
    """``CARDINAL``, ``SEMI_CARDINAL`` or ``NON_CARDINAL`` for one conflict."""
    a, b = conflict[2], conflict[3]
    ca = cardinal_for(env, a, paths[a], cons[a], conflict)
    cb = cardinal_for(env, b, paths[b], cons[b], conflict)
    return int(ca) + int(cb)


def classify_all(
    env: Env,
    paths: PerAgent,
    cons: PerAgent,
    conflicts: list[Conflict],
    prio: dict[Conflict, int],
) -> None:
    """``prio[c] = classify(env, paths, cons, c)`` for each of ``conflicts`` not in ``prio``.

    With the compiled core the loop and the cached MDDs' tests run there; a missing MDD is
    built by :func:`cardinal_for`, so the classes are the same.
    """
    compiled = native.core()
    if compiled is not None:

        def slow(agent: int, conflict: Conflict) -> bool:
            return cardinal_for(env, agent, paths[agent], cons[agent], conflict)

        compiled.classify_into(prio, conflicts, paths, cons, slow)
        return
    for c in conflicts:
        if c not in prio:
            prio[c] = classify(env, paths, cons, c)


def min_vertex_cover(edges: set[tuple[int, int]], exact_limit: int = 24) -> int:
    """Size of a minimum vertex cover of a graph given by its edges.

    Exact (branching on a vertex of maximum degree, per connected component) for
    components of up to ``exact_limit`` edges; larger components count a maximal
    matching instead, which is a lower bound, so the CG heuristic stays admissible.
    """
    compiled = native.core()
    if compiled is not None and exact_limit < 64:  # its components fit 64-bit masks
        size: int = compiled.min_vertex_cover(list(edges), exact_limit)
        return size
    adj: dict[int, set[int]] = {}
    for u, v in edges:
        if u == v:
            continue
        adj.setdefault(u, set()).add(v)
        adj.setdefault(v, set()).add(u)
    total = 0
    seen: set[int] = set()
    for root in list(adj):
        if root in seen:
            continue
        comp = {root}
        stack = [root]
        while stack:
            u = stack.pop()
            for v in adj[u]:
                if v not in comp:
                    comp.add(v)
                    stack.append(v)
        seen |= comp
        sub = {u: set(adj[u]) for u in comp}
        m = sum(len(s) for s in sub.values()) // 2
        if m <= exact_limit:
            total += _mvc_exact(sub, len(comp))
        else:
            total += _matching_size(sub)
    return total


def _mvc_exact(adj: dict[int, set[int]], best: int) -> int:
    """Minimum vertex cover size by branching (``best``: an upper bound)."""
    adj = {u: set(vs) for u, vs in adj.items() if vs}
    if not adj:
        return 0
    u = max(adj, key=lambda k: (len(adj[k]), -k))
    if len(adj[u]) == 1:  # all degrees <= 1: a matching
        return sum(len(vs) for vs in adj.values()) // 2
    # Branch 1: u in the cover.
    a = _remove(adj, [u])
    r1 = 1 + _mvc_exact(a, best - 1)
    best = min(best, r1)
    # Branch 2: all neighbours of u in the cover.
    nb = list(adj[u])
    if len(nb) < best:
        r2 = len(nb) + _mvc_exact(_remove(adj, nb), best - len(nb))
        best = min(best, r2)
    return best


def _remove(adj: dict[int, set[int]], gone: list[int]) -> dict[int, set[int]]:
    out = {}
    g = set(gone)
    for u, vs in adj.items():
        if u in g:
            continue
        rest = vs - g
        if rest:
            out[u] = rest
    return out


def _matching_size(adj: dict[int, set[int]]) -> int:
    matched: set[int] = set()
    size = 0
    for u in sorted(adj):
        if u in matched:
            continue
        for v in sorted(adj[u]):
            if v not in matched:
                matched.update((u, v))
                size += 1
                break
    return size


def dependent(
    env: Env,
    a: int,
    levels_a: list[list[int]],
    cons_a: Constraints,
    b: int,
    levels_b: list[list[int]],
    cons_b: Constraints,
) -> bool:
    """True if every pair of paths from the two MDDs conflicts (the DG test of
    Li et al. 2019): then the pair costs at least one more than its two paths.

    Merges the MDDs level by level, keeping the joint states reachable without a vertex
    or swap conflict. After its last level an agent rests on its goal (``stay``) or has
    left (``disappear``).
    """
    compiled = native.core()
    if compiled is not None and native.fits(env):
        answer: bool = compiled.dependent(
            native.search_env(compiled, env, a), levels_a, cons_a.edge, env.goals[a],
            levels_b, cons_b.edge, env.goals[b], env.stay,
        )  # fmt: skip
        return answer
    N = env.cells
    moves = env.moves
    stay = env.stay
    ta, tb = len(levels_a) - 1, len(levels_b) - 1
    ga, gb = env.goals[a], env.goals[b]
    sets_a = [set(lv) for lv in levels_a]
    sets_b = [set(lv) for lv in levels_b]
    ea, eb = cons_a.edge, cons_b.edge
    gone = -1

    def succ(c: int, t: int, last: int, sets: list[set[int]], goal: int, eset: object) -> list[int]:
        # cells at t + 1 reachable from c at t inside the MDD
        if t + 1 > last:
            return [goal] if stay else [gone]
        lv = sets[t + 1]
        out = []
        for nc in moves[c]:
            if nc in lv and (nc == c or ((t + 1) * N + c) * N + nc not in eset):  # type: ignore[operator]
                out.append(nc)
        return out

    frontier = {(levels_a[0][0], levels_b[0][0])}
    for t in range(max(ta, tb)):
        nxt: set[tuple[int, int]] = set()
        for ca, cb in frontier:
            if ca == gone or cb == gone:
                return False  # one agent has left: nothing can conflict any more
            na = succ(ca, t, ta, sets_a, ga, ea)
            nb = succ(cb, t, tb, sets_b, gb, eb)
            for x in na:
                for y in nb:
                    if x == y and x != gone:
                        continue
                    if x == cb and y == ca and x != ca:
                        continue
                    nxt.add((x, y))
        if not nxt:
            return True
        frontier = nxt
    return False


def min_weighted_vertex_cover(weights: dict[tuple[int, int], int], exact_limit: int = 10) -> int:
    """Minimum total of non-negative integers ``x`` with ``x[u] + x[v] >= w`` on every edge.

    The edge-weighted vertex cover of the WDG heuristic (Li et al. 2019). Exact by
    branch and bound for components of up to ``exact_limit`` vertices; larger
    components count a greedy weighted matching, a lower bound.
    """
    compiled = native.core()
    if compiled is not None:
        total: int = compiled.min_weighted_vertex_cover(list(weights.items()), exact_limit)
        return total
    adj: dict[int, dict[int, int]] = {}
    for (u, v), wt in weights.items():
        if wt <= 0 or u == v:
            continue
        adj.setdefault(u, {})[v] = max(wt, adj.get(u, {}).get(v, 0))
        adj.setdefault(v, {})[u] = max(wt, adj.get(v, {}).get(u, 0))
    total = 0
    seen: set[int] = set()
    for root in sorted(adj):
        if root in seen:
            continue
        comp = [root]
        seen.add(root)
        k = 0
        while k < len(comp):
            for v in adj[comp[k]]:
                if v not in seen:
                    seen.add(v)
                    comp.append(v)
            k += 1
        edges = {(u, v): wt for u in comp for v, wt in adj[u].items() if u < v}
        if len(comp) <= exact_limit:
            total += _wvc_exact(sorted(comp), edges)
        else:
            total += _weighted_matching(edges)
    return total


def _wvc_exact(verts: list[int], edges: dict[tuple[int, int], int]) -> int:
    if len(edges) == 1:
        return next(iter(edges.values()))
    order = sorted(verts, key=lambda v: -sum(wt for e, wt in edges.items() if v in e))
    nbr: dict[int, list[tuple[int, int]]] = {v: [] for v in verts}
    for (u, v), wt in edges.items():
        nbr[u].append((v, wt))
        nbr[v].append((u, wt))
    pos = {v: i for i, v in enumerate(order)}
    best = [sum(max((wt for _, wt in nbr[v]), default=0) for v in verts)]
    x: dict[int, int] = {}

    def rec(i: int, acc: int) -> None:
        if acc >= best[0]:
            return
        if i == len(order):
            best[0] = acc
            return
        v = order[i]
        # smallest value that satisfies edges to already-assigned neighbours
        need = 0
        top = 0
        for u, wt in nbr[v]:
            top = max(top, wt)
            if pos[u] < i:
                need = max(need, wt - x[u])
        for val in range(need, top + 1):
            x[v] = val
            rec(i + 1, acc + val)
        del x[v]

    rec(0, 0)
    return best[0]


def _weighted_matching(edges: dict[tuple[int, int], int]) -> int:
    used: set[int] = set()
    total = 0
    for (u, v), wt in sorted(edges.items(), key=lambda e: -e[1]):
        if u not in used and v not in used:
            used.update((u, v))
            total += wt
    return total
