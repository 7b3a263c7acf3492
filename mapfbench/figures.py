"""The paper's result figures from runs and agents tables (matplotlib, the ``[plot]`` extra).

Multi-robot scenarios get the paper's Figure "Multi-robot path planning results": robots
reached versus time step (mean over instances, a band of one standard deviation) above
flowtime histograms in which a failed robot counts the step limit. Single-robot scenarios get
moving-cost distributions per solver and scenario. The data functions need only numpy and
pandas; the drawing functions import matplotlib lazily and raise
:class:`MissingDependencyError` without it.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import pandas as pd

from mapfbench.resultsets import applicable, run_agents, success_values

__all__ = [
    "SOLVER_COLORS",
    "FlowtimeData",
    "MissingDependencyError",
    "ReachedCurve",
    "flowtime_data",
    "is_multi_robot",
    "moving_cost_data",
    "multi_robot_figure",
    "reached_curves",
    "require_matplotlib",
    "single_robot_figure",
    "solver_colors",
]

SOLVER_COLORS = (
    "#1f77b4",
    "#ff7f0e",
    "#2ca02c",
    "#d62728",
    "#9467bd",
    "#8c564b",
    "#e377c2",
    "#7f7f7f",
    "#bcbd22",
    "#17becf",
)
"""matplotlib's tab10, one colour per solver in order of first appearance."""

LINESTYLES = ("-", "--", "-.", ":")
"""Line styles cycled per solver, so that identical curves of two solvers both show."""

PLOT_EXTRA_HINT = "pip install 'mapfbench[plot]'"


class MissingDependencyError(ImportError):
    """An optional package (matplotlib, Pillow: the ``[plot]`` extra) is not installed."""


def require_matplotlib() -> Any:
    """The ``matplotlib.figure`` module; :class:`MissingDependencyError` says what to install."""
    try:
        import matplotlib.figure
    except ImportError:
        raise MissingDependencyError(
            f"figures need matplotlib, which is not installed ({PLOT_EXTRA_HINT})"
        ) from None
    return matplotlib.figure


def solver_colors(solvers: Sequence[str]) -> dict[str, str]:
    """A fixed colour per solver, so one solver looks the same in every figure."""
    return {s: SOLVER_COLORS[i % len(SOLVER_COLORS)] for i, s in enumerate(solvers)}


def _linestyle(solver: str, colors: dict[str, str]) -> str:
    order = list(colors)
    return LINESTYLES[order.index(solver) % len(LINESTYLES)] if solver in colors else "-"


def is_multi_robot(runs: pd.DataFrame, agents: pd.DataFrame, scenario: str) -> bool:
    """True when instances of ``scenario`` have more than one robot."""
    sel = runs[runs["scenario"] == scenario]
    if "n_agents" in sel and sel["n_agents"].notna().any():
        return bool(pd.to_numeric(sel["n_agents"], errors="coerce").max() > 1)
    a = agents[agents["scenario"] == scenario] if not agents.empty else agents
    return bool(not a.empty and a["agent"].max() > 0)


@dataclass(frozen=True)
class ReachedCurve:
    """Robots reached by each time step over the instances of one scenario x solver."""

    solver: str
    steps: np.ndarray
    """Time steps ``0..T`` (T the scenario's largest step limit)."""
    counts: np.ndarray
    """Shape (instances, T + 1): robots that reached their goal by step t in each run."""

    @property
    def mean(self) -> np.ndarray:
        return self.counts.mean(axis=0)

    @property
    def std(self) -> np.ndarray:
        return self.counts.std(axis=0, ddof=0)


def _limit(runs: pd.DataFrame) -> int:
    if "max_steps" in runs and runs["max_steps"].notna().any():
        return int(pd.to_numeric(runs["max_steps"], errors="coerce").max())
    return 0


def reached_curves(runs: pd.DataFrame, agents: pd.DataFrame, scenario: str) -> list[ReachedCurve]:
    """Per solver of ``scenario``: robots that reached their goal by each time step.

    A run without recorded agents (an error, a timeout the runner killed, an invalid plan)
    reached no robot; ``not_applicable`` runs are left out. In ``stay`` scenarios a robot
    counts from its (final) arrival step on.
    """
    sel = applicable(runs[runs["scenario"] == scenario])
    horizon = _limit(sel)
    if not agents.empty and "arrival_step" in agents:
        a = agents[agents["scenario"] == scenario]
        if a["reached"].astype(bool).any():
            arrivals = pd.to_numeric(a.loc[a["reached"].astype(bool), "arrival_step"])
            horizon = max(horizon, int(arrivals.max()))
    steps = np.arange(horizon + 1)
    out = []
    for solver, grp in sel.groupby("solver", sort=False):
        a = run_agents(agents, scenario, str(solver))
        by_instance = dict(tuple(a.groupby("instance"))) if not a.empty else {}
        rows = []
        for inst in grp["instance"]:
            ag = by_instance.get(inst)
            counts = np.zeros(len(steps), dtype=np.int64)
            if ag is not None:
                ok = ag["reached"].astype(bool).to_numpy()
                arr = pd.to_numeric(ag["arrival_step"], errors="coerce").to_numpy(float)[ok]
                arr = arr[~np.isnan(arr)].astype(np.int64)
                counts = np.bincount(arr, minlength=len(steps))[: len(steps)].cumsum()
            rows.append(counts)
        out.append(ReachedCurve(str(solver), steps, np.array(rows, dtype=np.int64)))
    return out


@dataclass(frozen=True)
class FlowtimeData:
    """Flowtime of every run of one scenario x solver."""

    solver: str
    values: np.ndarray
    """Sum of arrival steps per run; a failed robot counts the step limit (as the paper)."""
    failed: np.ndarray
    """Runs that did not succeed."""
    limit: float
    """Flowtime when every robot fails: robots x step limit (the largest over the runs)."""


def _numeric(df: pd.DataFrame, column: str) -> pd.Series:
    if column not in df:
        return pd.Series(np.nan, index=df.index, dtype=float)
    return pd.to_numeric(df[column], errors="coerce")


def flowtime_data(runs: pd.DataFrame, scenario: str) -> list[FlowtimeData]:
    """Per solver of ``scenario``: flowtimes, with the runs that recorded none (error,
    killed timeout, invalid plan) charged robots x step limit, every robot failed."""
    sel = applicable(runs[runs["scenario"] == scenario])
    out = []
    for solver, grp in sel.groupby("solver", sort=False):
        worst = (_numeric(grp, "n_agents") * _numeric(grp, "max_steps")).to_numpy(float)
        flow = pd.to_numeric(grp["flowtime"], errors="coerce").to_numpy(float)
        values = np.where(np.isnan(flow), worst, flow)
        keep = ~np.isnan(values)
        failed = success_values(grp["success"]) == 0
        limit = float(np.nanmax(worst)) if np.isfinite(worst).any() else float("nan")
        out.append(FlowtimeData(str(solver), values[keep], failed[keep], limit))
    return out


def moving_cost_data(
    runs: pd.DataFrame, agents: pd.DataFrame, scenario: str
) -> dict[str, np.ndarray]:
    """Per solver of ``scenario``: moving costs of the robots that reached their goal (the
    paper's tables count only successful cases)."""
    out: dict[str, np.ndarray] = {}
    sel = applicable(runs[runs["scenario"] == scenario])
    for solver in dict.fromkeys(map(str, sel["solver"])):
        a = run_agents(agents, scenario, solver)
        if a.empty:
            out[solver] = np.array([], dtype=float)
            continue
        a = a[a["reached"].astype(bool)]
        vals = pd.to_numeric(a["moving_cost"], errors="coerce").to_numpy(float)
        out[solver] = vals[~np.isnan(vals)]
    return out


def _robots(runs: pd.DataFrame, scenario: str) -> str:
    n = pd.to_numeric(runs.loc[runs["scenario"] == scenario, "n_agents"], errors="coerce")
    n = n.dropna()
    if n.empty:
        return ""
    lo, hi = int(n.min()), int(n.max())
    return f"{lo} robots" if lo == hi else f"{lo}-{hi} robots"


def multi_robot_figure(
    runs: pd.DataFrame,
    agents: pd.DataFrame,
    scenarios: Sequence[str],
    colors: dict[str, str] | None = None,
) -> Any:
    """The paper's multi-robot figure for ``scenarios`` (one column each).

    Upper row: robots reached versus time step per solver, the mean over instances with a
    band of one standard deviation. Lower row: flowtime histograms per solver; a dashed line
    marks robots x step limit, the flowtime of a run in which every robot failed.

    Returns
    -------
    matplotlib.figure.Figure
        ``axes[0, k]`` (reached) and ``axes[1, k]`` (flowtime) for scenario k, as
        ``fig.axes[k]`` and ``fig.axes[len(scenarios) + k]``.
    """
    mfig = require_matplotlib()
    from matplotlib.ticker import MaxNLocator

    k = len(scenarios)
    if k == 0:
        raise ValueError("no scenarios to draw")
    colors = colors or solver_colors(list(dict.fromkeys(map(str, runs["solver"]))))
    fig = mfig.Figure(figsize=(4.3 * k, 7.0), layout="constrained")
    axes = fig.subplots(2, k, squeeze=False)
    handles: dict[str, Any] = {}
    for j, sc in enumerate(scenarios):
        ax = axes[0, j]
        for curve in reached_curves(runs, agents, sc):
            color = colors.get(curve.solver, "#333333")
            mean, std = curve.mean, curve.std
            top = float(curve.counts.max()) if curve.counts.size else 0.0
            ls = _linestyle(curve.solver, colors)
            (line,) = ax.plot(curve.steps, mean, color=color, lw=1.8, ls=ls, label=curve.solver)
            lo, hi = np.clip(mean - std, 0, None), np.clip(mean + std, None, max(top, 1.0))
            ax.fill_between(curve.steps, lo, hi, color=color, alpha=0.15, lw=0)
            handles.setdefault(curve.solver, line)
        robots = _robots(runs, sc)
        ax.set_title(f"{sc}" + (f" ({robots})" if robots else ""), fontsize=10)
        ax.set_xlabel("time step")
        ax.set_ylabel("robots reached")
        ax.set_ylim(bottom=0)
        ax.set_xlim(left=0)
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.grid(alpha=0.3)

        ax = axes[1, j]
        data = flowtime_data(runs, sc)
        values = [d.values for d in data if len(d.values)]
        if values:
            edges = np.histogram_bin_edges(np.concatenate(values), bins=min(20, max(5, k * 4)))
            if edges[0] == edges[-1]:
                edges = np.array([edges[0] - 0.5, edges[0] + 0.5])
            for d in data:
                if not len(d.values):
                    continue
                color = colors.get(d.solver, "#333333")
                label = d.solver + (f" ({int(d.failed.sum())} failed)" if d.failed.any() else "")
                ax.hist(d.values, bins=edges, histtype="stepfilled", alpha=0.25, color=color)
                ls = _linestyle(d.solver, colors)
                ax.hist(
                    d.values, bins=edges, histtype="step", lw=1.6, ls=ls, color=color, label=label
                )
            limits = [d.limit for d in data if np.isfinite(d.limit)]
            if limits:
                ax.axvline(max(limits), color="#555555", ls="--", lw=1, label="every robot failed")
        ax.set_xlabel("flowtime (failed robots count the step limit)")
        ax.set_ylabel("instances")
        ax.yaxis.set_major_locator(MaxNLocator(integer=True))
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    fig.legend(
        list(handles.values()),
        list(handles),
        loc="outside upper center",
        ncols=min(len(handles), 6) or 1,
        fontsize=9,
    )
    return fig


def single_robot_figure(
    runs: pd.DataFrame,
    agents: pd.DataFrame,
    scenarios: Sequence[str],
    colors: dict[str, str] | None = None,
) -> Any:
    """Moving-cost distributions (box plots) per solver, grouped by scenario.

    Only robots that reached their goal count, as in the paper's tables; the mean is a
    white diamond. Returns a ``matplotlib.figure.Figure`` with one axes.
    """
    mfig = require_matplotlib()
    if not scenarios:
        raise ValueError("no scenarios to draw")
    solvers = list(dict.fromkeys(map(str, runs[runs["scenario"].isin(scenarios)]["solver"])))
    colors = colors or solver_colors(solvers)
    width = max(5.0, 0.9 + len(scenarios) * (0.45 * len(solvers) + 0.5))
    fig = mfig.Figure(figsize=(min(width, 16.0), 4.2), layout="constrained")
    ax = fig.subplots()
    gap = len(solvers) + 1
    drawn: dict[str, Any] = {}
    for g, sc in enumerate(scenarios):
        data = moving_cost_data(runs, agents, sc)
        for s, solver in enumerate(solvers):
            vals = data.get(solver)
            if vals is None or not len(vals):
                continue
            color = colors.get(solver, "#333333")
            bp = ax.boxplot(
                [vals],
                positions=[g * gap + s],
                widths=0.7,
                patch_artist=True,
                showmeans=True,
                meanprops={"marker": "D", "markerfacecolor": "white", "markeredgecolor": "k"},
                medianprops={"color": "k"},
                flierprops={"markersize": 3, "markeredgecolor": color},
            )
            for patch in bp["boxes"]:
                patch.set_facecolor(color)
                patch.set_alpha(0.7)
            drawn.setdefault(solver, bp["boxes"][0])
    ax.set_xticks([g * gap + (len(solvers) - 1) / 2 for g in range(len(scenarios))])
    ax.set_xticklabels(
        list(scenarios),
        rotation=20 if len(scenarios) > 4 else 0,
        ha="right" if len(scenarios) > 4 else "center",
    )
    ax.set_xlim(-1, len(scenarios) * gap - 1)
    ax.axhline(1.0, color="#999999", lw=0.8, ls=":")
    ax.set_ylabel("moving cost (steps / Manhattan distance)")
    ax.set_xlabel("scenario")
    ax.grid(axis="y", alpha=0.3)
    if drawn:
        ax.legend(list(drawn.values()), list(drawn), fontsize=8, loc="upper left")
    return fig
