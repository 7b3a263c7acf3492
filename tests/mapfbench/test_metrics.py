"""Metrics (docs/semantics.md) on hand-computed examples, and the run-length action strings."""

from __future__ import annotations

import math

import numpy as np
import pytest

from mapfbench.grid import Grid
from mapfbench.metrics import (
    agent_metrics,
    decode_actions,
    encode_actions,
    replay_actions,
    run_metrics,
)
from mapfbench.outcome import Outcome
from mapfbench.problem import Problem


def test_encode_uses_mapf_tracker_letters_and_counts():
    assert encode_actions([3, 3, 3, 0, 0, 4]) == "3r2uw"
    assert encode_actions([]) == ""


def test_decode_inverts_encode():
    rng = np.random.default_rng(1)
    acts = rng.integers(0, 5, size=200)
    assert np.array_equal(decode_actions(encode_actions(acts)), acts)


def test_decode_rejects_garbage():
    with pytest.raises(ValueError, match="character 2"):
        decode_actions("3rx")


def test_replay_follows_the_moves():
    cells = replay_actions((2, 2), decode_actions("2ru"))
    assert cells.tolist() == [[2, 2], [2, 3], [2, 4], [1, 4]]


def _corridor_problem() -> Problem:
    # 3x6 map with a wall that forces a detour: start (0,0), goal (0,4); Manhattan 4, L = 8
    blocked = np.zeros((3, 6), dtype=bool)
    blocked[0:2, 2] = True
    return Problem(
        Grid(blocked),
        starts=[(0, 0), (2, 5)],
        goals=[(0, 4), (2, 0)],
        max_steps=20,
    )


def _outcome(reached, arrival_step, collisions, executed, intended=None, failed=None):
    executed = np.asarray(executed, dtype=np.int8)
    return Outcome(
        steps=executed.shape[1],
        reached=np.array(reached),
        arrival_step=np.array(arrival_step),
        collisions=np.array(collisions),
        failed=np.zeros(len(reached), dtype=bool) if failed is None else np.array(failed),
        executed=executed,
        intended=executed if intended is None else np.asarray(intended, dtype=np.int8),
    )


def test_moving_cost_and_detour_by_hand():
    p = _corridor_problem()
    # agent 0 arrives at step 10 (2 waits on the shortest 8-step path); agent 1 fails
    acts = np.full((2, 12), 4, dtype=np.int8)
    acts[0, :10] = [1, 1, 4, 3, 3, 4, 3, 3, 0, 0]
    rows = agent_metrics(p, _outcome([True, False], [10, -1], [1, 0], acts))
    a0, a1 = rows
    assert a0["steps"] == 10 and a0["manhattan"] == 4 and a0["shortest_length"] == 8
    assert a0["moving_cost"] == pytest.approx(10 / 4)
    assert a0["detour_pct"] == pytest.approx((10 - 8) / 8 * 100)
    assert a0["actions"] == "2dw2rw2r2u"
    assert a1["steps"] is None and math.isnan(a1["moving_cost"]) and math.isnan(a1["detour_pct"])


def test_flowtime_charges_a_failed_agent_max_steps():
    p = _corridor_problem()
    outcome = _outcome([True, False], [10, -1], [0, 3], np.full((2, 20), 4))
    run = run_metrics(p, outcome)
    assert run["success"] is False
    assert run["flowtime"] == 10 + 20
    assert run["makespan"] == 20
    assert run["moving_cost_mean"] == pytest.approx(2.5)
    assert run["collisions"] == 3
    assert run["reached_count"] == 1


def test_success_when_all_arrive():
    p = _corridor_problem()
    run = run_metrics(p, _outcome([True, True], [8, 5], [0, 0], np.full((2, 8), 4)))
    assert run["success"] is True and run["flowtime"] == 13 and run["makespan"] == 8


def test_intended_and_executed_strings_stop_at_the_last_move():
    p = _corridor_problem()
    # agent 1 wanted to go left twice, was blocked once, then was given Idle to the end
    executed = np.array([[1, 4, 4, 4], [4, 2, 4, 4]])
    intended = np.array([[1, 4, 4, 4], [2, 2, 4, 4]])
    rows = agent_metrics(p, _outcome([False, False], [-1, -1], [0, 1], executed, intended))
    assert [r["actions"] for r in rows] == ["d", "wl"]
    assert [r["intended"] for r in rows] == ["d", "2l"]
    assert list(rows[0])[-2:] == ["actions", "intended"]  # the parquet column order


def test_run_metrics_agree_with_the_agent_rows():
    p = Problem(
        Grid(np.zeros((4, 4), dtype=bool)),
        starts=[(0, 0), (3, 3), (1, 1), (2, 0)],
        goals=[(0, 3), (3, 0), (1, 1), (2, 2)],
        max_steps=12,
    )
    # agent 2 starts on its goal (Manhattan 0: no moving cost), agent 3 never arrives
    outcome = _outcome([True, True, True, False], [5, 3, 0, -1], [2, 0, 0, 1], np.full((4, 6), 4))
    rows = agent_metrics(p, outcome)
    run = run_metrics(p, outcome)
    assert [r["moving_cost"] for r in rows[:2]] == [5 / 3, 1.0]
    assert math.isnan(rows[2]["moving_cost"]) and math.isnan(rows[2]["detour_pct"])
    assert rows[0]["detour_pct"] == pytest.approx((5 - 3) / 3 * 100)
    assert run["moving_cost_mean"] == np.mean([5 / 3, 1.0])
    assert run["detour_pct_mean"] == np.mean([(5 - 3) / 3 * 100, 0.0])
    assert run["flowtime"] == 5 + 3 + 0 + 12 and run["makespan"] == 12
    assert run["reached_count"] == 3 and run["reached_frac"] == 0.75
    assert run["collisions"] == 3 and run["success"] is False
