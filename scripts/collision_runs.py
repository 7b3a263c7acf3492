"""How often each solver's robots were blocked, and whether they kept trying the same move.

Usage::

    python scripts/collision_runs.py runs/single-replanning runs/single-g2rl
    python scripts/collision_runs.py --quick   # seconds: a one-run results directory of its own

Reads ``agents.parquet`` of each results directory (the ``actions`` the simulator executed and
the ``intended`` ones the policy chose) and prints, per solver and scenario (and over all the
scenarios of the directory, ``(all)``): steps, idle
choices, collisions (a chosen move that was rolled back) per step, and the share of collisions
that belong to a run of at least ``--long`` consecutive collisions: a robot retrying a blocked
move step after step (a greedy policy whose state does not change repeats its action).
"""

from __future__ import annotations

import argparse
import tempfile
from pathlib import Path

import numpy as np
import pandas as pd
from _quick import tiny_results

from mapfbench.grid import IDLE
from mapfbench.metrics import decode_actions

__all__ = ["collision_runs", "main", "print_table", "summarize_dir"]


def collision_runs(executed: np.ndarray, intended: np.ndarray) -> list[int]:
    """Lengths of the runs of consecutive collisions (``intended`` move not ``executed``).

    ``executed`` may be shorter: the results keep no trailing idle steps, so it is padded
    with Idle to the length of ``intended``."""
    done = np.full(len(intended), IDLE, dtype=np.int8)
    done[: len(executed)] = executed[: len(intended)]
    hit = done != np.asarray(intended)
    if not hit.any():
        return []
    edges = np.diff(np.concatenate([[0], hit.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)
    return (ends - starts).tolist()


def summarize_dir(path: Path, long: int) -> pd.DataFrame:
    """One row per (solver, scenario) of a results directory, and one per solver over all."""
    agents = pd.read_parquet(path / "agents.parquet")
    if "intended" not in agents.columns:
        raise SystemExit(f"{path / 'agents.parquet'}: no 'intended' column (chosen actions)")
    counts = []
    for (solver, scenario), group in agents.groupby(["solver", "scenario"], sort=True):
        steps = idle = collisions = in_long = 0
        for executed, intended in zip(group["actions"], group["intended"], strict=True):
            done, chosen = decode_actions(executed), decode_actions(intended)
            runs = collision_runs(done, chosen)
            steps += len(chosen)
            idle += int(np.count_nonzero(chosen == IDLE))
            collisions += sum(runs)
            in_long += sum(r for r in runs if r >= long)
        counted = int(group["collisions"].sum())
        if collisions != counted:
            raise SystemExit(
                f"{path}: {solver} / {scenario}: {collisions} collisions from the actions, "
                f"{counted} in the 'collisions' column"
            )
        counts.append((solver, scenario, steps, idle, collisions, in_long))
    raw = pd.DataFrame(counts, columns=["solver", "scenario", "steps", "idle", "hit", "long"])
    whole = raw.groupby("solver", as_index=False)[["steps", "idle", "hit", "long"]].sum()
    raw = pd.concat([raw, whole.assign(scenario="(all)")], ignore_index=True)
    raw = raw.sort_values(["solver", "scenario"], ignore_index=True)
    per_step, per_hit = raw["steps"].clip(lower=1), raw["hit"].clip(lower=1)
    return pd.DataFrame(
        {
            "solver": raw["solver"],
            "scenario": raw["scenario"],
            "steps": raw["steps"],
            "idle %": (100 * raw["idle"] / per_step).round(1),
            "collisions %": (100 * raw["hit"] / per_step).round(1),
            f"in runs >= {long} %": (100 * raw["long"] / per_hit).round(1),
        }
    )


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("dirs", nargs="*", type=Path, help="results directories")
    parser.add_argument("--long", type=int, default=10, help="a long run has this many")
    parser.add_argument("--quick", action="store_true", help="on a tiny run of its own (CI)")
    args = parser.parse_args(argv)
    if args.quick:
        with tempfile.TemporaryDirectory() as tmp:
            print_table([tiny_results(Path(tmp) / "results", ["global-replanning"])], args.long)
        return
    if not args.dirs:
        parser.error("give one or more results directories, or --quick")
    print_table(args.dirs, args.long)


def print_table(dirs: list[Path], long: int) -> None:
    """The markdown table of :func:`summarize_dir` over ``dirs``."""
    table = pd.concat([summarize_dir(d, long) for d in dirs], ignore_index=True)
    cols = list(table.columns)
    print("| " + " | ".join(cols) + " |")
    print("|" + "---|" * len(cols))
    for row in table.itertuples(index=False):
        print("| " + " | ".join(str(v) for v in row) + " |")


if __name__ == "__main__":
    main()
