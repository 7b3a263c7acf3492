"""Paper-style report of one or more results directories: tables (markdown, CSV, HTML), figures."""

from __future__ import annotations

import base64
import html
import io
import math
from collections.abc import Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import pandas as pd

from mapfbench.resultsets import (
    Results,
    ResultSet,
    Source,
    applicable,
    load_results,
    run_agents,
    success_values,
)
from mapfbench.texttable import MISSING

__all__ = [
    "FORMATS",
    "METRICS",
    "FigureImage",
    "Metric",
    "ReportOutput",
    "ResultSet",
    "Source",
    "build_report",
    "draw_figures",
    "format_csv",
    "format_html",
    "format_markdown",
    "load_results",
    "make_figures",
    "summarize",
]

FORMATS = ("markdown", "csv", "html")
MULTI_PER_FIGURE = 3
"""Multi-robot scenarios per figure (the paper's figure has three columns)."""
SINGLE_PER_FIGURE = 9
"""Single-robot scenarios per moving-cost figure (the paper's table has nine groups)."""
MULTI_TITLE = "Multi-robot: robots reached per time step and flowtime — "
SINGLE_TITLE = "Single robot: moving cost per solver — "


@dataclass(frozen=True)
class Metric:
    """One reported quantity."""

    key: str
    title: str
    source: str
    """``agents`` (over agents that reached their goal) or ``runs`` (over runs)."""
    column: str
    lower_is_better: bool = True
    fmt: str = "{:.2f}"
    std_fmt: str = "{:.2f}"


METRICS = (
    Metric("success_rate", "Success rate", "runs", "success", False, "{:.1%}", ""),
    Metric("moving_cost", "Moving cost", "agents", "moving_cost"),
    Metric("detour_pct", "Detour percentage", "agents", "detour_pct", True, "{:.1f}%", "{:.0f}"),
    Metric("flowtime", "Flowtime", "runs", "flowtime", True, "{:.1f}", "{:.1f}"),
    Metric(
        "step_time_ms",
        "Computing time (ms per agent-step)",
        "runs",
        "step_time_ms_mean",
        True,
        "{:.3f}",
        "{:.3f}",
    ),
    Metric("plan_time_s", "Planning time (s)", "runs", "plan_time_s", True, "{:.3f}", "{:.3f}"),
)


# -- tables --------------------------------------------------------------------------------


def summarize(results: Results) -> pd.DataFrame:
    """Long table: one row per (scenario, solver, metric) with ``mean``, ``std``, ``n``.

    ``results`` is a results directory, several of them (see
    :func:`mapfbench.resultsets.load_results`) or a :class:`~mapfbench.resultsets.ResultSet`.
    Success rate counts every run of the group (a timeout or error is a failure;
    ``not_applicable`` runs are left out); the other metrics use the runs (or the agents)
    that have the value: moving cost and detour over agents that reached their goal, as the
    paper does ("calculated by only considering the successful cases"). Standard deviations
    are population ones (ddof 0).
    """
    rs = load_results(results)
    runs, agents = rs.runs, rs.agents
    rows = []
    if runs.empty:
        return pd.DataFrame(columns=["scenario", "solver", "metric", "mean", "std", "n"])
    runs = applicable(runs)
    order = {s: i for i, s in enumerate(dict.fromkeys(runs["scenario"]))}
    for (scenario, solver), grp in runs.groupby(["scenario", "solver"], sort=False):
        agrp = run_agents(agents, scenario, solver)
        if not agrp.empty and "reached" in agrp:
            agrp = agrp[agrp["reached"].astype(bool)]
        for m in METRICS:
            src = grp if m.source == "runs" else agrp
            if m.column not in src:
                values = np.array([], dtype=float)
            elif m.key == "success_rate":
                values = success_values(src[m.column])
            else:
                values = pd.to_numeric(src[m.column], errors="coerce").dropna().to_numpy(float)
            rows.append(
                {
                    "scenario": scenario,
                    "solver": solver,
                    "metric": m.key,
                    "mean": float(values.mean()) if len(values) else math.nan,
                    "std": float(values.std(ddof=0)) if len(values) else math.nan,
                    "n": len(values),
                    "_order": order[scenario],
                }
            )
    if not rows:
        return pd.DataFrame(columns=["scenario", "solver", "metric", "mean", "std", "n"])
    out = pd.DataFrame(rows).sort_values(["_order"], kind="stable").drop(columns="_order")
    return out.reset_index(drop=True)


def _cell_text(m: Metric, mean: float, std: float) -> str:
    if math.isnan(mean):
        return MISSING
    text = m.fmt.format(mean)
    if m.std_fmt and not math.isnan(std):
        text += f" ({m.std_fmt.format(std)})"
    return text


@dataclass(frozen=True)
class _Table:
    metric: Metric
    solvers: list[str]
    rows: list[tuple[str, list[tuple[str, bool] | None]]]
    """Per scenario: per solver (text, shown in bold as the best) or None where the solver
    has no runs."""


def _tables(summary: pd.DataFrame) -> Iterator[_Table]:
    """Per metric with any value: rows scenarios, columns solvers, the best mean marked
    (every tie; nothing when all are equal or only one solver has a value)."""
    solvers = list(dict.fromkeys(summary["solver"]))
    scenarios = list(dict.fromkeys(summary["scenario"]))
    for m in METRICS:
        sub = summary[summary["metric"] == m.key]
        if sub.empty or sub["mean"].isna().all():
            continue
        rows = []
        for sc in scenarios:
            cells = sub[sub["scenario"] == sc].set_index("solver")
            means = cells["mean"].dropna()
            best = None
            if len(means) > 1:
                best = means.idxmin() if m.lower_is_better else means.idxmax()
                if (means == means[best]).sum() == len(means):
                    best = None  # all equal: nothing stands out
            row: list[tuple[str, bool] | None] = []
            for s in solvers:
                if s in cells.index:
                    mean, std = float(cells.at[s, "mean"]), float(cells.at[s, "std"])
                    tie = best is not None and not math.isnan(mean) and mean == means[best]
                    text = _cell_text(m, mean, std)
                    row.append((text, tie and text != MISSING))
                else:
                    row.append(None)
            rows.append((sc, row))
        yield _Table(m, solvers, rows)


def format_markdown(summary: pd.DataFrame) -> str:
    """One table per metric: rows scenarios, columns solvers, "mean (std)", best in bold."""
    if summary.empty:
        return "No runs.\n"
    out = io.StringIO()
    for table in _tables(summary):
        out.write(f"### {table.metric.title}\n\n")
        out.write("| scenario | " + " | ".join(table.solvers) + " |\n")
        out.write("|---|" + "---|" * len(table.solvers) + "\n")
        for sc, row in table.rows:
            cells = ["" if c is None else (f"**{c[0]}**" if c[1] else c[0]) for c in row]
            out.write(f"| {sc} | " + " | ".join(cells) + " |\n")
        out.write("\n")
    return out.getvalue()


def format_csv(summary: pd.DataFrame) -> str:
    """The long summary as CSV."""
    return summary.to_csv(index=False)


# -- figures -------------------------------------------------------------------------------


@dataclass(frozen=True)
class FigureImage:
    """One figure of a report, rendered as PNG."""

    name: str
    """File stem, for example ``multi-robot-1``."""
    title: str
    png: bytes
    scenarios: tuple[str, ...]


def _chunks(items: list[str], size: int) -> list[list[str]]:
    return [items[i : i + size] for i in range(0, len(items), size)]


def make_figures(
    results: Results,
) -> list[tuple[str, str, tuple[str, ...], Any]]:
    """The report's matplotlib figures as ``(name, title, scenarios, Figure)``.

    Multi-robot scenarios (more than one robot) in groups of :data:`MULTI_PER_FIGURE`
    (:func:`mapfbench.figures.multi_robot_figure`), then the single-robot ones in groups of
    :data:`SINGLE_PER_FIGURE` (:func:`mapfbench.figures.single_robot_figure`). Colours are
    fixed per solver across figures.

    Raises
    ------
    mapfbench.figures.MissingDependencyError
        Without matplotlib.
    """
    from mapfbench import figures as fg

    fg.require_matplotlib()
    rs = load_results(results)
    runs, agents = rs.runs, rs.agents
    if runs.empty:
        return []
    counted = applicable(runs)
    colors = fg.solver_colors(list(dict.fromkeys(map(str, counted["solver"]))))
    scenarios = list(dict.fromkeys(map(str, counted["scenario"])))
    multi = [s for s in scenarios if fg.is_multi_robot(runs, agents, s)]
    single = [s for s in scenarios if s not in multi]
    kinds = (
        ("multi-robot", multi, MULTI_PER_FIGURE, fg.multi_robot_figure, MULTI_TITLE),
        ("single-robot", single, SINGLE_PER_FIGURE, fg.single_robot_figure, SINGLE_TITLE),
    )
    out = []
    for stem, names, size, draw, title in kinds:
        for k, group in enumerate(_chunks(names, size), 1):
            fig = draw(runs, agents, group, colors)
            out.append((f"{stem}-{k}", title + ", ".join(group), tuple(group), fig))
    return out


def draw_figures(results: Results, *, dpi: int = 110) -> list[FigureImage]:
    """:func:`make_figures` rendered to PNG bytes."""
    out = []
    for name, title, scenarios, fig in make_figures(results):
        buf = io.BytesIO()
        fig.savefig(buf, format="png", dpi=dpi)
        out.append(FigureImage(name, title, buf.getvalue(), scenarios))
    return out


# -- documents -----------------------------------------------------------------------------


def _source_line(src: Source) -> str:
    meta = src.metadata
    bits = []
    if meta.get("suite"):
        bits.append(f"suite {meta['suite']}")
    if meta.get("suite_sha256"):
        bits.append(f"sha256 {str(meta['suite_sha256'])[:12]}")
    bits.append(f"{src.runs} runs")
    if meta.get("mapfbench_version"):
        bits.append(f"mapfbench {meta['mapfbench_version']}")
    if meta.get("created"):
        bits.append(str(meta["created"]))
    if meta.get("host_cpu"):
        bits.append(str(meta["host_cpu"]))
    if src.renamed:
        bits.append("shown as " + ", ".join(f"{a} → {b}" for a, b in src.renamed.items()))
    return f"{src.path}: " + ", ".join(bits)


LEGEND = (
    "Cells are mean (std) over the instances of each scenario; moving cost and detour count "
    "only robots that reached their goal (as the paper does); the best value of each row is "
    "in bold."
)


def _markdown_document(
    summary: pd.DataFrame,
    sources: Sequence[Source],
    figures: Sequence[tuple[str, str]] | None,
    notes: Sequence[str],
) -> str:
    out = io.StringIO()
    out.write("# mapfbench report\n\n")
    for src in sources:
        out.write(f"- {_source_line(src)}\n")
    if sources:
        out.write("\n")
    out.write(LEGEND + "\n\n")
    out.write(format_markdown(summary))
    if figures is not None or notes:
        out.write("## Figures\n\n")
        for note in notes:
            out.write(f"> {note}\n\n")
        for title, link in figures or []:
            out.write(f"![{title}]({link})\n\n")
    return out.getvalue()


_CSS = """
body{font-family:system-ui,-apple-system,Segoe UI,Helvetica,Arial,sans-serif;margin:2em auto;
max-width:1200px;padding:0 1em;color:#222}
table{border-collapse:collapse;margin:0.5em 0 1.5em}
th,td{border:1px solid #ccc;padding:3px 9px;text-align:right;font-variant-numeric:tabular-nums}
th{background:#f2f2f2} td:first-child,th:first-child{text-align:left}
.note{background:#fff4e5;border-left:4px solid #f0a030;padding:0.5em 1em}
figure{margin:1em 0} img{max-width:100%} figcaption{color:#555;font-size:0.9em}
.src{font-size:0.9em;color:#444}
"""


def format_html(
    summary: pd.DataFrame,
    *,
    sources: Sequence[Source] = (),
    figures: Sequence[FigureImage] | None = None,
    notes: Sequence[str] = (),
    title: str = "mapfbench report",
) -> str:
    """One self-contained HTML page: sources, the tables (best in bold) and the figures
    embedded as PNG data URIs."""
    esc = html.escape
    out = io.StringIO()
    out.write('<!DOCTYPE html>\n<html lang="en"><head><meta charset="utf-8">\n')
    out.write(f"<title>{esc(title)}</title>\n<style>{_CSS}</style></head><body>\n")
    out.write(f"<h1>{esc(title)}</h1>\n")
    if sources:
        out.write('<ul class="src">\n')
        for src in sources:
            out.write(f"<li>{esc(_source_line(src))}</li>\n")
        out.write("</ul>\n")
    out.write(f"<p>{esc(LEGEND)}</p>\n")
    if summary.empty:
        out.write("<p>No runs.</p>\n")
    for table in _tables(summary):
        out.write(f"<h3>{esc(table.metric.title)}</h3>\n<table>\n<tr><th>scenario</th>")
        out.write("".join(f"<th>{esc(s)}</th>" for s in table.solvers) + "</tr>\n")
        for sc, row in table.rows:
            out.write(f"<tr><td>{esc(sc)}</td>")
            for c in row:
                if c is None:
                    out.write("<td></td>")
                elif c[1]:
                    out.write(f"<td><b>{esc(c[0])}</b></td>")
                else:
                    out.write(f"<td>{esc(c[0])}</td>")
            out.write("</tr>\n")
        out.write("</table>\n")
    if figures is not None or notes:
        out.write("<h2>Figures</h2>\n")
        for note in notes:
            out.write(f'<p class="note">{esc(note)}</p>\n')
        for f in figures or []:
            data = base64.b64encode(f.png).decode("ascii")
            out.write(
                f'<figure><img alt="{esc(f.title)}" src="data:image/png;base64,{data}">'
                f"<figcaption>{esc(f.title)}</figcaption></figure>\n"
            )
    out.write("</body></html>\n")
    return out.getvalue()


@dataclass(frozen=True)
class ReportOutput:
    """What :func:`build_report` produced."""

    text: str
    figure_files: tuple[Path, ...] = ()
    notes: tuple[str, ...] = ()
    """Things the reader should know, for example that figures were not drawn."""


def build_report(
    results: Results,
    fmt: str = "markdown",
    *,
    out: str | Path | None = None,
    figures_dir: str | Path | None = None,
    figures: bool = True,
) -> ReportOutput:
    """The report as text in ``fmt`` (``markdown``, ``csv`` or ``html``), with figures.

    Figures are drawn when ``figures`` is true and there is somewhere to put them: HTML
    embeds them (and also writes the PNG files when ``figures_dir`` is given); markdown
    writes PNG files to ``figures_dir`` (default ``<out stem>-figures/`` beside ``out``;
    none when the markdown goes to stdout without ``figures_dir``) and links them; CSV only
    writes them to ``figures_dir``. Without matplotlib the tables are still written and the
    report says what is missing.

    Raises
    ------
    ValueError
        On an unknown format.
    FileNotFoundError
        If a directory holds no results.
    """
    from mapfbench.figures import MissingDependencyError

    if fmt not in FORMATS:
        raise ValueError(f"unknown format {fmt!r}; choose one of {', '.join(FORMATS)}")
    rs = load_results(results)
    summary = summarize(rs)
    out_path = Path(out) if out is not None else None
    fig_dir = Path(figures_dir) if figures_dir is not None else None
    if fmt == "markdown" and fig_dir is None and out_path is not None:
        fig_dir = out_path.parent / f"{out_path.stem}-figures"
    want = figures and (fmt == "html" or fig_dir is not None) and not rs.runs.empty
    images: list[FigureImage] | None = None
    notes: list[str] = []
    files: list[Path] = []
    if want:
        try:
            images = draw_figures(rs)
        except MissingDependencyError as exc:
            notes.append(f"Figures not drawn: {exc}. The tables above are complete.")
            images = None
    if images is not None and fig_dir is not None:
        fig_dir.mkdir(parents=True, exist_ok=True)
        for img in images:
            p = fig_dir / f"{img.name}.png"
            p.write_bytes(img.png)
            files.append(p)
    if fmt == "csv":
        text = format_csv(summary)
    elif fmt == "html":
        text = format_html(summary, sources=rs.sources, figures=images, notes=notes)
    else:
        links = None
        if images is not None and fig_dir is not None:
            base = out_path.parent if out_path is not None else None
            links = [(img.title, _relative(fig_dir / f"{img.name}.png", base)) for img in images]
        text = _markdown_document(summary, rs.sources, links, notes)
    return ReportOutput(text, tuple(files), tuple(notes))


def _relative(path: Path, base: Path | None) -> str:
    if base is None:
        return path.as_posix()
    try:
        return path.resolve().relative_to(base.resolve()).as_posix()
    except ValueError:
        return path.resolve().as_posix()
