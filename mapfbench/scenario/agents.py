"""The ``[scenario.agents]`` table: placed agents, or scen files with ``rows`` and ``counts``."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from mapfbench.errors import FormatError
from mapfbench.scenario.build import file_scen
from mapfbench.scenario.checker import BAD, Checker, show
from mapfbench.scenario.spec import ROW_MODES, AgentSpec, MapSpec

__all__ = ["MAX_COUNTS", "agent_spec"]

_AGENT_KEYS = ("count", "counts", "manhattan", "scen", "rows")
_RANGE_KEYS = ("start", "stop", "step")
MAX_COUNTS = 1000
"""Scenarios one ``[[scenario]]`` may expand into with ``counts`` (a mistyped ``stop`` stays
cheap)."""


def agent_spec(
    ck: Checker, raw: dict[str, Any], w: tuple[Any, ...], map_spec: Any, instances: Any
) -> tuple[Any, tuple[int, ...] | None, Any]:
    """The ``[scenario.agents]`` table: the agents (BAD on a problem), the agent counts
    of ``counts`` (None without), and the number of instances (``rows = "first"`` makes
    it default to the number of scen files)."""
    at = (*w, "agents")
    table = ck.subtable(raw, "agents", w, _AGENT_KEYS, required=True)
    if table is BAD:
        return BAD, None, instances
    counts = _counts(ck, table, at)
    if "scen" in table:
        given = instances if "instances" in raw else None
        return _scen_agents(ck, table, at, map_spec, instances, given, counts)
    manhattan = ck.integer(table, "manhattan", at, default=None, minimum=1)
    if "rows" in table:
        ck.error((*at, "rows"), "scenario.agents.rows applies only with scen")
        return BAD, None, instances
    count = 0 if counts is not None else ck.integer(table, "count", at, minimum=1)
    if (
        manhattan not in (None, BAD)
        and isinstance(map_spec, MapSpec)
        and map_spec.generator is not None
        and manhattan > (map_spec.height or 0) + (map_spec.width or 0) - 2
    ):
        ck.error(
            (*at, "manhattan"),
            f"scenario.agents.manhattan = {manhattan} is impossible on a "
            f"{map_spec.height}x{map_spec.width} map (largest distance "
            f"{(map_spec.height or 0) + (map_spec.width or 0) - 2})",
        )
        return BAD, None, instances
    if count is BAD or manhattan is BAD or counts is BAD:
        return BAD, None, instances
    return AgentSpec(count, manhattan, None), counts, instances


def _counts(ck: Checker, table: dict[str, Any], at: tuple[Any, ...]) -> Any:
    """``counts``: an array of distinct integers >= 1, or a table ``{start, stop, step}``
    (``stop`` included); None when absent, BAD on a problem."""
    if "counts" not in table:
        return None
    where = (*at, "counts")
    if "count" in table:
        ck.error(where, "scenario.agents takes one of count / counts, got both")
        return BAD
    value = table["counts"]
    wrong = "scenario.agents.counts must be an array of integers >= 1 or {start, stop, step}"
    if isinstance(value, dict):
        before = len(ck.errors)
        ck.keys(value, _RANGE_KEYS, where)
        start = ck.integer(value, "start", where, minimum=1)
        stop = ck.integer(value, "stop", where, minimum=1)
        step = ck.integer(value, "step", where, default=1, minimum=1)
        if len(ck.errors) > before:
            return BAD
        if stop < start:
            ck.error(where, f"scenario.agents.counts: stop = {stop} is below start = {start}")
            return BAD
        counts = range(start, stop + 1, step)
        if len(counts) > MAX_COUNTS:
            ck.error(
                where,
                f"scenario.agents.counts gives {len(counts):,} counts, more than {MAX_COUNTS}",
            )
            return BAD
        return tuple(counts)
    if not isinstance(value, list) or not value or len(value) > MAX_COUNTS:
        ck.error(where, f"{wrong} (at most {MAX_COUNTS}), got {show(value)}")
        return BAD
    bad = [v for v in value if not isinstance(v, int) or isinstance(v, bool) or v < 1]
    if bad:
        ck.error(where, f"{wrong}, got {show(bad[0])}")
        return BAD
    twice = [v for i, v in enumerate(value) if v in value[:i]]
    if twice:
        ck.error(where, f"scenario.agents.counts lists {twice[0]} twice")
        return BAD
    return tuple(value)


def _scen_files(ck: Checker, table: dict[str, Any], at: tuple[Any, ...]) -> Any:
    """``scen``: one file or a non-empty array of them, each a path or ``movingai:NAME``;
    a tuple of absolute paths, or BAD."""
    value = table["scen"]
    where = (*at, "scen")
    if isinstance(value, str):
        path = ck.path_of(value, where, kind="scen")
        return BAD if path is BAD else (path,)
    if not isinstance(value, list) or not value or not all(isinstance(v, str) for v in value):
        ck.error(
            where,
            f"scenario.agents.scen must be a string or an array of strings, got {show(value)}",
        )
        return BAD
    paths = [ck.path_of(v, where, kind="scen", line=ck.loc.value_line(where, v)) for v in value]
    if any(p is BAD for p in paths):
        return BAD
    seen: dict[Path, str] = {}
    for text, path in zip(value, paths, strict=True):
        if path in seen:
            ck.error(
                where,
                f"scenario.agents.scen lists {text!r} twice",
                line=ck.loc.value_line(where, text),
            )
            return BAD
        seen[path] = text
    return tuple(paths)


def _scen_agents(
    ck: Checker,
    table: dict[str, Any],
    at: tuple[Any, ...],
    map_spec: Any,
    instances: Any,
    given: Any,
    counts: Any,
) -> tuple[Any, tuple[int, ...] | None, Any]:
    """The ``[scenario.agents]`` table at ``at`` that names scen files; ``given`` is the
    ``instances`` written in the scenario (None when defaulted)."""
    fail: tuple[Any, None, Any] = (BAD, None, instances)
    count = None if counts is not None else ck.integer(table, "count", at, default=None, minimum=1)
    default_rows = (
        "first" if counts is not None or isinstance(table["scen"], list) else "consecutive"
    )
    rows_mode = ck.string(table, "rows", at, default=default_rows, choices=ROW_MODES)
    if "manhattan" in table:
        ck.error((*at, "manhattan"), "scenario.agents.manhattan cannot be combined with scen")
        return fail
    if isinstance(map_spec, MapSpec) and map_spec.file is None:
        ck.error((*at, "scen"), "scenario.agents.scen needs a map file ([scenario.map] file = ...)")
        return fail
    paths = _scen_files(ck, table, at)
    if paths is BAD or count is BAD or counts is BAD or rows_mode is BAD:
        return fail
    lengths = []
    for path in paths:
        try:
            lengths.append(len(file_scen(path)))
        except FormatError as exc:
            ck.file_error(exc, (*at, "scen"))
            return fail
    if instances is BAD:
        return fail
    if rows_mode == "first":
        return _first_rows(ck, at, paths, lengths, given, count, counts)
    if len(paths) > 1:
        ck.error(
            (*at, "rows"),
            f'scenario.agents.rows = "consecutive" reads one scen file, got {len(paths)}; '
            'rows = "first" takes instance i from file i',
        )
        return fail
    rows = lengths[0]
    if count is None and counts is None:
        count = rows // instances
        if count == 0:
            ck.error(
                (*at, "scen"),
                f"scen file has {rows} rows, too few for {instances} instances",
            )
            return fail
    for k in counts or (count,):
        if instances * k > rows:
            ck.error(
                (*at, "counts" if counts is not None else "count"),
                f"{instances} instances x {k} agents need {instances * k} scen rows, "
                f"the scen file has {rows}",
            )
            return fail
    return AgentSpec(count or 0, None, paths[0], paths, "consecutive"), counts, instances


def _first_rows(
    ck: Checker,
    at: tuple[Any, ...],
    paths: tuple[Path, ...],
    lengths: list[int],
    given: Any,
    count: int | None,
    counts: tuple[int, ...] | None,
) -> tuple[Any, tuple[int, ...] | None, Any]:
    """``rows = "first"``: instance ``i`` is the first ``count`` rows of scen file ``i``."""
    instances = len(paths) if given is None else given
    if count is None and counts is None:
        ck.error(at, 'scenario.agents with rows = "first" needs count or counts')
        return BAD, None, instances
    if instances > len(paths):
        ck.error(
            (*at[:-1], "instances"),
            f'rows = "first" takes instance i from scen file i: {instances} instances '
            f"need {instances} scen files, got {len(paths)}",
        )
        return BAD, None, instances
    largest = max(counts or (count or 0,))
    for path, rows in zip(paths[:instances], lengths, strict=False):
        if rows < largest:
            ck.error(
                (*at, "counts" if counts is not None else "count"),
                f"{largest} agents need {largest} rows of each scen file, {path.name} has {rows}",
            )
            return BAD, None, instances
    return AgentSpec(count or 0, None, paths[0], paths, "first"), counts, instances
