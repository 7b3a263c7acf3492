"""Results on disk: runs.parquet and agents.parquet with provenance, written as runs finish."""

from __future__ import annotations

import json
import os
import platform
import sys
import time
from collections.abc import Iterable
from importlib.metadata import PackageNotFoundError, version
from pathlib import Path
from typing import Any

import pandas as pd
import pyarrow as pa
import pyarrow.parquet as pq

from mapfbench.errors import MapfbenchError

__all__ = [
    "AGENTS_FILE",
    "DYNAMIC_FILE",
    "RUNS_FILE",
    "RUN_KEY",
    "ResultWriter",
    "ResultsError",
    "directory_metadata",
    "done_keys",
    "has_results",
    "provenance",
    "read_metadata",
    "read_results",
]

RUNS_FILE = "runs.parquet"
AGENTS_FILE = "agents.parquet"
DYNAMIC_FILE = "dynamic.parquet"
PARTS_DIR = "parts"
RUN_KEY = ("scenario", "instance", "solver")
"""Columns that identify one run (one instance x solver)."""
METADATA_KEY = b"mapfbench"

TIMING_COLUMNS = frozenset({"plan_time_s", "step_time_ms_mean", "step_time_ms_max", "wall_time_s"})
"""Run columns measured by the clock: they differ from run to run of the same job."""


def is_timing(column: str) -> bool:
    """Whether a run column is a clock reading: a timing column, or a solver statistic in
    seconds (``stat_*_s``, e.g. LaCAM*'s ``stat_first_solution_s``).

    Examples
    --------
    >>> is_timing("wall_time_s"), is_timing("stat_first_solution_s"), is_timing("flowtime")
    (True, True, False)
    """
    return column in TIMING_COLUMNS or (column.startswith("stat_") and column.endswith("_s"))


def _dist_version(name: str) -> str | None:
    try:
        return version(name)
    except PackageNotFoundError:
        return None


def _cpu_name() -> str:
    try:
        with open("/proc/cpuinfo") as fh:
            for line in fh:
                if line.startswith("model name"):
                    return line.split(":", 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def provenance(**extra: Any) -> dict[str, Any]:
    """What produced a result set: versions, host, time, plus caller-given fields."""
    return {
        "mapfbench_version": _dist_version("mapfbench"),
        "python": sys.version.split()[0],
        "numpy": _dist_version("numpy"),
        "torch": _dist_version("torch"),
        "platform": platform.platform(),
        "host_cpu": _cpu_name(),
        "cpu_count": os.cpu_count(),
        "created": time.strftime("%Y-%m-%dT%H:%M:%SZ", time.gmtime()),
        **extra,
    }


def _write_table(df: pd.DataFrame, path: Path, meta: dict[str, Any]) -> None:
    table = pa.Table.from_pandas(df, preserve_index=False)
    merged = dict(table.schema.metadata or {})
    merged[METADATA_KEY] = json.dumps(meta, default=str).encode()
    table = table.replace_schema_metadata(merged)
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)  # atomic: a reader never sees half a file


class ResultsError(MapfbenchError, ValueError):
    """A results file that cannot be read, or that is not mapfbench's."""


def _unreadable(path: Path, exc: Exception) -> ResultsError:
    why = str(exc).strip().splitlines()[0] if str(exc).strip() else type(exc).__name__
    return ResultsError(f"{path}: not a readable Parquet file ({why})")


def read_metadata(path: str | Path) -> dict[str, Any]:
    """The provenance stored in a results Parquet file's schema metadata.

    Raises
    ------
    ResultsError
        If the file is not a readable Parquet file or its provenance is not JSON.
    """
    try:
        schema = pq.read_schema(path)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise _unreadable(Path(path), exc) from None
    raw = (schema.metadata or {}).get(METADATA_KEY)
    try:
        return json.loads(raw) if raw else {}
    except ValueError:
        raise ResultsError(f"{path}: its provenance metadata is not JSON") from None


def directory_metadata(directory: str | Path) -> dict[str, Any]:
    """The provenance of a results directory: its newest part's (an interrupted run), else
    its ``runs.parquet``'s.

    Empty when the directory holds no results or they carry no provenance.

    Raises
    ------
    ResultsError
        If that file is not a readable Parquet file or its provenance is not JSON.
    """
    d = Path(directory)
    parts = sorted((d / PARTS_DIR).glob("*-runs.parquet"))
    candidates = [*reversed(parts), *_existing(d / RUNS_FILE)]
    return read_metadata(candidates[0]) if candidates else {}


def _read_one(path: Path, key: Iterable[str]) -> pd.DataFrame:
    try:
        df = pd.read_parquet(path)
    except FileNotFoundError:
        raise
    except (OSError, ValueError, pa.ArrowException) as exc:
        raise _unreadable(path, exc) from None
    missing = [k for k in key if k not in df.columns]
    if len(df.columns) and missing:
        raise ResultsError(f"{path}: not mapfbench results (no column {missing[0]!r})")
    return df


def _read_many(paths: Iterable[Path], key: Iterable[str]) -> pd.DataFrame:
    key = tuple(key)
    frames = [_read_one(p, key) for p in paths]
    frames = [f for f in frames if len(f.columns)]
    if not frames:
        return pd.DataFrame()
    return pd.concat(frames, ignore_index=True, sort=False)


def _dedup(df: pd.DataFrame, key: list[str]) -> pd.DataFrame:
    """Last row per key, sorted by key, columns in a canonical order (the key first, the
    rest alphabetically), so results never depend on the order in which jobs finished."""
    if df.empty or not set(key) <= set(df.columns):
        return df
    df = df.drop_duplicates(subset=key, keep="last")
    df = df.sort_values(key, kind="stable").reset_index(drop=True)
    return df[[*key, *sorted(c for c in df.columns if c not in key)]]


def read_results(directory: str | Path) -> tuple[pd.DataFrame, pd.DataFrame]:
    """``(runs, agents)`` of a results directory, including parts of an interrupted run.

    Raises
    ------
    FileNotFoundError
        If the directory holds no results.
    ResultsError
        If a file is truncated, not Parquet, or lacks the columns that key a run.
    """
    d = Path(directory)
    if not has_results(d):
        raise FileNotFoundError(f"{d}: no {RUNS_FILE} (and no partial results) found")
    runs = _read_many(
        [*_existing(d / RUNS_FILE), *sorted((d / PARTS_DIR).glob("*-runs.parquet"))],
        [*RUN_KEY, "status"],
    )
    agents = _read_many(
        [*_existing(d / AGENTS_FILE), *sorted((d / PARTS_DIR).glob("*-agents.parquet"))],
        [*RUN_KEY, "agent"],
    )
    return _dedup(runs, list(RUN_KEY)), _dedup(agents, [*RUN_KEY, "agent"])


def _existing(p: Path) -> list[Path]:
    return [p] if p.exists() else []


def has_results(directory: str | Path) -> bool:
    d = Path(directory)
    return (d / RUNS_FILE).exists() or any((d / PARTS_DIR).glob("*-runs.parquet"))


def done_keys(directory: str | Path) -> set[tuple[str, int, str]]:
    """Keys ``(scenario, instance, solver)`` of the runs already in a results directory."""
    if not has_results(directory):
        return set()
    runs, _ = read_results(directory)
    if runs.empty:
        return set()
    return {
        (str(s), int(i), str(v))
        for s, i, v in zip(runs["scenario"], runs["instance"], runs["solver"], strict=True)
    }


class ResultWriter:
    """Collects run and agent rows and writes them to ``directory`` as they come.

    Rows are flushed into ``parts/`` every ``flush_every`` runs or ``flush_seconds`` seconds,
    so an interrupted run keeps what it finished; :meth:`close` merges everything (and any
    results already in the directory, for ``--resume``) into ``runs.parquet`` and
    ``agents.parquet``, sorted by (scenario, instance, solver).
    """

    def __init__(
        self,
        directory: str | Path,
        metadata: dict[str, Any],
        *,
        flush_every: int = 50,
        flush_seconds: float = 10.0,
    ) -> None:
        self.dir = Path(directory)
        self.dir.mkdir(parents=True, exist_ok=True)
        (self.dir / PARTS_DIR).mkdir(exist_ok=True)
        self.metadata = metadata
        self.flush_every = flush_every
        self.flush_seconds = flush_seconds
        self._runs: list[dict[str, Any]] = []
        self._agents: list[dict[str, Any]] = []
        self._dynamic: list[dict[str, Any]] = []
        self._last_flush = time.monotonic()
        existing = sorted((self.dir / PARTS_DIR).glob("part-*-runs.parquet"))
        self._part = 1 + max((int(p.name.split("-")[1]) for p in existing), default=0)
        self.written = 0

    def add(
        self,
        run: dict[str, Any],
        agents: list[dict[str, Any]],
        dynamic: list[dict[str, Any]] | None = None,
    ) -> None:
        self._runs.append(run)
        self._agents.extend(agents)
        if dynamic:
            self._dynamic.extend(dynamic)
        self.written += 1
        if (
            len(self._runs) >= self.flush_every
            or time.monotonic() - self._last_flush > self.flush_seconds
        ):
            self.flush()

    def flush(self) -> None:
        """Write the rows collected so far as one more part."""
        self._last_flush = time.monotonic()
        if not self._runs:
            return
        stem = self.dir / PARTS_DIR / f"part-{self._part:06d}"
        self._part += 1
        if self._agents:
            _write_table(pd.DataFrame(self._agents), Path(f"{stem}-agents.parquet"), self.metadata)
        if self._dynamic:
            _write_table(
                pd.DataFrame(self._dynamic), Path(f"{stem}-dynamic.parquet"), self.metadata
            )
        # runs last: a part counts as done once its runs file exists
        _write_table(pd.DataFrame(self._runs), Path(f"{stem}-runs.parquet"), self.metadata)
        self._runs, self._agents, self._dynamic = [], [], []

    def close(self) -> tuple[Path, Path]:
        """Flush, merge all parts into the final files and remove the parts."""
        self.flush()
        parts = self.dir / PARTS_DIR
        runs, agents = read_results(self.dir) if has_results(self.dir) else (None, None)
        if runs is None or agents is None:
            runs, agents = pd.DataFrame(columns=list(RUN_KEY)), pd.DataFrame()
        dyn = _read_many(
            [*_existing(self.dir / DYNAMIC_FILE), *sorted(parts.glob("*-dynamic.parquet"))],
            [*RUN_KEY, "obstacle"],
        )
        _write_table(runs, self.dir / RUNS_FILE, self.metadata)
        _write_table(agents, self.dir / AGENTS_FILE, self.metadata)
        if not dyn.empty:
            _write_table(
                _dedup(dyn, [*RUN_KEY, "obstacle"]), self.dir / DYNAMIC_FILE, self.metadata
            )
        for p in parts.glob("*.parquet"):
            p.unlink()
        parts.rmdir()
        return self.dir / RUNS_FILE, self.dir / AGENTS_FILE
