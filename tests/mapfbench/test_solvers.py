"""Solver registry: specs, parameters, close-match errors and plugin loading."""

from __future__ import annotations

import sys
import textwrap
import warnings
from pathlib import Path

import pytest

from mapfbench import solvers as reg
from mapfbench.errors import SolverError, UnknownSolverError
from mapfbench.solvers import Policy, parse_spec, register


@register("test-tunable")
class Tunable(Policy):
    observability = "global"

    def __init__(self, *, w: float = 1.5, depth: int = 3, greedy: bool = False, tag: str = "x"):
        self.w, self.depth, self.greedy, self.tag = w, depth, greedy, tag


def test_builtin_solvers_are_registered_through_entry_points():
    names = reg.available()
    for name in ("astar", "global-replanning", "local-replanning"):
        assert name in names, sorted(names)
    assert names["astar"].kind == "planner"
    assert names["local-replanning"].observability == "local"


def test_spec_without_parameters_has_the_bare_name_as_label():
    spec = parse_spec("test-tunable")
    assert spec.label == "test-tunable" and spec.params == ()


def test_spec_parameters_are_coerced_by_annotation_and_sorted():
    spec = parse_spec("test-tunable:w=1.03,greedy=true,depth=7")
    assert spec.kwargs() == {"w": 1.03, "greedy": True, "depth": 7}
    assert spec.label == "test-tunable:depth=7,greedy=true,w=1.03"
    solver = reg.make(spec)
    assert isinstance(solver, Tunable) and solver.w == 1.03 and solver.depth == 7


def test_parameters_are_listed_with_types_and_defaults():
    params = reg.get("test-tunable").parameters
    assert [(p.name, p.type, p.default) for p in params.values()] == [
        ("w", float, 1.5),
        ("depth", int, 3),
        ("greedy", bool, False),
        ("tag", str, "x"),
    ]


def test_unknown_solver_lists_close_matches():
    with pytest.raises(UnknownSolverError) as err:
        parse_spec("astr")
    assert "did you mean astar" in str(err.value)


def test_unknown_parameter_lists_close_matches():
    with pytest.raises(SolverError, match=r"no parameter 'dpeth'.*did you mean depth"):
        parse_spec("test-tunable:dpeth=3")


def test_bad_parameter_value_names_the_type():
    with pytest.raises(SolverError, match="depth expects int, got 'deep'"):
        parse_spec("test-tunable:depth=deep")


def test_malformed_spec_item():
    with pytest.raises(SolverError, match="expected key=value"):
        parse_spec("test-tunable:depth")


def test_a_parameter_given_twice_is_an_error():
    with pytest.raises(SolverError, match="'depth' given twice"):
        parse_spec("test-tunable:depth=1,depth=2")


@register("test-checked")
class Checked(Policy):
    """A policy whose constructor checks its value.

    More text that is not the description.
    """

    observability = "global"

    def __init__(self, *, w: float = 1.5):
        if w < 1:
            raise ValueError(f"w must be at least 1, got {w}\n(second line)")


def test_a_value_the_constructor_rejects_is_one_line_naming_the_spec():
    with pytest.raises(SolverError) as caught:
        reg.make("test-checked:w=0.5")
    assert str(caught.value) == "solver 'test-checked:w=0.5': w must be at least 1, got 0.5"


def test_description_is_the_docstrings_first_sentence():
    assert reg.get("test-checked").description == "A policy whose constructor checks its value."
    assert reg.get("cbs").description.startswith("Optimal conflict-based search (Sharon et al.")


def test_register_rejects_non_solvers():
    with pytest.raises(TypeError):
        register("nope")(object)  # type: ignore[type-var]


def _fake_distribution(root: Path, name: str, entry_points: str) -> None:
    info = root / f"{name}-0.1.dist-info"
    info.mkdir(parents=True)
    (info / "METADATA").write_text(f"Metadata-Version: 2.1\nName: {name}\nVersion: 0.1\n")
    (info / "entry_points.txt").write_text(textwrap.dedent(entry_points))


def test_broken_plugin_warns_and_the_others_still_load(tmp_path, monkeypatch):
    _fake_distribution(
        tmp_path,
        "broken_plugin",
        """
        [mapfbench.solvers]
        broken = no_such_module_anywhere:Solver
        """,
    )
    monkeypatch.syspath_prepend(str(tmp_path))
    reg.clear_cache()
    try:
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("always")
            names = reg.available()
        assert "broken" not in names
        assert "astar" in names
        assert any("broken" in str(w.message) for w in caught)
    finally:
        sys.path.remove(str(tmp_path)) if str(tmp_path) in sys.path else None
        reg.clear_cache()
