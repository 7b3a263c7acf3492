"""Result sets: one or more results directories opened together for report, compare, paired."""

from __future__ import annotations

import re
import tomllib
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, TypeAlias

import numpy as np
import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from mapfbench.results import (
    AGENTS_FILE,
    RUN_KEY,
    RUNS_FILE,
    ResultsError,
    read_metadata,
    read_results,
)

__all__ = [
    "NOT_APPLICABLE",
    "ResultSet",
    "Results",
    "Source",
    "applicable",
    "cannot_read",
    "directory_metadata",
    "load_results",
    "natural_key",
    "read_directory",
    "run_agents",
    "scenario_rank",
    "success_values",
]

NOT_APPLICABLE = "not_applicable"
"""The status of a run the solver cannot make (a planner facing dynamic obstacles): every
analysis leaves such runs out."""


@dataclass(frozen=True)
class Source:
    """One results directory of a result set."""

    path: Path
    runs: int
    metadata: dict[str, Any]
    renamed: dict[str, str] = field(default_factory=dict)
    """Solver labels shown under another name (``label@tag``) to keep directories apart."""


@dataclass(frozen=True)
class ResultSet:
    """Runs and agents of one or more results directories, combined."""

    runs: pd.DataFrame
    agents: pd.DataFrame
    sources: tuple[Source, ...] = ()


Results: TypeAlias = str | Path | Sequence[str | Path] | ResultSet
"""What the analysis functions accept: a results directory, several, or a :class:`ResultSet`."""


def directory_metadata(directory: str | Path) -> dict[str, Any]:
    """The provenance of a results directory's ``runs.parquet`` (``{}`` when there is none
    yet, as for an interrupted run that left only parts)."""
    path = Path(directory) / RUNS_FILE
    return read_metadata(path) if path.exists() else {}


def cannot_read(where: str, exc: BaseException) -> str:
    """The message for results that exist but do not read (a damaged Parquet file).

    Examples
    --------
    >>> cannot_read("results/a", OSError("bad magic"))
    'results/a: cannot read results: OSError: bad magic'
    """
    return f"{where}: cannot read results: {type(exc).__name__}: {exc}"


def read_directory(directory: str | Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(runs, agents)`` of one results directory that has something to analyse.

    Raises
    ------
    FileNotFoundError
        If the directory holds no results.
    mapfbench.results.ResultsError
        If a file does not read (see :func:`mapfbench.results.read_results`), if
        ``runs.parquet`` has no ``agents.parquet`` beside it (the runner always writes both),
        or if it holds no runs.
    """
    d = Path(directory)
    try:
        runs, agents = read_results(d)
    except ResultsError:
        if _row_count(d / RUNS_FILE) == 0:  # an empty table lacks columns: say what it is
            raise ResultsError(f"{d}: no runs in {RUNS_FILE} (zero rows)") from None
        raise
    if (d / RUNS_FILE).exists() and not (d / AGENTS_FILE).exists():
        raise ResultsError(
            f"{d}: {RUNS_FILE} without {AGENTS_FILE} beside it (copy both files of a results "
            "directory)"
        )
    if runs.empty:
        raise ResultsError(f"{d}: no runs in {RUNS_FILE} (zero rows)")
    return runs, agents


def _row_count(path: Path) -> int | None:
    """Rows of a Parquet file by its footer (None where it does not read)."""
    try:
        return int(pq.read_metadata(path).num_rows)
    except (OSError, ValueError, pa.ArrowException):
        return None


def load_results(directories: Results) -> ResultSet:
    """Read and combine results directories (for example a baseline and a new solver's run).

    Runs of different directories sit side by side. Where two directories hold the same run
    (scenario, instance, solver), that solver's label gets the directory as a suffix in each
    of them (``astar@old``, ``astar@new``; the position ``@1``, ``@2`` where names repeat),
    so both stay in the results as separate solvers. Runs are sorted by scenario (see
    :func:`scenario_rank`), instance and solver. A :class:`ResultSet` is returned as is.

    Raises
    ------
    FileNotFoundError
        If no directory is given or a directory holds no results.
    mapfbench.results.ResultsError
        If a directory's results do not read, lack ``agents.parquet`` or hold no runs
        (:func:`read_directory`).

    Examples
    --------
    >>> rs = load_results(["results/old", "results/new"])  # doctest: +SKIP
    >>> sorted(set(rs.runs["solver"]))  # doctest: +SKIP
    ['astar@new', 'astar@old', 'g2rl']
    """
    if isinstance(directories, ResultSet):
        return directories
    dirs = (
        [Path(directories)]
        if isinstance(directories, (str, Path))
        else list(map(Path, directories))
    )
    if not dirs:
        raise FileNotFoundError("no results directory given")
    loaded = [(d, *read_directory(d)) for d in dirs]
    renames = _clash_labels(dirs, [runs for _, runs, _ in loaded])
    runs_out, agents_out, sources = [], [], []
    for (d, runs, agents), renamed in zip(loaded, renames, strict=True):
        if renamed:
            runs = runs.assign(solver=runs["solver"].replace(renamed))
            if not agents.empty:
                agents = agents.assign(solver=agents["solver"].replace(renamed))
        sources.append(Source(d, len(runs), directory_metadata(d), renamed))
        runs_out.append(runs)
        agents_out.append(agents)
    runs_all = _concat(runs_out)
    if not runs_all.empty and "scenario" in runs_all:
        rank = scenario_rank(runs_all["scenario"], sources)
        runs_all = (
            runs_all.assign(_rank=runs_all["scenario"].map(rank))
            .sort_values(["_rank", "instance", "solver"], kind="stable")
            .drop(columns="_rank")
            .reset_index(drop=True)
        )
    return ResultSet(runs_all, _concat(agents_out), tuple(sources))


def _clash_labels(dirs: Sequence[Path], runs: Sequence[pd.DataFrame]) -> list[dict[str, str]]:
    """Per directory, the solver labels to rename: those of a run another directory also
    holds, suffixed with the directory's name (its position where names repeat)."""
    names = [d.name or str(d) for d in dirs]
    tags = names if len(set(names)) == len(names) else [str(i + 1) for i in range(len(dirs))]
    owners: dict[tuple[Any, ...], list[int]] = {}
    for k, frame in enumerate(runs):
        if frame.empty:
            continue
        for key in zip(*(frame[c] for c in RUN_KEY), strict=True):
            owners.setdefault(tuple(key), []).append(k)
    clash = {str(key[2]) for key, ks in owners.items() if len(ks) > 1}
    out = []
    for tag, frame in zip(tags, runs, strict=True):
        present = set(map(str, frame["solver"])) if not frame.empty else set()
        out.append({s: f"{s}@{tag}" for s in sorted(clash & present)})
    return out


def _concat(frames: list[pd.DataFrame]) -> pd.DataFrame:
    frames = [f for f in frames if len(f.columns)]
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True, sort=False)


# -- scenario order ------------------------------------------------------------------------


def natural_key(text: str) -> list[Any]:
    """Sort key that reads digit runs as numbers.

    Examples
    --------
    >>> sorted(["x-100", "x-50", "x-9"], key=natural_key)
    ['x-9', 'x-50', 'x-100']
    """
    return [int(p) if p.isdigit() else p for p in re.split(r"(\d+)", text)]


def _suite_scenarios(meta: dict[str, Any]) -> list[str]:
    """Scenario names in the order of the suite file named in the provenance, if readable."""
    path = meta.get("suite_file")
    if not path:
        return []
    try:
        with open(path, "rb") as fh:
            data = tomllib.load(fh)
    except (OSError, tomllib.TOMLDecodeError):
        return []
    scen = data.get("scenario", [])
    return [str(s["name"]) for s in scen if isinstance(s, dict) and "name" in s]


def scenario_rank(scenarios: pd.Series, sources: Sequence[Source]) -> dict[str, int]:
    """Position of each scenario: suite-file order where the suite is at hand, then natural
    order (``x-50`` before ``x-100``): the order of the paper's tables, not the alphabet."""
    order: list[str] = []
    for src in sources:
        order += [s for s in _suite_scenarios(src.metadata) if s not in order]
    rest = sorted(set(map(str, scenarios)) - set(order), key=natural_key)
    return {s: i for i, s in enumerate([*order, *rest])}


# -- reading the tables --------------------------------------------------------------------


def applicable(runs: pd.DataFrame) -> pd.DataFrame:
    """The runs that count: all but :data:`NOT_APPLICABLE` ones (all, without a status)."""
    if "status" not in runs:
        return runs
    return runs[runs["status"] != NOT_APPLICABLE]


def run_agents(agents: pd.DataFrame, scenario: object, solver: object) -> pd.DataFrame:
    """The agent rows of one scenario x solver."""
    if agents.empty:
        return agents
    return agents[(agents["scenario"] == scenario) & (agents["solver"] == solver)]


def success_values(values: pd.Series) -> np.ndarray:
    """Success as 0.0 / 1.0; a missing value is a failure.

    Examples
    --------
    >>> success_values(pd.Series([True, None, False])).tolist()
    [1.0, 0.0, 0.0]
    """
    return values.astype(object).fillna(False).astype(bool).to_numpy(dtype=float)
