"""Tests of the constraint-tree frame (`treesearch`): root, loop, split, replanning, stats."""

from __future__ import annotations

import numpy as np
import pytest

from baselines.cbs import CBS
from baselines.conflicts import EDGE, TARGET, VERTEX, ConflictTable, pair_key
from baselines.constraints import Constraints
from baselines.ecbs import ECBS
from baselines.env import Env
from baselines.spacetime import Counters
from baselines.treesearch import (
    Root,
    Run,
    Tree,
    TreeSearch,
    kept_conflicts,
    plan_root,
    split,
)
from mapfbench.problem import Problem
from mapfbench.solvers import NoSolution
from tests.baselines.instances import grid_of, problem_of, soon

POCKET = [".....", "@@.@@"]


class _Node:
    def __init__(self, cost: int, conflicts: list, paths: list) -> None:
        self.cost = cost
        self.conflicts = conflicts
        self.paths = paths


class _ListTree(Tree[_Node]):
    """Pops prepared nodes in order; expanding one yields the next prepared kids."""

    def __init__(self, planner: _Toy, run: Run, root: Root) -> None:
        super().__init__(planner, run)
        self.open = [_Node(root.cost, root.conflicts, root.paths)]
        self.kids = list(planner.kids)
        run.stats["hl_generated"] = 1

    def pop(self) -> _Node | None:
        return self.open.pop(0) if self.open else None

    def expand(self, node: _Node) -> list[_Node] | None:
        return self.kids.pop(0) if self.kids else []

    def push_kids(self, node: _Node, kids: list[_Node]) -> None:
        self.stats["hl_generated"] += len(kids)
        self.open.extend(kids)

    def paths(self, node: _Node) -> list[tuple[int, ...]]:
        return node.paths

    def progress(self) -> str:
        return " (toy)"


class _Toy(TreeSearch):
    label = "Toy"
    extra_stats = ("extra",)

    def __init__(self, kids: list[list[_Node]] | None = None) -> None:
        self.kids = kids or []

    def tree(self, run: Run, root: Root) -> _ListTree:
        return _ListTree(self, run, root)


def _swap() -> Problem:
    """Two agents swap ends of a corridor with a side pocket."""
    return problem_of(POCKET, [(0, 0), (0, 4)], [(0, 4), (0, 0)], max_steps=20)


def test_root_plans_every_agent_alone_and_lists_their_conflicts():
    env = Env(_swap())
    cat = ConflictTable(env)
    root = plan_root(env, cat, 1.0, None, Counters())
    assert root.paths == [(0, 1, 2, 3, 4), (4, 3, 2, 1, 0)]
    assert root.fmins == [4, 4] and root.cost == 8
    assert root.conflicts == cat.all_conflicts() and root.conflicts
    assert all(len(c) == 0 for c in root.cons)
    assert cat.paths == root.paths


def test_root_names_the_agent_that_cannot_arrive_in_time():
    problem = problem_of(POCKET, [(0, 0), (1, 2)], [(0, 4), (0, 2)], max_steps=3)
    env = Env(problem)
    with pytest.raises(NoSolution, match="agent 0 cannot reach its goal within max_steps=3"):
        plan_root(env, ConflictTable(env), 1.0, None, Counters())


def test_frame_returns_the_first_conflict_free_node_and_fills_the_stats():
    problem = _swap()
    solved = _Node(9, [], [(0, 1, 2, 3, 4), (4, 3, 3, 2, 1, 0)])
    toy = _Toy([[_Node(8, [(2, VERTEX, 0, 1, 2, -1)], []), solved]])
    paths = toy.plan(problem, soon())
    assert paths[1] == [(0, 4), (0, 3), (0, 3), (0, 2), (0, 1), (0, 0)]
    stats = toy.stats()
    assert list(stats) == [
        "hl_expanded",
        "hl_generated",
        "ll_expanded",
        "ll_searches",
        "bypasses",
        "extra",
        "cost",
    ]
    # the root and the conflicting kid were expanded; the root's two searches counted
    assert stats["hl_expanded"] == 2 and stats["hl_generated"] == 3
    assert stats["cost"] == 9 and stats["ll_searches"] == 2 and stats["ll_expanded"] > 0


def test_frame_reports_an_exhausted_tree_and_a_passed_deadline():
    toy = _Toy()
    with pytest.raises(NoSolution, match="Toy exhausted its constraint tree: no plan within"):
        toy.plan(_swap(), soon())
    assert toy.stats()["hl_expanded"] == 1 and toy.stats()["ll_searches"] == 2
    with pytest.raises(TimeoutError, match=r"Toy passed the deadline after 0 expansions \(toy\)"):
        # a deadline already passed: the root is planned, the loop's first check fails
        _Toy().plan(_swap(), -1.0)


def test_frame_plans_no_agents_as_an_empty_plan():
    none = np.zeros((0, 2), dtype=np.int64)
    problem = Problem(grid_of(POCKET), none, none, 10)
    cbs = CBS()
    assert cbs.plan(problem, soon()) == [] and cbs.stats()["cost"] == 0


def test_replan_keeps_the_table_when_no_path_exists_and_indexes_a_new_one():
    env = Env(_swap())
    cat = ConflictTable(env)
    root = plan_root(env, cat, 1.0, None, Counters())
    tree = _ListTree(_Toy(), Run(env, cat, None, Counters(), {"hl_generated": 0}), root)
    start = env.starts[0]
    blocked = root.cons[0].with_vertex(env.cells, start, 0)  # may not even start
    assert tree.replan(root.paths, 0, blocked, 0) is None
    assert cat.paths == root.paths
    waiting = root.cons[0].with_vertex(env.cells, 1, 1)  # not in cell 1 at t = 1
    old, path, fmin = tree.replan(root.paths, 0, waiting, 4)
    assert old == root.paths[0] and path[1] != 1 and len(path) - 1 == fmin == 5
    assert cat.paths == [path, root.paths[1]]


def test_split_children_constrain_one_agent_each():
    env = Env(_swap())
    cons = [Constraints(g, env.cells) for g in env.goals]
    N = env.cells
    (a, ca), (b, cb) = split(env, cons, (2, VERTEX, 0, 1, 2, -1))
    assert (a, b) == (0, 1) and ca[0].vertex == {2 * N + 2} and cb[1].vertex == {2 * N + 2}
    (a, ca), (b, cb) = split(env, cons, (3, EDGE, 0, 1, 1, 2))
    assert ca[0].edge == {(3 * N + 1) * N + 2} and cb[1].edge == {(3 * N + 2) * N + 1}
    # target reasoning: the resting agent arrives later, or the other never enters
    (a, ca), (b, cb) = split(env, cons, (5, TARGET, 1, 0, 0, -1))
    assert a == 1 and ca[1].vertex == {5 * N + 0}
    assert b == 0 and cb[0].rest == {0: 5} and cb[1].max_len == 5 and set(cb) == {0, 1}
    # the passers (other agents in the cell from t on) are kept out of it in that child only
    cons = cons + cons  # four agents
    (a, ca), (b, cb) = split(env, cons, (5, TARGET, 1, 0, 0, -1), passers=[2, 3])
    assert set(ca) == {1} and set(cb) == {0, 1, 2, 3}
    assert cb[2].rest == {0: 5} == cb[3].rest and cons[2].rest != {0: 5}


def test_kept_conflicts_drop_the_replanned_agents_and_add_the_new_sorted():
    old = [(1, VERTEX, 0, 1, 3, -1), (2, VERTEX, 1, 2, 4, -1), (4, EDGE, 2, 3, 5, 6)]
    found = [(3, VERTEX, 1, 3, 7, -1), (0, EDGE, 3, 1, 8, 9)]
    assert kept_conflicts(old, 1, found) == [
        (0, EDGE, 3, 1, 8, 9),
        (3, VERTEX, 1, 3, 7, -1),
        (4, EDGE, 2, 3, 5, 6),
    ]
    assert pair_key((0, EDGE, 3, 1, 8, 9)) == (1, 3) == pair_key((0, VERTEX, 1, 3, 2, -1))


@pytest.mark.parametrize("solver", [CBS(), ECBS(w=1.2)])
def test_planners_report_the_same_counters_before_and_after_a_timeout(solver):
    # a deadline already passed: the root is planned, then the loop stops at once
    with pytest.raises(TimeoutError, match="passed the deadline after 0 expansions"):
        solver.plan(_swap(), -1.0)
    stats = solver.stats()
    assert stats["ll_searches"] == 2 and stats["hl_expanded"] == 0
    assert ("lb" in stats) == isinstance(solver, ECBS)
    if isinstance(solver, ECBS):
        assert stats["lb"] == 8  # the root's lower bound
