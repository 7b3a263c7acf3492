"""Paired comparison of two solvers on the same instances, with bootstrap confidence intervals."""

from __future__ import annotations

import difflib
import io
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mapfbench.compare import IDENTITY_COLUMNS, METRIC_COLUMNS
from mapfbench.errors import MapfbenchError
from mapfbench.results import ResultsError
from mapfbench.resultsets import (
    NOT_APPLICABLE,
    Results,
    ResultSet,
    cannot_read,
    load_results,
    natural_key,
    scenario_rank,
    success_values,
)
from mapfbench.texttable import MISSING, format_heading, format_table

__all__ = [
    "ALL",
    "COLUMNS",
    "DEFAULT_METRICS",
    "FORMATS",
    "HIGHER_IS_BETTER",
    "InstanceMismatchError",
    "PairedError",
    "SolverLabelError",
    "format_paired",
    "paired_differences",
    "resolve_label",
]

DEFAULT_METRICS = ("success", "moving_cost_mean", "detour_pct_mean")
"""Success rate, and the paper's two cost metrics over the instances both solvers solved."""
HIGHER_IS_BETTER = frozenset({"success", "reached_frac", "reached_count"})
"""Metrics where more is better; every other metric is a cost (lower is better)."""
ALL = "all"
"""The ``scenario`` of the rows that pool every scenario's pairs."""
COLUMNS = (
    "scenario",
    "metric",
    "pairs",
    "solver_mean",
    "baseline_mean",
    "difference",
    "ci_low",
    "ci_high",
    "solver_better",
    "baseline_better",
    "verdict",
)
"""Columns of the table :func:`paired_differences` returns."""
FORMATS = ("text", "markdown", "csv")
HEADER_LABEL_CHARS = 24
"""Longest solver label used as a column header; longer ones are called solver / baseline."""
MIN_RESAMPLES = 100
CHUNK_ELEMENTS = 1 << 22
"""Resampled indices drawn at once (32 MiB of int64): bounds the bootstrap's memory."""
SAME_INSTANCE = ("seed", "map", "manhattan", *(c for c in IDENTITY_COLUMNS if c != "seed"))
"""Run columns that must agree between the two runs of a pair (seed first; the others where
both runs have them)."""
_ALIASES = {name: column for name, column in METRIC_COLUMNS.items() if name != column}
"""Short metric names and the run columns they stand for (``moving_cost``: ``moving_cost_mean``)."""
_NOT_METRICS = frozenset({"instance", "seed"})


class PairedError(MapfbenchError, ValueError):
    """Unusable input to a paired comparison (bad option, unknown metric, no runs)."""


class SolverLabelError(PairedError):
    """A solver label that names no solver of the results, or more than one."""


class InstanceMismatchError(PairedError):
    """The two runs of a (scenario, instance) were made on different instances."""


# -- inputs --------------------------------------------------------------------------------


def _bare(label: str) -> str:
    """``ecbs:w=1.03`` -> ``ecbs``; ``g2rl@old`` -> ``g2rl`` (see
    :func:`mapfbench.resultsets.load_results`)."""
    return re.split(r"[:@]", label, maxsplit=1)[0]


def _where(rs: ResultSet) -> str:
    paths = [str(s.path) for s in rs.sources]
    return ", ".join(paths) if paths else "the results"


def resolve_label(labels: Sequence[str], label: str, *, where: str = "the results") -> str:
    """The solver label of ``labels`` that ``label`` names.

    ``label`` is an exact label (``ecbs:w=1.03``, ``astar@old``) or, when exactly one label
    has it, a bare solver name (``ecbs``), as in :mod:`mapfbench.report`.

    Raises
    ------
    SolverLabelError
        If no label matches (the message lists the labels present, close ones first) or the
        bare name matches several.
    """
    present = list(dict.fromkeys(map(str, labels)))
    if label in present:
        return label
    hits = [s for s in present if _bare(s) == label]
    if len(hits) == 1:
        return hits[0]
    if hits:
        raise SolverLabelError(
            f"solver {label!r} is ambiguous in {where}: it matches {', '.join(hits)}; "
            "give one of them exactly"
        )
    close = difflib.get_close_matches(label, present, n=3, cutoff=0.5)
    ordered = [*close, *sorted(s for s in present if s not in close)]
    listed = ", ".join(ordered) if ordered else "none"
    raise SolverLabelError(f"unknown solver {label!r} in {where}; solvers present: {listed}")


def _metric_columns(runs: pd.DataFrame) -> list[str]:
    """``success`` and the numeric (not boolean) columns of the runs, the key left out."""
    out = ["success"] if "success" in runs else []
    for col in runs.columns:
        s = runs[col]
        if col in _NOT_METRICS or col == "success" or pd.api.types.is_bool_dtype(s):
            continue
        if pd.api.types.is_numeric_dtype(s):
            out.append(str(col))
    return out


def _resolve_metrics(names: Sequence[str], runs: pd.DataFrame) -> list[str]:
    known = _metric_columns(runs)
    out: list[str] = []
    for name in names:
        col = name if name in known else _ALIASES.get(name, name)
        if col not in known:
            close = difflib.get_close_matches(name, [*known, *_ALIASES], n=3, cutoff=0.5)
            hint = f"did you mean {', '.join(close)}? " if close else ""
            raise PairedError(
                f"unknown metric {name!r}; {hint}numeric columns of the runs: {', '.join(known)}"
            )
        if col not in out:
            out.append(col)
    return out


def _load(results: Results) -> ResultSet:
    try:
        return load_results(results)
    except (FileNotFoundError, PairedError):
        raise
    except ResultsError as exc:
        raise PairedError(str(exc)) from None
    except Exception as exc:  # unreadable Parquet and the like
        where = (
            str(results)
            if isinstance(results, (str, Path, ResultSet))
            else ", ".join(map(str, results))
        )
        raise PairedError(cannot_read(where, exc)) from None


def _check_options(confidence: float, resamples: int, rng: Any, metrics: Sequence[str]) -> None:
    if isinstance(confidence, bool) or not 0.0 < float(confidence) < 1.0:
        raise PairedError(f"confidence must be between 0 and 1 (exclusive), got {confidence!r}")
    if (
        isinstance(resamples, bool)
        or not isinstance(resamples, (int, np.integer))
        or resamples < MIN_RESAMPLES
    ):
        raise PairedError(
            f"resamples must be an integer of at least {MIN_RESAMPLES}, got {resamples!r}"
        )
    if not isinstance(rng, np.random.Generator):
        raise TypeError(
            f"rng must be a numpy.random.Generator (numpy.random.default_rng(seed)), "
            f"got {type(rng).__name__}"
        )
    if isinstance(metrics, str) or not metrics:
        raise PairedError("metrics must be a non-empty sequence of metric names")


# -- pairing -------------------------------------------------------------------------------


def _differ(a: Any, b: Any) -> bool:
    try:
        return bool(float(a) != float(b))
    except (TypeError, ValueError):
        return str(a) != str(b)


def _pairs(runs: pd.DataFrame, solver: str, baseline: str) -> pd.DataFrame:
    """One row per (scenario, instance) both solvers ran, columns ``COL_a`` / ``COL_b``.

    Raises
    ------
    InstanceMismatchError
        If the two runs of a pair differ in seed (or map, Manhattan distance, robots, size,
        step limit, dynamic obstacles).
    """
    a = runs[runs["solver"] == solver]
    b = runs[runs["solver"] == baseline]
    merged = a.merge(b, on=["scenario", "instance"], suffixes=("_a", "_b"), validate="1:1")
    if "seed" not in runs:
        raise InstanceMismatchError(
            "the runs have no seed column: cannot check that the pairs are the same instances"
        )
    problems: list[str] = []
    for col in SAME_INSTANCE:
        ca, cb = f"{col}_a", f"{col}_b"
        if ca not in merged:
            continue
        for sc, inst, va, vb in zip(
            merged["scenario"], merged["instance"], merged[ca], merged[cb], strict=True
        ):
            missing = pd.isna(va) or pd.isna(vb)
            if (missing and col == "seed") or (not missing and _differ(va, vb)):
                problems.append(
                    f"scenario {sc} instance {inst}: {col} {va} ({solver}) vs {vb} ({baseline})"
                )
    if problems:
        more = f" (and {len(problems) - 1} more)" if len(problems) > 1 else ""
        raise InstanceMismatchError(
            f"not the same instance: {problems[0]}{more}; rerun both on the same suite and seed"
        )
    return merged


def _metric_pairs(merged: pd.DataFrame, metric: str) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """``(scenario, solver values, baseline values)`` of the pairs that count for ``metric``:
    every pair both ran for success, the pairs both solved (with a value) for the others."""
    applicable = np.ones(len(merged), dtype=bool)
    if "status_a" in merged:
        applicable &= (merged["status_a"] != NOT_APPLICABLE).to_numpy(bool)
        applicable &= (merged["status_b"] != NOT_APPLICABLE).to_numpy(bool)
    sa = success_values(merged["success_a"]) if "success_a" in merged else np.zeros(len(merged))
    sb = success_values(merged["success_b"]) if "success_b" in merged else np.zeros(len(merged))
    if metric == "success":
        keep, va, vb = applicable, sa, sb
    else:
        va = pd.to_numeric(merged[f"{metric}_a"], errors="coerce").to_numpy(float)
        vb = pd.to_numeric(merged[f"{metric}_b"], errors="coerce").to_numpy(float)
        keep = applicable & (sa > 0) & (sb > 0) & np.isfinite(va) & np.isfinite(vb)
    return merged["scenario"].astype(str).to_numpy()[keep], va[keep], vb[keep]


# -- the bootstrap -------------------------------------------------------------------------


def _bootstrap_ci(
    diffs: np.ndarray, confidence: float, resamples: int, rng: np.random.Generator
) -> tuple[float, float]:
    """Percentile interval of the mean difference over ``resamples`` resamples of the pairs."""
    n = len(diffs)
    if np.all(diffs == diffs[0]):
        return float(diffs[0]), float(diffs[0])
    rows = max(1, CHUNK_ELEMENTS // n)
    means = np.empty(resamples)
    for start in range(0, resamples, rows):
        stop = min(resamples, start + rows)
        idx = rng.integers(0, n, size=(stop - start, n))
        means[start:stop] = diffs[idx].mean(axis=1)
    alpha = 1.0 - confidence
    low, high = np.quantile(means, [alpha / 2, 1 - alpha / 2])
    return float(low), float(high)


def _confidence_text(confidence: float) -> str:
    return f"{confidence * 100:g}%"


def _row(
    scenario: str,
    metric: str,
    va: np.ndarray,
    vb: np.ndarray,
    confidence: float,
    resamples: int,
    rng: np.random.Generator,
) -> dict[str, Any]:
    n = len(va)
    if n == 0:
        nan = math.nan
        return dict(
            zip(
                COLUMNS,
                (scenario, metric, 0, nan, nan, nan, nan, nan, 0, 0, "no pairs"),
                strict=True,
            )
        )
    diffs = va - vb
    low, high = _bootstrap_ci(diffs, confidence, resamples, rng)
    diff = float(diffs[0]) if low == high == diffs[0] else float(diffs.mean())
    higher = metric in HIGHER_IS_BETTER
    a_better = int(np.sum(va > vb if higher else va < vb))
    b_better = int(np.sum(vb > va if higher else vb < va))
    if low > 0:
        verdict = "solver higher"
    elif high < 0:
        verdict = "solver lower"
    else:
        verdict = f"no difference at {_confidence_text(confidence)}"
    return {
        "scenario": scenario,
        "metric": metric,
        "pairs": n,
        "solver_mean": float(va.mean()),
        "baseline_mean": float(vb.mean()),
        "difference": diff,
        "ci_low": low,
        "ci_high": high,
        "solver_better": a_better,
        "baseline_better": b_better,
        "verdict": verdict,
    }


def paired_differences(
    results: Results,
    solver: str,
    baseline: str,
    *,
    metrics: Sequence[str] = DEFAULT_METRICS,
    confidence: float = 0.95,
    resamples: int = 10_000,
    rng: np.random.Generator,
) -> pd.DataFrame:
    """Per scenario and metric, the mean difference ``solver - baseline`` over the instances
    both ran, with a paired percentile bootstrap confidence interval.

    Parameters
    ----------
    results
        A results directory, several of them (see :func:`mapfbench.resultsets.load_results`;
        the two solvers may come from different directories) or a ``ResultSet``.
    solver, baseline
        Solver labels as in the results (``ecbs:w=1.03``, ``astar@old``), or a bare solver
        name where exactly one label has it.
    metrics
        ``success`` and/or numeric columns of ``runs.parquet`` (``moving_cost_mean``,
        ``detour_pct_mean``, ``flowtime``, ``makespan``, ``step_time_ms_mean``, ...; the
        short names ``moving_cost``, ``detour_pct``, ``step_time_ms`` are accepted).
    confidence
        Coverage of the interval, in (0, 1).
    resamples
        Bootstrap resamples (at least 100).
    rng
        Source of the resampling, for example ``numpy.random.default_rng(0)``: the same
        state gives the same intervals.

    Returns
    -------
    pandas.DataFrame
        One row per (metric, scenario), scenarios in the suite's order and then an ``all``
        row pooling every scenario's pairs, with the columns of :data:`COLUMNS`: ``pairs``,
        the two means over the pairs, ``difference`` (``solver - baseline``), ``ci_low`` /
        ``ci_high``, ``solver_better`` / ``baseline_better`` (pairs where each is strictly
        better: higher success, lower cost) and ``verdict`` (``solver lower``, ``solver
        higher`` when the interval excludes 0, ``no difference at 95%`` otherwise, ``no
        pairs`` with NaN values when there is none). ``attrs`` holds the resolved
        ``solver`` and ``baseline`` labels, ``confidence`` and ``resamples``.

    Notes
    -----
    A pair is the two runs of one (scenario, instance); ``not_applicable`` runs are left
    out. Success (0/1, a missing value a failure) is compared over every pair; the other
    metrics over the pairs both solvers solved and have a value for, as the paper counts
    successful runs only, so both means are over the same instances. The interval resamples
    the pairs' differences with replacement; the ``all`` row resamples the pooled pairs.
    With every difference equal, the interval is that value.

    Raises
    ------
    PairedError
        On a bad ``confidence``, ``resamples`` or ``metrics`` (listing the numeric columns)
        or when the results hold no runs.
    SolverLabelError
        On an unknown or ambiguous solver label, or the same solver twice.
    InstanceMismatchError
        If the two runs of a (scenario, instance) differ in seed (or map, Manhattan
        distance, size, robots): they are not the same instance.
    FileNotFoundError
        If a directory holds no results.
    """
    _check_options(confidence, resamples, rng, metrics)
    rs = _load(results)
    runs = rs.runs
    where = _where(rs)
    if runs.empty or not {"scenario", "instance", "solver"} <= set(runs.columns):
        raise PairedError(f"no runs in {where}")
    cols = _resolve_metrics(metrics, runs)
    labels = list(dict.fromkeys(map(str, runs["solver"])))
    a = resolve_label(labels, solver, where=where)
    b = resolve_label(labels, baseline, where=where)
    if a == b:
        raise SolverLabelError(f"solver and baseline are both {a!r}: name two different solvers")
    runs = runs.assign(scenario=runs["scenario"].astype(str))
    merged = _pairs(runs, a, b)
    rank = scenario_rank(runs["scenario"], rs.sources)
    ran = runs.loc[runs["solver"].isin([a, b]), "scenario"].unique()
    scenarios = sorted(ran, key=lambda s: (rank.get(s, len(rank)), natural_key(s)))
    rows = []
    for metric in cols:
        sc, va, vb = _metric_pairs(merged, metric)
        for name in scenarios:
            hit = sc == name
            rows.append(_row(name, metric, va[hit], vb[hit], confidence, resamples, rng))
        rows.append(_row(ALL, metric, va, vb, confidence, resamples, rng))
    out = pd.DataFrame(rows, columns=list(COLUMNS))
    out["pairs"] = out["pairs"].astype(int)
    out["solver_better"] = out["solver_better"].astype(int)
    out["baseline_better"] = out["baseline_better"].astype(int)
    out.attrs.update(solver=a, baseline=b, confidence=confidence, resamples=int(resamples))
    return out


# -- output --------------------------------------------------------------------------------


def _value(metric: str, x: float, *, signed: bool = False) -> str:
    if math.isnan(x):
        return MISSING
    scale, unit = (100.0, "%") if metric == "success" else (1.0, "")
    digits = 1 if metric == "success" else 3
    if not signed:
        return f"{x * scale:.{digits}f}{unit}"
    text = f"{x * scale:+.{digits}f}"
    return text[1:] if float(text) == 0 else text  # no sign on a difference that rounds to 0


def format_paired(table: pd.DataFrame, fmt: str = "text") -> str:
    """The table of :func:`paired_differences` as plain text, markdown or CSV.

    Text and markdown give one table per metric: rows scenarios (and ``all``), the two
    means (success in %, other metrics to 3 decimals), the difference and its interval
    (success in percentage points), the pairs each solver did better on and the verdict.

    Raises
    ------
    ValueError
        On an unknown format.
    """
    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    if fmt == "csv":
        return table.to_csv(index=False)
    a = str(table.attrs.get("solver", "solver"))
    b = str(table.attrs.get("baseline", "baseline"))
    conf = _confidence_text(float(table.attrs.get("confidence", 0.95)))
    resamples = table.attrs.get("resamples")
    out = io.StringIO()
    title = f"mapfbench paired: {a} (solver) vs {b} (baseline)"
    how = (
        f"difference = {a} - {b} over the same instances; {conf} paired bootstrap interval"
        + (f" ({resamples} resamples)" if resamples else "")
        + "; costs over the instances both solved"
    )
    if fmt == "markdown":
        out.write(f"## {title}\n\n{how}.\n")
    else:
        out.write(f"{title}\n  {how}.\n")
    # long labels (a spec with parameters) would make every column wide: the title names them
    ha, hb = (a, b) if max(len(a), len(b)) <= HEADER_LABEL_CHARS else ("solver", "baseline")
    headers = [
        "scenario",
        "pairs",
        ha,
        hb,
        "difference",
        f"{conf} CI",
        f"{ha} better",
        f"{hb} better",
        "verdict",
    ]
    for metric, grp in table.groupby("metric", sort=False):
        m = str(metric)
        unit = " (difference in points)" if m == "success" else ""
        out.write(format_heading(f"{m}{unit}", fmt))
        rows = []
        for r in grp.to_dict("records"):
            low, high = float(r["ci_low"]), float(r["ci_high"])
            ci = (
                MISSING
                if math.isnan(low)
                else f"[{_value(m, low, signed=True)}, {_value(m, high, signed=True)}]"
            )
            sc = str(r["scenario"])
            rows.append(
                [
                    f"**{sc}**" if fmt == "markdown" and sc == ALL else sc,
                    str(r["pairs"]),
                    _value(m, float(r["solver_mean"])),
                    _value(m, float(r["baseline_mean"])),
                    _value(m, float(r["difference"]), signed=True),
                    ci,
                    str(r["solver_better"]),
                    str(r["baseline_better"]),
                    str(r["verdict"]),
                ]
            )
        out.write(format_table(headers, rows, fmt))
    return out.getvalue()
