"""What the robots that did not arrive were doing at the end of their runs.

Usage::

    python scripts/stalled_robots.py results/multi-g2rl [--window 30]
    python scripts/stalled_robots.py --quick   # seconds: runs cut short, in a directory of its own

For every robot of a results directory that did not reach its goal, the last ``--window``
steps of its executed and chosen actions (``agents.parquet``) are classed as *pushing* (more
than 30% of them chosen moves that were rolled back), *stalled* (otherwise, the robot stayed
within 3 cells: waiting or oscillating) or *moving*. Prints the counts per solver and scenario,
with how many of those robots ended within 2 cells (Manhattan) of their goal and the median
distance they had left.
"""

from __future__ import annotations

import argparse
import collections
import tempfile
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd
from _quick import tiny_results

from mapfbench.grid import IDLE
from mapfbench.metrics import decode_actions, replay_actions
from mapfbench.report import load_results

__all__ = ["classify", "distance_left", "main", "stalled_table"]


def classify(
    start: tuple[int, int], executed: np.ndarray, chosen: np.ndarray, window: int = 30
) -> str:
    """``pushing``, ``stalled`` or ``moving`` over the last ``window`` steps of one robot.

    ``executed`` may be shorter than ``chosen`` (trailing idle steps are not stored).
    """
    done = np.full(len(chosen), IDLE, dtype=np.int8)
    done[: len(executed)] = executed
    tail = slice(max(0, len(chosen) - window), len(chosen))
    if len(chosen) and ((chosen[tail] != IDLE) & (done[tail] == IDLE)).mean() > 0.3:
        return "pushing"
    cells = {tuple(p) for p in replay_actions(start, done)[-window:]}
    return "stalled" if len(cells) <= 3 else "moving"


def distance_left(start: tuple[int, int], executed: np.ndarray, goal: tuple[int, int]) -> int:
    """Manhattan distance from where the executed actions leave the robot to its goal."""
    row, col = replay_actions(start, executed)[-1]
    return abs(int(row) - goal[0]) + abs(int(col) - goal[1])


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("results", nargs="*")
    parser.add_argument("--window", type=int, default=30)
    parser.add_argument("--quick", action="store_true", help="on tiny runs of its own (CI)")
    args = parser.parse_args(argv)
    if args.quick:  # a step limit of 6: the robots cannot arrive
        with tempfile.TemporaryDirectory() as tmp:
            out = tiny_results(Path(tmp) / "results", ["global-replanning"], max_steps=6)
            print(stalled_table([str(out)], args.window))
        return
    if not args.results:
        parser.error("give one or more results directories, or --quick")
    print(stalled_table(args.results, args.window))


def stalled_table(results: list[str], window: int) -> str:
    """The table the module doc describes, over the results directories ``results``."""
    agents = load_results(results).agents
    left = agents[~agents["reached"].astype(bool)]
    counts: dict[tuple[str, str], collections.Counter[str]] = collections.defaultdict(
        collections.Counter
    )
    records: list[dict[Any, Any]] = left.to_dict("records")
    left_over: dict[tuple[str, str], list[int]] = collections.defaultdict(list)
    for r in records:
        start = (int(r["start_row"]), int(r["start_col"]))
        executed = decode_actions(str(r["actions"]))
        kind = classify(start, executed, decode_actions(str(r["intended"])), window)
        d = distance_left(start, executed, (int(r["goal_row"]), int(r["goal_col"])))
        for key in ((str(r["solver"]), str(r["scenario"])), (str(r["solver"]), "(all)")):
            counts[key][kind] += 1
            left_over[key].append(d)
    rows = [
        {
            "solver": s,
            "scenario": sc,
            **{k: c[k] for k in ("stalled", "pushing", "moving")},
            "within_2": sum(d <= 2 for d in left_over[(s, sc)]),
            "median_left": float(np.median(left_over[(s, sc)])),
        }
        for (s, sc), c in sorted(counts.items())
    ]
    return pd.DataFrame(rows).to_string(index=False)


if __name__ == "__main__":
    main()
