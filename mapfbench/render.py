"""Animations of one replayed run: an animated GIF (Pillow) or an SVG with SMIL animation."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from mapfbench.canvas import (
    AGENT_COLORS,
    DYNAMIC,
    DYNAMIC_EDGE,
    FREE,
    GRIDLINE,
    HEADER,
    HEADER_PX,
    MIN_CELL,
    STATIC,
    TEXT,
    WARN,
    View,
    agent_color,
    canvas_size,
    choose_view,
    dark,
    default_cell_size,
    frame_steps,
    hex_color,
    legend_marks,
    light,
    rgb,
)
from mapfbench.figures import MissingDependencyError
from mapfbench.replay import Replay

__all__ = [
    "AGENT_COLORS",
    "MIN_CELL",
    "MissingDependencyError",
    "View",
    "canvas_size",
    "choose_view",
    "default_cell_size",
    "frame_steps",
    "render",
    "render_gif",
    "render_svg",
]


def _title(rep: Replay) -> str:
    return f"{rep.scenario} #{rep.instance} · {rep.solver}"


def _status(rep: Replay, t: int) -> str:
    reached = int(rep.arrived[t].sum())
    return f"t = {t}/{rep.steps} · reached {reached}/{rep.num_agents}"


def _approx(rep: Replay, t: int) -> bool:
    return rep.approximate_from is not None and t >= rep.approximate_from


def _view(rep: Replay, fps: float, cell: int | None) -> View:
    """The view of a drawing of ``rep`` (:func:`choose_view`), once ``fps`` is checked."""
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return choose_view(rep, cell)


# -- GIF -----------------------------------------------------------------------------------


def _pillow() -> Any:
    try:
        from PIL import Image, ImageDraw, ImageFont
    except ImportError:
        raise MissingDependencyError(
            "writing a GIF needs Pillow: pip install 'mapfbench[plot]' (or write an .svg)"
        ) from None
    return Image, ImageDraw, ImageFont


def _font(image_font: Any, size: int) -> Any:
    try:
        return image_font.load_default(size=size)
    except (TypeError, OSError):  # Pillow < 10.1 or without FreeType: the bitmap font
        return image_font.load_default()


def render_gif(
    rep: Replay,
    path: str | Path,
    *,
    frames: int | None = None,
    fps: float = 4.0,
    cell: int | None = None,
    hold: float = 1.0,
) -> int:
    """Write the run as an animated GIF; returns the number of frames.

    Parameters
    ----------
    rep : Replay
        From :func:`mapfbench.replay.load_replay`.
    frames : int, optional
        Frames to draw, evenly spaced over the run (default: one per step).
    fps : float
        Frames per second.
    cell : int, optional
        Pixels per cell, the whole map drawn (default: :func:`mapfbench.canvas.choose_view`,
        which crops a large map to the robots' region).
    hold : float
        Extra seconds the last frame stays before the loop restarts.
    """
    view = _view(rep, fps, cell)
    cs = view.cell
    image, image_draw, image_font = _pillow()
    top = HEADER_PX
    font = _font(image_font, 12)
    label_font = _font(image_font, max(8, int(cs * 0.45)))
    width, height = canvas_size(rep, view)
    base = image.new("RGB", (width, height), FREE)
    draw = image_draw.Draw(base)
    _gif_map(draw, rep, view, font, width)
    _gif_legend(draw, rep, view, _font(image_font, 11))

    palette = _palette(rep.num_agents)
    pal_image = image.new("P", (1, 1))
    flat = [v for rgb in palette for v in rgb]
    pal_image.putpalette(flat + [0] * (768 - len(flat)))

    def box(r: int, c: int, inset: float) -> list[int]:
        d = round(cs * inset)
        x0, y0 = (c - view.col0) * cs + d, top + (r - view.row0) * cs + d
        return [x0, y0, x0 + cs - 1 - 2 * d, y0 + cs - 1 - 2 * d]

    out = []
    steps = frame_steps(rep.steps, frames)
    for t in steps:
        t = int(t)
        im = base.copy()
        dr = image_draw.Draw(im)
        for i, cells in enumerate(rep.guidance_cells(t)):
            if not rep.present[t, i]:
                continue
            for r, c in cells:
                if view.inside(int(r), int(c)):
                    dr.rectangle(box(int(r), int(c), 0.36), fill=light(agent_color(i), 0.45))
        for i, (r, c) in enumerate(rep.goals):
            color = agent_color(i)
            fill = light(color, 0.7) if rep.arrived[t, i] else None
            dr.rectangle(box(int(r), int(c), 0.1), outline=color, width=max(1, cs // 9), fill=fill)
        for r, c in rep.dynamic[t]:
            if view.inside(int(r), int(c)):
                dr.rectangle(box(int(r), int(c), 0.14), fill=DYNAMIC, outline=DYNAMIC_EDGE)
        for i, (r, c) in enumerate(rep.positions[t]):
            if not rep.present[t, i]:
                continue
            color = agent_color(i)
            dr.ellipse(box(int(r), int(c), 0.12), fill=color, outline=hex_color(dark(color)))
            if cs >= 18:
                x = (int(c) - view.col0) * cs + cs / 2
                y = top + (int(r) - view.row0) * cs + cs / 2
                dr.text((x, y), str(i), fill="#ffffff", font=label_font, anchor="mm")
        status = _status(rep, t)
        dr.text((4, 17), status, fill=TEXT, font=font)
        if _approx(rep, t):
            x = 8 + int(dr.textlength(status, font=font))
            dr.text((x, 17), "· obstacles approximate", fill=WARN, font=font)
        out.append(im.quantize(palette=pal_image, dither=image.Dither.NONE))

    ms = round(1000.0 / fps)
    durations = [ms] * len(out)
    durations[-1] += round(hold * 1000)
    out[0].save(
        path,
        save_all=True,
        append_images=out[1:],
        duration=durations,
        loop=0,
        disposal=1,
        optimize=True,  # drops unused palette entries: about 3x smaller
    )
    return len(out)


def _gif_map(draw: Any, rep: Replay, view: View, font: Any, width: int) -> None:
    """Header, title, grid lines and static obstacles of the view."""
    cs, top = view.cell, HEADER_PX
    w, h = view.width * cs, view.height * cs
    draw.rectangle([0, 0, width - 1, top - 1], fill=HEADER)
    if cs >= 8:
        for r in range(view.height + 1):
            draw.line([0, top + r * cs, w, top + r * cs], fill=GRIDLINE)
        for c in range(view.width + 1):
            draw.line([c * cs, top, c * cs, top + h], fill=GRIDLINE)
    blocked = rep.grid.blocked[
        view.row0 : view.row0 + view.height, view.col0 : view.col0 + view.width
    ]
    for r, c in np.argwhere(blocked):
        x0, y0 = int(c) * cs, top + int(r) * cs
        draw.rectangle([x0, y0, x0 + cs - 1, y0 + cs - 1], fill=STATIC)
    draw.text((4, 2), _title(rep), fill=TEXT, font=font)


def _gif_legend(draw: Any, rep: Replay, view: View, font: Any) -> None:
    """The legend below the map (see :func:`legend_marks`)."""
    for kind, xy, fill, edge, text in legend_marks(rep, view):
        if kind == "text":
            draw.text(xy[:2], text, fill=TEXT, font=font)
        else:
            shape = draw.ellipse if kind == "disc" else draw.rectangle
            shape(xy, fill=fill, outline=edge, width=2 if fill is None else 1)


def _palette(n_agents: int) -> list[tuple[int, int, int]]:
    """Every colour a frame uses, plus a grey ramp for antialiased text."""
    colors = [rgb(c) for c in (FREE, STATIC, GRIDLINE, DYNAMIC, DYNAMIC_EDGE, HEADER, TEXT, WARN)]
    colors.append((255, 255, 255))
    for c in AGENT_COLORS[: max(1, min(n_agents, len(AGENT_COLORS)))]:
        colors += [rgb(c), light(c, 0.45), light(c, 0.7), dark(c)]
    colors += [(v, v, v) for v in range(0, 256, 17)]
    colors += [light(WARN, a) for a in (0.3, 0.6)]
    return colors[:256]


# -- SVG -----------------------------------------------------------------------------------


def _key_times(n: int, fps: float, hold: float) -> tuple[list[float], float]:
    """Times (fractions of the loop) of frames 0..n-1, and the loop duration in seconds."""
    dur = n / fps + hold
    return [k / fps / dur for k in range(n)], dur


def _fmt(x: float) -> str:
    return f"{x:.4f}".rstrip("0").rstrip(".") or "0"


def _discrete(attr: str, values: Sequence[str], times: Sequence[float], dur: float) -> str:
    """A discrete animation with keyframes only where the value changes ('' if constant)."""
    keep = [0] + [k for k in range(1, len(values)) if values[k] != values[k - 1]]
    if len(keep) == 1:
        return ""
    vals = ";".join(values[k] for k in keep)
    kts = ";".join(_fmt(times[k]) for k in keep)
    return (
        f'<animate attributeName="{attr}" values="{vals}" keyTimes="{kts}" dur="{_fmt(dur)}s" '
        'calcMode="discrete" repeatCount="indefinite"/>'
    )


def _linear(attr: str, values: Sequence[float], times: Sequence[float], dur: float) -> str:
    """A linear animation through every frame, then held until the loop restarts."""
    vals = [*values, values[-1]]
    kts = [*times, 1.0]
    return (
        f'<animate attributeName="{attr}" values="{";".join(_fmt(v) for v in vals)}" '
        f'keyTimes="{";".join(_fmt(k) for k in kts)}" dur="{_fmt(dur)}s" calcMode="linear" '
        'repeatCount="indefinite"/>'
    )


def render_svg(
    rep: Replay,
    path: str | Path,
    *,
    frames: int | None = None,
    fps: float = 4.0,
    cell: int | None = None,
    hold: float = 1.0,
) -> int:
    """Write the run as one SVG file animated with SMIL; returns the number of frames.

    Agents and obstacles glide between the frames' cells; an agent that leaves the world
    (``disappear``) fades at its arrival frame. The root element carries ``data-frames``
    and ``data-steps``. Parameters as for :func:`render_gif`.
    """
    view = _view(rep, fps, cell)
    steps = frame_steps(rep.steps, frames)
    n = len(steps)
    times, dur = _key_times(n, fps, hold)
    out = _svg_map(rep, view, n)
    cs = view.cell
    out += _svg_guidance(rep, cs, steps, times, dur)
    out += _svg_entities(rep, cs, steps, times, dur)
    out.append("</svg>")  # the map's viewport
    out += _svg_legend(rep, view)
    # The step counter: one text per frame, each shown during its frame.
    for k, t in enumerate(steps):
        vis = ["1" if q == k else "0" for q in range(n)]
        warn = ""
        if _approx(rep, int(t)):
            warn = f'<tspan fill="{WARN}"> · obstacles approximate</tspan>'
        out.append(
            f'<text x="4" y="27" fill="{TEXT}" opacity="{vis[0]}">{escape(_status(rep, int(t)))}'
            f"{warn}{_discrete('opacity', vis, times, dur)}</text>"
        )
    out.append("</svg>")
    Path(path).write_text("\n".join(out) + "\n")
    return n


def _svg_legend(rep: Replay, view: View) -> list[str]:
    """The legend below the map (see :func:`legend_marks`)."""
    out = ['<g class="legend" font-size="11">']
    for kind, (x0, y0, x1, y1), fill, edge, text in legend_marks(rep, view):
        paint = f'fill="{fill or "none"}" stroke="{edge or "none"}"'
        if kind == "text":
            out.append(f'<text x="{x0}" y="{y0 + 11}" fill="{TEXT}">{escape(text)}</text>')
        elif kind == "disc":
            r = (x1 - x0) / 2
            out.append(f'<circle cx="{_fmt(x0 + r)}" cy="{_fmt(y0 + r)}" r="{_fmt(r)}" {paint}/>')
        else:
            stroke = ' stroke-width="2"' if fill is None else ""
            out.append(
                f'<rect x="{x0}" y="{y0}" width="{x1 - x0}" height="{y1 - y0}" {paint}{stroke}/>'
            )
    out.append("</g>")
    return out


def _glide(
    attrs: tuple[str, str],
    xs: Sequence[float],
    ys: Sequence[float],
    times: Sequence[float],
    dur: float,
) -> str:
    """Linear animations of an element's two position attributes (``x``/``y``, ``cx``/``cy``)."""
    return _linear(attrs[0], xs, times, dur) + _linear(attrs[1], ys, times, dur)


def _svg_map(rep: Replay, view: View, n: int) -> list[str]:
    """The SVG root element, the header and title, and the map's viewport (an inner
    ``svg`` whose ``viewBox`` is the view, in map pixels) with what never moves: grid and
    static obstacles. The caller closes the viewport."""
    cs, top = view.cell, HEADER_PX
    width, height = canvas_size(rep, view)
    vx, vy, vw, vh = view.col0 * cs, view.row0 * cs, view.width * cs, view.height * cs
    out: list[str] = []
    add = out.append
    add(
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{width}" height="{height}" '
        f'viewBox="0 0 {width} {height}" data-frames="{n}" data-steps="{rep.steps}" '
        f'data-cell="{cs}" font-family="sans-serif" font-size="12">'
    )
    add(f"<title>{escape(_title(rep))}</title>")
    add(f'<rect width="{width}" height="{height}" fill="{FREE}"/>')
    add(f'<rect width="{width}" height="{top}" fill="{HEADER}"/>')
    add(f'<text x="4" y="13" fill="{TEXT}">{escape(_title(rep))}</text>')
    add(
        f'<svg class="map" x="0" y="{top}" width="{vw}" height="{vh}" '
        f'viewBox="{vx} {vy} {vw} {vh}">'
    )
    if cs >= 8:
        add(
            f'<defs><pattern id="grid" width="{cs}" height="{cs}" patternUnits="userSpaceOnUse">'
            f'<path d="M {cs} 0 L 0 0 0 {cs}" fill="none" stroke="{GRIDLINE}"/></pattern></defs>'
        )
        add(f'<rect x="{vx}" y="{vy}" width="{vw}" height="{vh}" fill="url(#grid)"/>')
    # Static obstacles as horizontal runs: one rect per run instead of one per cell.
    add(f'<g fill="{STATIC}">')
    c_end = view.col0 + view.width
    for r in range(view.row0, view.row0 + view.height):
        row = rep.grid.blocked[r]
        c = view.col0
        while c < c_end:
            if row[c]:
                c0 = c
                while c < c_end and row[c]:
                    c += 1
                add(f'<rect x="{c0 * cs}" y="{r * cs}" width="{(c - c0) * cs}" height="{cs}"/>')
            else:
                c += 1
    add("</g>")
    return out


def _svg_guidance(
    rep: Replay, cs: int, steps: np.ndarray, times: Sequence[float], dur: float
) -> list[str]:
    """Each cell ever on an agent's guidance, shown while it remains (none without one)."""
    out: list[str] = []
    if rep.guidance is None:
        return out
    for i in range(rep.num_agents):
        per_frame = [
            {(int(r), int(c)) for r, c in rep.guidance_cells(int(t))[i]}
            if rep.present[int(t), i]
            else set()
            for t in steps
        ]
        color = hex_color(light(agent_color(i), 0.45))
        d = cs * 0.36
        for r, c in sorted(set().union(*per_frame)):
            vis = ["1" if (r, c) in f else "0" for f in per_frame]
            anim = _discrete("opacity", vis, times, dur)
            out.append(
                f'<rect x="{_fmt(c * cs + d)}" y="{_fmt(r * cs + d)}" '
                f'width="{_fmt(cs - 2 * d)}" height="{_fmt(cs - 2 * d)}" fill="{color}" '
                f'opacity="{vis[0]}">{anim}</rect>'
            )
    return out


def _svg_entities(
    rep: Replay, cs: int, steps: np.ndarray, times: Sequence[float], dur: float
) -> list[str]:
    """Goals (filled once reached), dynamic obstacles and agents, animated over ``steps``."""
    out: list[str] = []
    add = out.append
    d = cs * 0.1
    side = _fmt(cs - 2 * d)
    for i, (r, c) in enumerate(rep.goals):
        color = agent_color(i)
        fills = ["1" if rep.arrived[int(t), i] else "0" for t in steps]
        add(
            f'<rect x="{_fmt(c * cs + d)}" y="{_fmt(r * cs + d)}" width="{side}" '
            f'height="{side}" fill="{hex_color(light(color, 0.7))}" fill-opacity="{fills[0]}" '
            f'stroke="{color}" stroke-width="{max(1, cs // 9)}">'
            f"{_discrete('fill-opacity', fills, times, dur)}</rect>"
        )

    d = cs * 0.14
    side = _fmt(cs - 2 * d)
    for j in range(rep.dynamic.shape[1]):
        xs = [float(rep.dynamic[int(t), j, 1] * cs + d) for t in steps]
        ys = [float(rep.dynamic[int(t), j, 0] * cs + d) for t in steps]
        add(
            f'<rect class="obstacle" x="{_fmt(xs[0])}" y="{_fmt(ys[0])}" width="{side}" '
            f'height="{side}" fill="{DYNAMIC}" stroke="{DYNAMIC_EDGE}">'
            f"{_glide(('x', 'y'), xs, ys, times, dur)}</rect>"
        )

    rad = cs * 0.38
    for i in range(rep.num_agents):
        color = agent_color(i)
        xs = [float(rep.positions[int(t), i, 1] * cs + cs / 2) for t in steps]
        ys = [float(rep.positions[int(t), i, 0] * cs + cs / 2) for t in steps]
        vis = ["1" if rep.present[int(t), i] else "0" for t in steps]
        label = ""
        if cs >= 18:
            label = (
                f'<text x="{_fmt(xs[0])}" y="{_fmt(ys[0])}" fill="#ffffff" text-anchor="middle" '
                f'dominant-baseline="central" font-size="{int(cs * 0.45)}">{i}'
                f"{_glide(('x', 'y'), xs, ys, times, dur)}</text>"
            )
        add(
            f'<g class="agent" data-agent="{i}" opacity="{vis[0]}">'
            f"{_discrete('opacity', vis, times, dur)}"
            f'<circle cx="{_fmt(xs[0])}" cy="{_fmt(ys[0])}" r="{_fmt(rad)}" fill="{color}" '
            f'stroke="{hex_color(dark(color))}">'
            f"{_glide(('cx', 'cy'), xs, ys, times, dur)}</circle>{label}</g>"
        )
    return out


def render(rep: Replay, path: str | Path, **options: Any) -> int:
    """:func:`render_gif` or :func:`render_svg` by the file's suffix; returns the frame count.

    Raises
    ------
    ValueError
        If the suffix is neither ``.gif`` nor ``.svg``.
    """
    suffix = Path(path).suffix.lower()
    if suffix == ".gif":
        return render_gif(rep, path, **options)
    if suffix == ".svg":
        return render_svg(rep, path, **options)
    raise ValueError(f"{path}: write a .gif or an .svg")
