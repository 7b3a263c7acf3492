"""Per-agent and per-run metrics of DESIGN §5 (paper section "Performance Metrics")."""

from __future__ import annotations

import math
import re
from typing import Any

import numpy as np

from mapfbench.actions import ACTION_LETTERS, IDLE, MOVES
from mapfbench.formats import four_connected_lengths
from mapfbench.problem import Problem

__all__ = [
    "agent_metrics",
    "decode_actions",
    "encode_actions",
    "replay_actions",
    "run_metrics",
]

_RLE = re.compile(rf"(\d*)([{ACTION_LETTERS}])")


def encode_actions(actions: np.ndarray | list[int]) -> str:
    """Run-length encode actions in the MAPF Tracker convention, e.g. ``[3, 3, 3, 0, 0, 4]`` ->
    ``"3r2uw"`` (a count of 1 is left out)."""
    out: list[str] = []
    seq = [int(a) for a in actions]
    i = 0
    while i < len(seq):
        j = i
        while j < len(seq) and seq[j] == seq[i]:
            j += 1
        n = j - i
        out.append((str(n) if n > 1 else "") + ACTION_LETTERS[seq[i]])
        i = j
    return "".join(out)


def decode_actions(text: str) -> np.ndarray:
    """Inverse of :func:`encode_actions`.

    Raises
    ------
    ValueError
        If ``text`` is not a valid run-length action string.
    """
    pos = 0
    out: list[int] = []
    for m in _RLE.finditer(text):
        if m.start() != pos:
            break
        n = int(m.group(1)) if m.group(1) else 1
        out.extend([ACTION_LETTERS.index(m.group(2))] * n)
        pos = m.end()
    if pos != len(text):
        raise ValueError(f"not a run-length action string: {text!r} (at character {pos})")
    return np.asarray(out, dtype=np.int8)


def replay_actions(start: tuple[int, int], actions: np.ndarray) -> np.ndarray:
    """Cells visited from ``start`` by ``actions``, shape (len(actions) + 1, 2)."""
    steps = MOVES[np.asarray(actions, dtype=np.int64)]
    return np.vstack([np.asarray(start)[None, :], np.asarray(start) + np.cumsum(steps, axis=0)])


def agent_metrics(
    problem: Problem,
    reached: np.ndarray,
    arrival_step: np.ndarray,
    collisions: np.ndarray,
    actions: np.ndarray,
    failed: np.ndarray | None = None,
    shortest: np.ndarray | None = None,
) -> list[dict[str, Any]]:
    """One record per agent (DESIGN §5).

    Parameters
    ----------
    problem : Problem
    reached, arrival_step, collisions : numpy.ndarray, shape (n,)
        Final simulator state.
    actions : numpy.ndarray, shape (n, T)
        Executed actions per step; each agent's string is trimmed at its arrival (or at the
        last step it moved, for agents that never arrived).
    failed : numpy.ndarray of bool, optional
    shortest : numpy.ndarray, optional
        4-connected shortest path lengths L on the static map; computed when omitted.

    Returns
    -------
    list of dict
        ``steps`` N_s is the arrival step (time steps until arrival, waits included);
        ``moving_cost`` = N_s / Manhattan(start, goal) and ``detour_pct`` = (N_s - L) / L x 100
        for agents that reached their goal, NaN otherwise (and NaN where the denominator is 0).
    """
    n = problem.num_agents
    if shortest is None:
        shortest = four_connected_lengths(problem.grid, problem.starts, problem.goals)
    manhattan = problem.manhattan()
    failed = np.zeros(n, dtype=bool) if failed is None else failed
    rows = []
    for i in range(n):
        ok = bool(reached[i])
        steps = int(arrival_step[i]) if ok else None
        acts = actions[i]
        if ok and problem.at_goal == "disappear":
            acts = acts[: int(arrival_step[i])]
        else:
            moved = np.nonzero(acts != IDLE)[0]
            acts = acts[: int(moved[-1]) + 1] if len(moved) else acts[:0]
        m = int(manhattan[i])
        L = int(shortest[i])
        rows.append(
            {
                "agent": i,
                "start_row": int(problem.starts[i, 0]),
                "start_col": int(problem.starts[i, 1]),
                "goal_row": int(problem.goals[i, 0]),
                "goal_col": int(problem.goals[i, 1]),
                "reached": ok,
                "failed": bool(failed[i]),
                "arrival_step": steps,
                "steps": steps,
                "manhattan": m,
                "shortest_length": L,
                "moving_cost": steps / m if steps is not None and m > 0 else math.nan,
                "detour_pct": (steps - L) / L * 100.0 if steps is not None and L > 0 else math.nan,
                "collisions": int(collisions[i]),
                "actions": encode_actions(acts),
            }
        )
    return rows


def run_metrics(problem: Problem, agents: list[dict[str, Any]]) -> dict[str, Any]:
    """Per-run aggregates (DESIGN §5).

    ``success``: every agent reached its goal within ``max_steps``. ``flowtime``: sum of arrival
    steps, a failed agent charged ``max_steps`` (as the paper does). ``makespan``: the largest
    arrival step (``max_steps`` if any failed). Means over agents that reached their goal.
    """
    n = len(agents)
    reached = [a for a in agents if a["reached"]]
    cap = problem.max_steps
    arrivals = [a["arrival_step"] if a["reached"] else cap for a in agents]
    mc = [a["moving_cost"] for a in reached if not math.isnan(a["moving_cost"])]
    dp = [a["detour_pct"] for a in reached if not math.isnan(a["detour_pct"])]
    return {
        "success": n > 0 and len(reached) == n,
        "reached_count": len(reached),
        "reached_frac": len(reached) / n if n else math.nan,
        "flowtime": int(sum(arrivals)),
        "makespan": int(max(arrivals)) if arrivals else 0,
        "moving_cost_mean": float(np.mean(mc)) if mc else math.nan,
        "detour_pct_mean": float(np.mean(dp)) if dp else math.nan,
        "collisions": int(sum(a["collisions"] for a in agents)),
    }
