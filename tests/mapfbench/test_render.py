"""Replays and animations of smoke runs: frames, exactness of the obstacles, guidance hook."""

from __future__ import annotations

import dataclasses
import shutil
import sys
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np
import pandas as pd
import pytest
from click.testing import CliRunner

from mapfbench.canvas import HEADER_PX, MIN_CELL, View, canvas_size, choose_view
from mapfbench.cli import main
from mapfbench.figures import MissingDependencyError
from mapfbench.grid import Grid
from mapfbench.render import frame_steps, render_gif, render_svg
from mapfbench.replay import (
    GUIDANCE_STAT,
    Replay,
    ReplayError,
    decode_guidance,
    encode_guidance,
    encode_run_guidance,
    guidance_at,
    load_replay,
)
from mapfbench.runner import run_suite
from mapfbench.scenario import load_suite
from mapfbench.solvers import parse_spec

REPO = Path(__file__).resolve().parents[2]
SMOKE = REPO / "scenarios" / "smoke.toml"
SVG_NS = "{http://www.w3.org/2000/svg}"


@pytest.fixture(scope="module")
def smoke(tmp_path_factory) -> tuple[Path, Path, Path]:
    """The smoke suite's replanning runs: recorded with dynamic.parquet, without it, and
    without it and without the chosen actions (``intended``, as results made before that
    column existed)."""
    root = tmp_path_factory.mktemp("smoke")
    recorded = root / "recorded"
    solvers = [parse_spec("global-replanning"), parse_spec("local-replanning")]
    run_suite(load_suite(SMOKE), recorded, solvers=solvers, record_dynamic=True)
    plain = root / "plain"
    plain.mkdir()
    for name in ("runs.parquet", "agents.parquet"):
        shutil.copy(recorded / name, plain / name)
    legacy = root / "legacy"
    legacy.mkdir()
    shutil.copy(recorded / "runs.parquet", legacy / "runs.parquet")
    agents = pd.read_parquet(recorded / "agents.parquet").drop(columns="intended")
    agents.to_parquet(legacy / "agents.parquet")
    return recorded, plain, legacy


def _runs(directory: Path, scenario: str) -> pd.DataFrame:
    runs = pd.read_parquet(directory / "runs.parquet")
    return runs[(runs.scenario == scenario) & (runs.status == "ok")]


def test_frame_steps_spread_frames_over_the_run():
    assert frame_steps(4).tolist() == [0, 1, 2, 3, 4]
    assert frame_steps(10, 3).tolist() == [0, 5, 10]
    assert frame_steps(10, 50).tolist() == list(range(11))
    steps = frame_steps(99, 7)
    assert len(set(steps.tolist())) == 7 and steps[0] == 0 and steps[-1] == 99
    with pytest.raises(ValueError):
        frame_steps(5, 1)


def test_gif_of_a_smoke_run_has_one_frame_per_step(smoke, tmp_path):
    pytest.importorskip("PIL")
    from PIL import Image

    recorded, _, _ = smoke
    rep = load_replay(recorded, "random-dynamic", 0, "local-replanning")
    assert rep.steps == int(_runs(recorded, "random-dynamic").query("instance == 0").steps.iloc[0])
    out = tmp_path / "run.gif"
    assert render_gif(rep, out, fps=5) == rep.steps + 1
    with Image.open(out) as im:
        assert im.n_frames == rep.steps + 1
        assert im.info["duration"] == 200
    assert render_gif(rep, out, frames=6) == 6
    with Image.open(out) as im:
        assert im.n_frames == 6


def test_svg_of_a_smoke_run_animates_every_frame(smoke, tmp_path):
    recorded, _, _ = smoke
    rep = load_replay(recorded, "regular-disappear", 1, "global-replanning")
    out = tmp_path / "run.svg"
    n = render_svg(rep, out, frames=9)
    assert n == 9
    root = ET.parse(out).getroot()
    assert root.get("data-frames") == "9" and root.get("data-steps") == str(rep.steps)
    agents = [g for g in root.iter(f"{SVG_NS}g") if g.get("class") == "agent"]
    assert len(agents) == rep.num_agents
    circle = agents[0].find(f"{SVG_NS}circle")
    assert circle is not None
    cx = next(a for a in circle if a.get("attributeName") == "cx")
    assert len(cx.get("values", "").split(";")) == 9 + 1  # every frame, then held
    # an agent that disappears at its goal fades out at its arrival frame
    assert any(a.get("attributeName") == "opacity" for a in agents[0])
    assert render_svg(rep, out) == rep.steps + 1


def test_replay_follows_the_recorded_paths_to_the_goals(smoke):
    recorded, _, _ = smoke
    rep = load_replay(recorded, "regular-disappear", 0, "local-replanning")
    agents = pd.read_parquet(recorded / "agents.parquet")
    mine = agents[
        (agents.scenario == "regular-disappear")
        & (agents.instance == 0)
        & (agents.solver == "local-replanning")
    ].sort_values("agent")
    for i, arrival in enumerate(mine.arrival_step):
        assert tuple(rep.positions[arrival, i]) == tuple(rep.goals[i])
        assert rep.present[arrival, i] and not rep.present[arrival + 1 :, i].any()
        assert rep.arrived[arrival:, i].all() and not rep.arrived[:arrival, i].any()
    steps = np.abs(np.diff(rep.positions, axis=0)).sum(axis=2)
    assert steps.max() <= 1  # one cell per step
    stay = load_replay(recorded, "regular-stay", 0, "global-replanning")
    assert stay.present.all() and stay.arrived[-1].all()


def test_chosen_actions_replay_the_obstacles_exactly(smoke):
    recorded, plain, _ = smoke
    for _, run in _runs(recorded, "random-dynamic").iterrows():
        key = ("random-dynamic", int(run.instance), run.solver)
        replay = load_replay(plain, *key)
        assert replay.exact and replay.source == "simulator", key
        assert np.array_equal(replay.dynamic, load_replay(recorded, *key).dynamic), key


def test_dynamic_obstacles_are_the_recorded_ones_or_flagged(smoke):
    recorded, _, plain = smoke
    runs = _runs(recorded, "random-dynamic")
    assert len(runs) == 6
    for _, run in runs.iterrows():
        key = ("random-dynamic", int(run.instance), run.solver)
        truth = load_replay(recorded, *key)
        assert truth.source == "dynamic.parquet" and truth.exact
        replay = load_replay(plain, *key)
        assert replay.source == "simulator"
        assert replay.dynamic.shape == truth.dynamic.shape
        same = np.all(replay.dynamic == truth.dynamic, axis=(1, 2))
        if replay.exact:
            assert same.all(), key  # a replay that claims to be exact is the run
        else:
            first = replay.approximate_from
            assert first is not None and same[:first].all(), key  # exact up to the flag
            assert any("--record-dynamic" in n for n in replay.notes)


def test_guidance_strings_round_trip_and_shrink():
    path = np.array([[3, 4], [3, 5], [3, 6], [4, 6]])
    text = encode_guidance([(0, path), (2, 2), (5, np.zeros((0, 2), dtype=int))])
    assert text == "0@3,4:2rd;2+2;5@"
    events = decode_guidance(text)
    assert np.array_equal(guidance_at(events, 0), path)
    assert np.array_equal(guidance_at(events, 3), path[2:])
    assert len(guidance_at(events, 5)) == 0
    with pytest.raises(ValueError, match="jumps"):
        encode_guidance([(0, np.array([[0, 0], [2, 0]]))])
    with pytest.raises(ValueError, match="not a guidance event"):
        decode_guidance("0@1,2:3x")


def test_recorded_guidance_is_drawn(smoke, tmp_path):
    recorded, _, _ = smoke
    d = tmp_path / "g"
    shutil.copytree(recorded, d)
    runs = pd.read_parquet(d / "runs.parquet")
    key = ("random-dynamic", 0, "local-replanning")
    start = load_replay(d, *key).starts[0]
    # a made-up guidance for agent 0: two cells down from its start, the first one consumed
    col = [(r, int(start[1])) for r in range(int(start[0]), int(start[0]) + 2)]
    guidance = encode_run_guidance({0: [(0, np.array(col)), (1, 1)]})
    sel = (runs.scenario == key[0]) & (runs.instance == key[1]) & (runs.solver == key[2])
    runs[GUIDANCE_STAT] = None
    runs.loc[sel, GUIDANCE_STAT] = guidance
    runs.to_parquet(d / "runs.parquet")  # pandas drops the provenance: name the suite
    rep = load_replay(d, *key, suite=SMOKE)
    assert rep.guidance is not None and len(rep.guidance) == rep.num_agents
    assert len(rep.guidance_cells(0)[0]) == 2 and len(rep.guidance_cells(1)[0]) == 1
    assert len(rep.guidance_cells(0)[1]) == 0
    out = tmp_path / "g.svg"
    render_svg(rep, out)
    root = ET.parse(out).getroot()
    guide = [
        r for r in root.iter(f"{SVG_NS}rect") if any(a.get("attributeName") == "opacity" for a in r)
    ]
    assert len(guide) == 2  # the two guidance cells, shown while they remain


def test_runs_without_paths_and_unknown_runs_are_refused(smoke, tmp_path):
    recorded, _, _ = smoke
    with pytest.raises(ReplayError, match="did you mean local-replanning"):
        load_replay(recorded, "random-dynamic", 0, "local-replaning")
    with pytest.raises(ReplayError, match="no instance 7"):
        load_replay(recorded, "random-dynamic", 7, "local-replanning")
    d = tmp_path / "nopaths"
    shutil.copytree(recorded, d)
    agents = pd.read_parquet(d / "agents.parquet")
    agents = agents[~((agents.scenario == "rooms-scen") & (agents.instance == 0))]
    agents.to_parquet(d / "agents.parquet")
    with pytest.raises(ReplayError, match="no recorded paths"):
        load_replay(d, "rooms-scen", 0, "global-replanning")


def test_gif_without_pillow_names_the_extra_and_svg_still_works(smoke, tmp_path, monkeypatch):
    recorded, _, _ = smoke
    rep = load_replay(recorded, "rooms-scen", 1, "global-replanning")
    monkeypatch.setitem(sys.modules, "PIL", None)
    with pytest.raises(MissingDependencyError, match=r"mapfbench\[plot\]"):
        render_gif(rep, tmp_path / "x.gif")
    assert render_svg(rep, tmp_path / "x.svg") == rep.steps + 1


def test_cli_render_writes_the_file_and_reports_frames(smoke, tmp_path):
    pytest.importorskip("PIL")
    recorded, _, plain = smoke
    out = tmp_path / "r.gif"
    args = ["render", str(recorded), "--scenario", "random-dynamic", "--instance", "1"]
    args += ["--solver", "local-replanning", "--frames", "4", "--fps", "2", "--out", str(out)]
    res = CliRunner().invoke(main, args)
    assert res.exit_code == 0, res.output
    assert res.output.startswith(f"wrote {out} (") and "; 4 frames" in res.output
    assert out.exists()
    res = CliRunner().invoke(main, [*args[:-1], str(tmp_path / "r.png")])
    assert res.exit_code == 2 and ".gif or an .svg" in res.output
    # --strict refuses a replay whose obstacles may drift from the run
    for inst in range(3):
        for solver in ("global-replanning", "local-replanning"):
            if not load_replay(plain, "random-dynamic", inst, solver).exact:
                strict = ["render", str(plain), "--scenario", "random-dynamic"]
                strict += ["--instance", str(inst), "--solver", solver, "--strict"]
                res = CliRunner().invoke(main, [*strict, "--out", str(tmp_path / "s.svg")])
                assert res.exit_code == 1 and "not exact" in res.output
                return
    pytest.skip("every smoke replay is exact; nothing to refuse")


def _big_replay() -> Replay:
    """A made-up run on a 100x100 map: one robot walks 30 cells right from (40, 20); two
    dynamic obstacles, one far from it."""
    blocked = np.zeros((100, 100), dtype=bool)
    blocked[::7, ::5] = True
    blocked[40, :] = False
    path = np.array([[[40, 20 + t]] for t in range(31)])
    steps = len(path)
    far = np.tile(np.array([[5, 5]]), (steps, 1))
    near = np.array([[41, 30 + min(t, 5)] for t in range(steps)])
    return Replay(
        scenario="big",
        instance=0,
        solver="x",
        grid=Grid(blocked),
        starts=path[0],
        goals=path[-1],
        at_goal="disappear",
        max_steps=60,
        positions=path,
        present=np.ones((steps, 1), dtype=bool),
        arrived=np.arange(steps)[:, None] == steps - 1,
        dynamic=np.stack([far, near], axis=1),
    )


def test_a_large_map_is_cropped_so_that_robots_stay_visible(tmp_path):
    rep = _big_replay()
    view = choose_view(rep)
    assert view.cell >= MIN_CELL >= 8  # a robot is a disc of at least 6 pixels
    assert view.cropped and (view.row0, view.col0) == (38, 18)
    assert (view.height, view.width) == (5, 35)  # the robot's cells, 2 around
    out = tmp_path / "big.svg"
    render_svg(rep, out, frames=4)
    root = ET.parse(out).getroot()
    assert root.get("data-cell") == str(view.cell)
    circle = next(root.iter(f"{SVG_NS}circle"))
    assert float(circle.get("r", "0")) * 2 >= 6
    (inner,) = [e for e in root.iter(f"{SVG_NS}svg") if e.get("class") == "map"]
    cs = view.cell
    assert inner.get("viewBox") == f"{18 * cs} {38 * cs} {35 * cs} {5 * cs}"
    legend = " ".join(t.text or "" for t in root.iter(f"{SVG_NS}text"))
    assert "robot" in legend and "dynamic obstacle" in legend
    assert "cropped to rows 38-42, cols 18-52 of 100x100" in legend
    # a given cell size draws the whole map
    assert choose_view(rep, 3) == View(0, 0, 100, 100, 3)
    # a small map is drawn whole, as before
    small = choose_view(dataclasses.replace(rep, grid=Grid(np.zeros((16, 16), dtype=bool))))
    assert small == View(0, 0, 16, 16, 26)


def test_a_large_map_gif_has_a_legend_and_the_cli_says_what_it_wrote(tmp_path):
    pytest.importorskip("PIL")
    from PIL import Image

    rep = _big_replay()
    view = choose_view(rep)
    out = tmp_path / "big.gif"
    assert render_gif(rep, out, frames=3) == 3
    with Image.open(out) as im:
        assert im.size == canvas_size(rep, view)
        frame = np.array(im.convert("RGB"))
    # the robot's disc at its start, at the cropped map's scale
    cs, top = view.cell, HEADER_PX
    y, x = top + (40 - view.row0) * cs + cs // 2, (20 - view.col0) * cs + cs // 2
    assert tuple(frame[y, x]) == (0x1F, 0x77, 0xB4)
    # below the map: the legend (its robot mark drawn in the first agent colour)
    legend = frame[top + view.height * cs :, :]
    assert ((legend == (0x1F, 0x77, 0xB4)).all(axis=2)).any()


def test_cli_render_of_a_large_map_names_the_file_size_and_crop(tmp_path, monkeypatch):
    import mapfbench.replay as replay

    rep = _big_replay()
    monkeypatch.setattr(replay, "load_replay", lambda *a, **k: rep)
    (tmp_path / "r").mkdir()
    out = tmp_path / "big.svg"
    args = ["render", str(tmp_path / "r"), "--scenario", "big", "--solver", "x"]
    res = CliRunner().invoke(main, [*args, "--out", str(out)])
    assert res.exit_code == 0, res.output
    width, height = canvas_size(rep, choose_view(rep))
    assert res.output == (
        f"wrote {out} ({width}x{height} px, 12 px per cell, cropped to the robots' region: "
        "rows 38-42, cols 18-52 of 100x100; 31 frames, 30 steps, obstacles from simulator)\n"
    )
