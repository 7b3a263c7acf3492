"""The G2RL paper's two ablations (field of view, history length N_t): ours beside the paper's.

Usage::

    python scripts/ablations.py fov results/ablation-fov [--figure docs/img/ablation-fov.png]
    python scripts/ablations.py nt results/ablation-nt [--figure PNG] [--seed 0]
    python scripts/ablations.py [fov|nt] --quick   # seconds: copies of g2rl.pt, one instance

Prints markdown for docs/reproduction.md: per group (Random-50/100/150) and model, our moving
cost beside the paper's (``scenarios/paper/published/ablation_fov.csv``, ``ablation_nt.csv``);
paired bootstrap intervals of one model minus the next
(:func:`mapfbench.paired.paired_differences`); and the paper's findings with a verdict
computed from those intervals. A model is a solver label whose ``checkpoint=`` file is
``fovN.pt`` (``ntN.pt``) in any directory; the plain ``g2rl`` label (the shipped g2rl.pt)
gets a row of its own after each group's models. ``--figure`` needs matplotlib (the ``[plot]``
extra).
"""

from __future__ import annotations

import argparse
import math
import re
import shutil
import sys
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any, NamedTuple, NoReturn

import numpy as np
import pandas as pd
from _quick import PAPER_SUITES, shipped_checkpoint, tiny_results

from mapfbench.errors import MapfbenchError
from mapfbench.figures import SOLVER_COLORS, MissingDependencyError, require_matplotlib
from mapfbench.paired import ALL, paired_differences
from mapfbench.report import summarize
from mapfbench.resultsets import ResultSet, load_results

__all__ = [
    "KINDS",
    "Kind",
    "Verdict",
    "ablation_cells",
    "all_interval",
    "below_zero_verdict",
    "comparisons",
    "draw_figure",
    "falls_verdict",
    "findings",
    "format_cells",
    "format_comparisons",
    "is_main",
    "little_verdict",
    "main",
    "model_labels",
    "model_of",
    "paper_agreement",
    "report",
]

PAPER = PAPER_SUITES / "published"
"""The paper's published figures, shipped in the repository."""
COST = "moving_cost_mean"
"""The runs' column that ``paired_differences`` compares for ``moving_cost``."""
CONFIDENCE = 0.95
RESAMPLES = 10_000
LITTLE = 0.02
"""A mean difference of at most this much moving cost "changes little" whatever its interval."""
AGREE = 0.05
"""A cell of ours within this much moving cost of the paper's agrees with it."""
MISSING = "—"
MAIN = "g2rl.pt"
"""The value column's text on the shipped main model's rows."""
_MODEL = re.compile(r"(?:^|[/\\:])(fov|nt)(\d+)\.pt$")
_TAG = re.compile(r"@[^/\\:,=]*$")
"""The ``@directory`` suffix that :func:`mapfbench.resultsets.load_results` gives a label
that two directories hold."""


class Kind(NamedTuple):
    """One ablation: the paper's table, its models and the findings checked on it."""

    name: str
    column: str
    """The model's column in the paper's CSV file."""
    title: str
    axis: str
    values: tuple[int, ...]
    main: int
    """The value of the paper's main model (and of the shipped g2rl.pt)."""
    span: tuple[int, int]
    """The comparison (larger, smaller) beyond the consecutive ones."""
    little: tuple[int, int]
    """The comparison the paper says changes little."""

    @property
    def paper_file(self) -> Path:
        return PAPER / f"ablation_{self.name}.csv"


KINDS = {
    "fov": Kind(
        "fov", "fov", "FOV", "field of view (cells)", (7, 9, 11, 13, 15), 15, (13, 7), (15, 13)
    ),
    "nt": Kind("nt", "n_t", "N_t", "history length N_t (frames)", (1, 2, 3, 4), 4, (4, 1), (4, 3)),
}
"""The two ablations of the paper, by the name the command line uses."""


class Verdict(NamedTuple):
    """A paper finding checked on our intervals: ``holds`` is None where we cannot tell."""

    holds: bool | None
    why: str

    @property
    def word(self) -> str:
        return {True: "holds", False: "does not hold", None: "cannot tell"}[self.holds]


# -- labels --------------------------------------------------------------------------------


def _checkpoint(label: str) -> str | None:
    """The ``checkpoint=`` value of a solver label, or None."""
    _, _, params = _TAG.sub("", label).partition(":")
    for item in params.split(","):
        key, eq, value = item.partition("=")
        if eq and key.strip() == "checkpoint":
            return value.strip()
    return None


def model_of(label: str, kind: str) -> int | None:
    """The ablation value (FOV, N_t) of the model a solver label runs, or None.

    Parameters
    ----------
    label : str
        A solver label of the results (``g2rl:checkpoint=shipped:ablation/fov7.pt``).
    kind : str
        ``fov`` or ``nt``: labels of the other kind give None.

    Examples
    --------
    >>> model_of("g2rl:checkpoint=shipped:ablation/fov7.pt", "fov")
    7
    >>> model_of("g2rl:checkpoint=/tmp/x/nt3.pt,threads=1", "nt")
    3
    >>> model_of("g2rl:checkpoint=/tmp/x/nt3.pt", "fov") is None
    True
    >>> model_of("g2rl", "fov") is None
    True
    """
    checkpoint = _checkpoint(label)
    hit = _MODEL.search(checkpoint) if checkpoint else None
    if hit is None or hit.group(1) != kind:
        return None
    return int(hit.group(2))


def is_main(label: str) -> bool:
    """Whether a solver label runs the shipped main model: ``g2rl`` with no other checkpoint.

    Examples
    --------
    >>> is_main("g2rl"), is_main("g2rl@ablation-fov"), is_main("g2rl:threads=1")
    (True, True, True)
    >>> is_main("g2rl:checkpoint=shipped:ablation/fov15.pt"), is_main("g2rl-naive")
    (False, False)
    """
    bare = re.split(r"[:@]", label, maxsplit=1)[0]
    return bare == "g2rl" and _checkpoint(label) in (None, "", f"shipped:{MAIN}")


def model_labels(labels: Sequence[str], kind: Kind) -> dict[int, str]:
    """Each model value of ``kind`` and the first label that runs it.

    Examples
    --------
    >>> model_labels(["g2rl", "g2rl:checkpoint=a/fov9.pt", "g2rl:checkpoint=a/nt1.pt"],
    ...              KINDS["fov"])
    {9: 'g2rl:checkpoint=a/fov9.pt'}
    """
    out: dict[int, str] = {}
    for label in labels:
        value = model_of(label, kind.name)
        if value is not None:
            out.setdefault(value, label)
    return dict(sorted(out.items()))


def _main_label(labels: Sequence[str]) -> str | None:
    return next((s for s in labels if is_main(s)), None)


# -- the table -----------------------------------------------------------------------------


def _cell(summary: pd.DataFrame, scenario: str, label: str | None, metric: str) -> pd.Series:
    hit = summary[
        (summary["scenario"] == scenario)
        & (summary["solver"] == label)
        & (summary["metric"] == metric)
    ]
    return hit.iloc[0] if len(hit) else pd.Series({"mean": math.nan, "std": math.nan, "n": 0})


def ablation_cells(
    summary: pd.DataFrame,
    models: Mapping[int, str],
    main: str | None,
    kind: Kind,
    paper: pd.DataFrame,
) -> pd.DataFrame:
    """One row per (group, model) of the paper's table, then the main model's per group.

    Parameters
    ----------
    summary : pandas.DataFrame
        :func:`mapfbench.report.summarize` of the results.
    models : mapping
        Model value to solver label (:func:`model_labels`).
    main : str or None
        The label of the shipped g2rl.pt, if the results have it.
    kind : Kind
    paper : pandas.DataFrame
        The paper's CSV file (columns ``group``, ``kind.column``, ``moving_cost_mean``).

    Returns
    -------
    pandas.DataFrame
        Columns ``group``, ``model`` (the value, or ``g2rl.pt``), ``value``, ``label`` (None
        where not run), ``mean``, ``std``, ``n`` (moving cost over the robots that arrived),
        ``success``, ``runs`` and ``paper``; NaN where a figure is missing.
    """
    rows = []
    for group in dict.fromkeys(paper["group"]):
        ref = paper[paper["group"] == group].set_index(kind.column)["moving_cost_mean"]
        entries = [(str(v), v, models.get(v)) for v in kind.values]
        for model, value, label in [*entries, (MAIN, kind.main, main)]:
            cost = _cell(summary, str(group).lower(), label, "moving_cost")
            ok = _cell(summary, str(group).lower(), label, "success_rate")
            rows.append(
                {
                    "group": group,
                    "model": model,
                    "value": value,
                    "label": label,
                    "mean": float(cost["mean"]),
                    "std": float(cost["std"]),
                    "n": int(cost["n"]),
                    "success": float(ok["mean"]),
                    "runs": int(ok["n"]),
                    "paper": float(ref.get(value, math.nan)),
                }
            )
    return pd.DataFrame(rows)


def _num(x: float, fmt: str = "{:.2f}") -> str:
    return MISSING if math.isnan(x) else fmt.format(x)


def format_cells(cells: pd.DataFrame, kind: Kind) -> str:
    """The markdown table of :func:`ablation_cells`."""
    out = [
        f"| group | {kind.title} | moving cost: ours (std) | paper | ours - paper "
        "| success: ours | runs |",
        "|---|---|---|---|---|---|---|",
    ]
    for r in cells.to_dict("records"):
        mean, paper = float(r["mean"]), float(r["paper"])
        ours = MISSING if math.isnan(mean) else f"{mean:.2f} ({_num(float(r['std']))})"
        out.append(
            f"| {r['group']} | {r['model']} | {ours} | {_num(paper)} "
            f"| {_num(mean - paper, '{:+.2f}')} | {_num(float(r['success']), '{:.0%}')} "
            f"| {r['runs'] or MISSING} |"
        )
    return "\n".join(out) + "\n"


def paper_agreement(cells: pd.DataFrame, tolerance: float = AGREE) -> list[str]:
    """Per group, whether each cell of ours is within ``tolerance`` of the paper's, and the
    count over the cells with both figures.

    Examples
    --------
    >>> cells = pd.DataFrame({"group": ["R", "R", "R"], "model": ["7", "9", "g2rl.pt"],
    ...                       "mean": [1.50, 1.42, float("nan")], "paper": [1.49, 1.35, 1.2]})
    >>> print("\\n".join(paper_agreement(cells)))
    Within 0.05 of the paper's moving cost: 1 of 2 cells with both figures.
    - R: 7 yes (+0.010), 9 no (+0.070), g2rl.pt —
    """
    lines, close, both = [], 0, 0
    for group, grp in cells.groupby("group", sort=False):
        parts = []
        for r in grp.to_dict("records"):
            gap = float(r["mean"]) - float(r["paper"])
            if math.isnan(gap):
                parts.append(f"{r['model']} {MISSING}")
                continue
            both += 1
            yes = abs(round(gap, 9)) <= tolerance  # 1.30 - 1.35 is -0.05000000000000004
            close += yes
            parts.append(f"{r['model']} {'yes' if yes else 'no'} ({gap:+.3f})")
        lines.append(f"- {group}: {', '.join(parts)}")
    head = (
        f"Within {tolerance:g} of the paper's moving cost: {close} of {both} cells "
        "with both figures."
    )
    return [head, *lines]


# -- paired differences --------------------------------------------------------------------


def comparisons(kind: Kind) -> list[tuple[int, int]]:
    """The (larger, smaller) model pairs compared: each consecutive one, then ``kind.span``.

    Examples
    --------
    >>> comparisons(KINDS["nt"])
    [(2, 1), (3, 2), (4, 3), (4, 1)]
    """
    return [*zip(kind.values[1:], kind.values[:-1], strict=True), kind.span]


def _paired(
    rs: ResultSet, models: Mapping[int, str], kind: Kind, rng: np.random.Generator
) -> dict[tuple[int, int], pd.DataFrame | None]:
    """Each comparison's paired table (larger minus smaller), None where a model is missing."""
    out: dict[tuple[int, int], pd.DataFrame | None] = {}
    for hi, lo in comparisons(kind):
        if hi not in models or lo not in models:
            out[hi, lo] = None
            continue
        out[hi, lo] = paired_differences(
            rs,
            models[hi],
            models[lo],
            metrics=("moving_cost", "success"),
            confidence=CONFIDENCE,
            resamples=RESAMPLES,
            rng=rng,
        )
    return out


def _interval(r: Mapping[Any, Any], metric: str) -> str:
    diff, low, high = float(r["difference"]), float(r["ci_low"]), float(r["ci_high"])
    if math.isnan(diff):
        return MISSING
    if metric == "success":  # percentage points
        return f"{100 * diff:+.1f} [{100 * low:+.1f}, {100 * high:+.1f}] pts"
    return f"{diff:+.3f} [{low:+.3f}, {high:+.3f}]"


def _verdict_text(verdict: str, hi: int, kind: Kind) -> str:
    # the paired table's solver is the larger model of the comparison
    return verdict.replace("solver", f"{kind.title} {hi}")


def format_comparisons(
    tables: Mapping[tuple[int, int], pd.DataFrame | None], kind: Kind, metric: str
) -> str:
    """A markdown table of one metric (``moving_cost_mean`` or ``success``) of the paired
    tables: one row per comparison and group, the ``all`` row pooling the groups."""
    groups = {g.lower(): g for g in pd.read_csv(kind.paper_file)["group"]}
    out = [
        "| comparison | group | pairs | difference [95% CI] | verdict |",
        "|---|---|---|---|---|",
    ]
    for (hi, lo), table in tables.items():
        name = f"{hi} - {lo}"
        if table is None:
            missing = ", ".join(f"{kind.title} {v}" for v in (hi, lo))
            out.append(f"| {name} | {MISSING} | 0 | {MISSING} | not run (needs {missing}) |")
            continue
        for r in table[table["metric"] == metric].to_dict("records"):
            sc = str(r["scenario"])
            group = f"**{ALL}**" if sc == ALL else groups.get(sc, sc)
            out.append(
                f"| {name} | {group} | {r['pairs']} | {_interval(r, metric)} "
                f"| {_verdict_text(str(r['verdict']), hi, kind)} |"
            )
    return "\n".join(out) + "\n"


# -- the paper's findings ------------------------------------------------------------------


class _Interval(NamedTuple):
    difference: float
    low: float
    high: float


def all_interval(table: pd.DataFrame | None, metric: str = COST) -> _Interval | None:
    """The pooled (``all``) difference and interval of a paired table, None if it has none."""
    if table is None:
        return None
    hit = table[(table["scenario"] == ALL) & (table["metric"] == metric)]
    if hit.empty or math.isnan(float(hit["difference"].iloc[0])):
        return None
    r = hit.iloc[0]
    return _Interval(float(r["difference"]), float(r["ci_low"]), float(r["ci_high"]))


def _ci(iv: _Interval) -> str:
    return f"{iv.difference:+.3f} [{iv.low:+.3f}, {iv.high:+.3f}]"


def falls_verdict(
    tables: Mapping[tuple[int, int], pd.DataFrame | None],
    steps: Sequence[tuple[int, int]],
    span: tuple[int, int],
) -> Verdict:
    """Moving cost falls along ``steps``: each step's ``all`` difference is at most 0 and the
    ``span`` interval lies below 0. The steps that rise are named."""
    missing = [f"{a} - {b}" for a, b in [*steps, span] if all_interval(tables.get((a, b))) is None]
    if missing:
        return Verdict(None, f"no paired runs for {', '.join(missing)}")
    rising = []
    for a, b in steps:
        iv = all_interval(tables[a, b])
        assert iv is not None
        if iv.difference > 0:
            rising.append(f"{a} - {b} rises ({_ci(iv)})")
    whole = all_interval(tables[span])
    assert whole is not None
    problems = list(rising)
    if whole.high >= 0:
        problems.append(f"the {span[0]} - {span[1]} interval {_ci(whole)} is not below 0")
    if problems:
        return Verdict(False, "; ".join(problems))
    return Verdict(
        True,
        f"no step rises, {span[0]} - {span[1]} = {_ci(whole)} below 0",
    )


def below_zero_verdict(table: pd.DataFrame | None, comparison: tuple[int, int]) -> Verdict:
    """The larger model is cheaper: the ``all`` interval of ``comparison`` lies below 0."""
    iv = all_interval(table)
    name = f"{comparison[0]} - {comparison[1]}"
    if iv is None:
        return Verdict(None, f"no paired runs for {name}")
    where = "below 0" if iv.high < 0 else "not below 0"
    return Verdict(iv.high < 0, f"{name} = {_ci(iv)}, {where}")


def little_verdict(
    table: pd.DataFrame | None, comparison: tuple[int, int], tolerance: float = LITTLE
) -> Verdict:
    """Little change: the ``all`` interval of ``comparison`` contains 0 or the mean difference
    is at most ``tolerance`` either way."""
    iv = all_interval(table)
    name = f"{comparison[0]} - {comparison[1]}"
    if iv is None:
        return Verdict(None, f"no paired runs for {name}")
    zero = iv.low <= 0 <= iv.high
    small = abs(iv.difference) <= tolerance
    if zero:
        why = "the interval contains 0"
    elif small:
        why = f"|difference| ≤ {tolerance:g}"
    else:
        why = f"the interval excludes 0 and |difference| > {tolerance:g}"
    return Verdict(zero or small, f"{name} = {_ci(iv)}: {why}")


def findings(tables: Mapping[tuple[int, int], pd.DataFrame | None], kind: Kind) -> list[str]:
    """One markdown line per finding of the paper, its verdict from the ``all`` intervals."""
    hi, lo = kind.little
    little = little_verdict(tables.get(kind.little), kind.little)
    little_rule = f"the {hi} - {lo} `all` 95% interval contains 0 or |difference| ≤ {LITTLE:g}"
    if kind.name == "fov":
        end, start = kind.span
        steps = [(a, b) for a, b in comparisons(kind)[:-1] if a <= end]
        first = falls_verdict(tables, steps, kind.span)
        claims = [
            (
                f"moving cost falls as FOV grows from {start} to {end}",
                "each consecutive step's `all` difference ≤ 0 and the "
                f"{end} - {start} `all` 95% interval below 0",
                first,
            ),
            (f"changes little from {lo} to {hi}", little_rule, little),
        ]
    else:
        big, small = kind.span
        claims = [
            (
                f"N_t = {small} is clearly worse than {big}",
                f"the {big} - {small} `all` 95% interval below 0",
                below_zero_verdict(tables.get(kind.span), kind.span),
            ),
            (f"{lo} to {hi} changes little", little_rule, little),
        ]
    return [
        f'- "{claim}" (paper): **{v.word}** — {v.why} (rule: {rule})' for claim, rule, v in claims
    ]


# -- the figure ----------------------------------------------------------------------------


def _half_width(std: pd.Series, n: pd.Series) -> np.ndarray:
    """Half the normal-approximation 95% interval of a mean from its std and count."""
    n_ = n.to_numpy(float)
    with np.errstate(divide="ignore", invalid="ignore"):
        half = 1.96 * std.to_numpy(float) / np.sqrt(n_)
    return np.where(n_ > 0, np.nan_to_num(half), np.nan)


def draw_figure(cells: pd.DataFrame, kind: Kind) -> Any:
    """Moving cost vs the model's value, one colour per group: ours solid with 95% error bars
    of the mean, the paper's dashed, the shipped g2rl.pt a star beside the main value.

    Returns
    -------
    matplotlib.figure.Figure
    """
    mfig = require_matplotlib()
    fig = mfig.Figure(figsize=(6.4, 4.8), layout="constrained")
    ax = fig.subplots()
    step = min(np.diff(kind.values))
    handles: list[Any] = []  # per group ours, the paper's, g2rl.pt (matplotlib: lines first)
    for i, (group, grp) in enumerate(cells.groupby("group", sort=False)):
        color = SOLVER_COLORS[i % len(SOLVER_COLORS)]
        models = grp[grp["model"] != MAIN]
        ours = models[models["mean"].notna()]
        if not ours.empty:
            handles.append(
                ax.errorbar(
                    ours["value"],
                    ours["mean"],
                    yerr=_half_width(ours["std"], ours["n"]),
                    color=color,
                    marker="o",
                    markersize=5,
                    linewidth=1.6,
                    capsize=3,
                    label=f"{group}: ours",
                )
            )
        handles += ax.plot(
            models["value"],
            models["paper"],
            color=color,
            linestyle="--",
            linewidth=1.2,
            label=f"{group}: paper",
        )
        shipped = grp[(grp["model"] == MAIN) & grp["mean"].notna()]
        if not shipped.empty:
            # beside the main model's point, not on it
            handles.append(
                ax.errorbar(
                    shipped["value"] + 0.15 * step,
                    shipped["mean"],
                    yerr=_half_width(shipped["std"], shipped["n"]),
                    color=color,
                    marker="*",
                    markersize=11,
                    linestyle="none",
                    capsize=3,
                    label=f"{group}: {MAIN}",
                )
            )
    ax.set_xticks(list(kind.values))
    ax.set_xlabel(kind.axis)
    ax.set_ylabel("moving cost (steps / Manhattan distance)")
    ax.set_title(f"G2RL ablation: {kind.axis.split(' (')[0]}, random map")
    ax.grid(alpha=0.3)
    # below the axes: inside, the legend hides the FOV 7 points
    fig.legend(handles=handles, fontsize=7, ncols=3, loc="outside lower center")
    return fig


# -- the command ---------------------------------------------------------------------------


def _fail(message: str) -> NoReturn:
    print(f"ablations.py: error: {message}", file=sys.stderr)
    raise SystemExit(2)


def report(dirs: Sequence[str], kind: Kind, *, seed: int = 0, figure: Path | None = None) -> str:
    """The markdown of the ablation ``kind`` on the results directories ``dirs``."""
    try:
        rs = load_results(list(dirs))
    except (FileNotFoundError, MapfbenchError) as exc:
        _fail(str(exc).splitlines()[0])
    labels = list(dict.fromkeys(map(str, rs.runs["solver"])))
    models = model_labels(labels, kind)
    if not models:
        where = ", ".join(map(str, dirs))
        _fail(
            f"no {kind.name} model in {where} (no label's checkpoint= file is {kind.name}N.pt); "
            f"its labels: {', '.join(labels) or 'none'}"
        )
    paper = pd.read_csv(kind.paper_file)
    cells = ablation_cells(summarize(rs), models, _main_label(labels), kind, paper)
    try:
        tables = _paired(rs, models, kind, np.random.default_rng(seed))
    except MapfbenchError as exc:
        _fail(str(exc).splitlines()[0])
    out = [
        f"**{kind.title} ablation** (results: {', '.join(map(str, dirs))}): moving cost over "
        f"the robots that reached their goal, mean (std); paper: its table "
        f"({kind.paper_file.relative_to(PAPER_SUITES.parents[1])}).",
        "",
        format_cells(cells, kind),
        f"**Paired differences**, larger {kind.title} minus smaller over the same instances, "
        f"{CONFIDENCE:.0%} bootstrap interval ({RESAMPLES:,} resamples, seed {seed}); "
        "moving cost over the instances both solved:",
        "",
        "Moving cost:",
        "",
        format_comparisons(tables, kind, COST),
        "Success (percentage points):",
        "",
        format_comparisons(tables, kind, "success"),
        "**The paper's findings**, on the `all` rows of the moving cost:",
        "",
        *findings(tables, kind),
        "",
        *paper_agreement(cells),
    ]
    if figure is not None:
        figure.parent.mkdir(parents=True, exist_ok=True)
        draw_figure(cells, kind).savefig(figure, dpi=150)
        out += ["", f"Figure: {figure}"]
    return "\n".join(out) + "\n"


def quick(kind: Kind, seed: int) -> str:
    """The report on one instance of the suite's first scenario, models copied from g2rl.pt."""
    picks = (
        (kind.values[0], kind.span[0], kind.values[-1])
        if kind.name == "fov"
        else (kind.values[0], kind.values[-2], kind.values[-1])
    )
    with tempfile.TemporaryDirectory() as tmp:
        models = Path(tmp) / "models"
        models.mkdir()
        for v in picks:
            shutil.copy(shipped_checkpoint(), models / f"{kind.name}{v}.pt")
        solvers = [f"g2rl:checkpoint={models}/{kind.name}{v}.pt" for v in picks]
        suite = PAPER_SUITES / f"ablation_{kind.name}.toml"
        out = tiny_results(Path(tmp) / "results", [*solvers, "g2rl"], path=suite)
        note = (
            f"Quick mode: the {kind.title} models {', '.join(map(str, picks))} are copies of "
            f"{MAIN}, run on one instance, so its figures mean nothing.\n\n"
        )
        try:
            require_matplotlib()
        except MissingDependencyError as exc:  # CI without the [plot] extra: no figure
            return note + report([str(out)], kind, seed=seed) + f"\nNo figure: {exc}\n"
        return note + report([str(out)], kind, seed=seed, figure=Path(tmp) / "ablation.png")


def main(argv: list[str] | None = None) -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("kind", nargs="?", choices=list(KINDS), help="fov or nt")
    parser.add_argument("results", nargs="*", help="results directories (mapfbench run --out)")
    parser.add_argument("--figure", type=Path, help="write the figure to this PNG file")
    parser.add_argument(
        "--seed", type=int, default=0, help="seed of the bootstrap (default: %(default)s)"
    )
    parser.add_argument(
        "--quick",
        action="store_true",
        help="the ablation (default fov) on copies of g2rl.pt, one instance (CI)",
    )
    args = parser.parse_args(argv)
    if args.quick:
        print(quick(KINDS[args.kind or "fov"], args.seed), end="")
        return
    if args.kind is None or not args.results:
        parser.error(
            "give the ablation (fov or nt) and one or more results directories, or --quick"
        )
    if args.figure is not None:
        try:  # before the bootstrap, not after
            require_matplotlib()
        except MissingDependencyError as exc:
            _fail(str(exc))
    print(report(args.results, KINDS[args.kind], seed=args.seed, figure=args.figure), end="")


if __name__ == "__main__":
    main()
