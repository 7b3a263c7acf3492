"""Animations of one replayed run: an animated GIF (Pillow) or an SVG with SMIL animation."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any
from xml.sax.saxutils import escape

import numpy as np

from mapfbench.figures import MissingDependencyError
from mapfbench.replay import Replay

__all__ = [
    "AGENT_COLORS",
    "MissingDependencyError",
    "default_cell_size",
    "frame_steps",
    "render",
    "render_gif",
    "render_svg",
]

AGENT_COLORS = (
    "#1f77b4",
    "#d62728",
    "#2ca02c",
    "#9467bd",
    "#17becf",
    "#e377c2",
    "#8c564b",
    "#393b79",
    "#7b4173",
    "#637939",
)
"""Agent colours, cycled (amber and greys are kept for obstacles and the map)."""
FREE = "#ffffff"
STATIC = "#4a4a4a"
GRIDLINE = "#e4e4e4"
DYNAMIC = "#f0a030"
DYNAMIC_EDGE = "#a86400"
HEADER = "#f3f3f3"
TEXT = "#202020"
WARN = "#b00020"
HEADER_PX = 32


def default_cell_size(height: int, width: int, target: int = 420) -> int:
    """Pixels per cell so that the longer side is about ``target`` (between 3 and 32)."""
    return int(np.clip(target // max(height, width, 1), 3, 32))


def frame_steps(steps: int, frames: int | None = None) -> np.ndarray:
    """Steps drawn as frames: every step ``0..steps``, or ``frames`` of them evenly spaced
    (first and last included; never more than ``steps + 1``).

    Raises
    ------
    ValueError
        If ``frames`` is below 1 (or below 2 for a run of more than zero steps).
    """
    if frames is None or frames >= steps + 1:
        return np.arange(steps + 1)
    if frames < 1 or (frames < 2 and steps > 0):
        raise ValueError(f"need at least 2 frames to show {steps} steps, got {frames}")
    # spacing >= 1, so the rounded steps are distinct
    return np.round(np.linspace(0, steps, frames)).astype(np.int64)


def _rgb(color: str) -> tuple[int, int, int]:
    c = color.lstrip("#")
    return (int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16))


def _light(color: str, amount: float = 0.6) -> tuple[int, int, int]:
    r, g, b = _rgb(color)
    return tuple(round(v + (255 - v) * amount) for v in (r, g, b))  # type: ignore[return-value]


def _dark(color: str, amount: float = 0.4) -> tuple[int, int, int]:
    return tuple(round(v * (1.0 - amount)) for v in _rgb(color))  # type: ignore[return-value]


def _hex(rgb: Sequence[int]) -> str:
    return "#" + "".join(f"{int(v):02x}" for v in rgb)


def _agent_color(i: int) -> str:
    return AGENT_COLORS[i % len(AGENT_COLORS)]


def _title(rep: Replay) -> str:
    return f"{rep.scenario} #{rep.instance} · {rep.solver}"


def _status(rep: Replay, t: int) -> str:
    reached = int(rep.arrived[t].sum())
    return f"t = {t}/{rep.steps} · reached {reached}/{rep.num_agents}"


def _approx(rep: Replay, t: int) -> bool:
    return rep.approximate_from is not None and t >= rep.approximate_from


def _cell_size(rep: Replay, fps: float, cell: int | None) -> int:
    """Pixels per cell of a drawing of ``rep`` (``cell`` or the default), once ``fps`` is
    checked."""
    if fps <= 0:
        raise ValueError(f"fps must be positive, got {fps}")
    return cell or default_cell_size(*rep.grid.shape)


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
        Pixels per cell (default :func:`default_cell_size`).
    hold : float
        Extra seconds the last frame stays before the loop restarts.
    """
    cs = _cell_size(rep, fps, cell)
    image, image_draw, image_font = _pillow()
    h, w = rep.grid.shape
    top = HEADER_PX
    font = _font(image_font, 12)
    label_font = _font(image_font, max(8, int(cs * 0.45)))

    base = image.new("RGB", (w * cs, h * cs + top), FREE)
    draw = image_draw.Draw(base)
    draw.rectangle([0, 0, w * cs - 1, top - 1], fill=HEADER)
    if cs >= 8:
        for r in range(h + 1):
            draw.line([0, top + r * cs, w * cs, top + r * cs], fill=GRIDLINE)
        for c in range(w + 1):
            draw.line([c * cs, top, c * cs, top + h * cs], fill=GRIDLINE)
    for r, c in np.argwhere(rep.grid.blocked):
        x0, y0 = int(c) * cs, top + int(r) * cs
        draw.rectangle([x0, y0, x0 + cs - 1, y0 + cs - 1], fill=STATIC)
    draw.text((4, 2), _title(rep), fill=TEXT, font=font)

    palette = _palette(rep.num_agents)
    pal_image = image.new("P", (1, 1))
    flat = [v for rgb in palette for v in rgb]
    pal_image.putpalette(flat + [0] * (768 - len(flat)))

    def box(r: int, c: int, inset: float) -> list[int]:
        d = round(cs * inset)
        x0, y0 = c * cs + d, top + r * cs + d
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
                dr.rectangle(box(int(r), int(c), 0.36), fill=_light(_agent_color(i), 0.45))
        for i, (r, c) in enumerate(rep.goals):
            color = _agent_color(i)
            fill = _light(color, 0.7) if rep.arrived[t, i] else None
            dr.rectangle(box(int(r), int(c), 0.1), outline=color, width=max(1, cs // 9), fill=fill)
        for r, c in rep.dynamic[t]:
            dr.rectangle(box(int(r), int(c), 0.14), fill=DYNAMIC, outline=DYNAMIC_EDGE)
        for i, (r, c) in enumerate(rep.positions[t]):
            if not rep.present[t, i]:
                continue
            color = _agent_color(i)
            dr.ellipse(box(int(r), int(c), 0.12), fill=color, outline=_hex(_dark(color)))
            if cs >= 18:
                x = int(c) * cs + cs / 2
                y = top + int(r) * cs + cs / 2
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


def _palette(n_agents: int) -> list[tuple[int, int, int]]:
    """Every colour a frame uses, plus a grey ramp for antialiased text."""
    colors = [_rgb(c) for c in (FREE, STATIC, GRIDLINE, DYNAMIC, DYNAMIC_EDGE, HEADER, TEXT, WARN)]
    colors.append((255, 255, 255))
    for c in AGENT_COLORS[: max(1, min(n_agents, len(AGENT_COLORS)))]:
        colors += [_rgb(c), _light(c, 0.45), _light(c, 0.7), _dark(c)]
    colors += [(v, v, v) for v in range(0, 256, 17)]
    colors += [_light(WARN, a) for a in (0.3, 0.6)]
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
    cs = _cell_size(rep, fps, cell)
    steps = frame_steps(rep.steps, frames)
    n = len(steps)
    times, dur = _key_times(n, fps, hold)
    out = _svg_map(rep, cs, n)
    out += _svg_guidance(rep, cs, steps, times, dur)
    out += _svg_entities(rep, cs, steps, times, dur)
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


def _glide(
    attrs: tuple[str, str],
    xs: Sequence[float],
    ys: Sequence[float],
    times: Sequence[float],
    dur: float,
) -> str:
    """Linear animations of an element's two position attributes (``x``/``y``, ``cx``/``cy``)."""
    return _linear(attrs[0], xs, times, dur) + _linear(attrs[1], ys, times, dur)


def _svg_map(rep: Replay, cs: int, n: int) -> list[str]:
    """The SVG root element and what never moves: header, title, grid, static obstacles."""
    h, w = rep.grid.shape
    top = HEADER_PX
    out: list[str] = []
    add = out.append
    add(
        f'<svg xmlns="http://www.w3.org/2000/svg" width="{w * cs}" height="{h * cs + top}" '
        f'viewBox="0 0 {w * cs} {h * cs + top}" data-frames="{n}" data-steps="{rep.steps}" '
        'font-family="sans-serif" font-size="12">'
    )
    add(f"<title>{escape(_title(rep))}</title>")
    add(f'<rect width="{w * cs}" height="{h * cs + top}" fill="{FREE}"/>')
    add(f'<rect width="{w * cs}" height="{top}" fill="{HEADER}"/>')
    add(f'<text x="4" y="13" fill="{TEXT}">{escape(_title(rep))}</text>')
    if cs >= 8:
        add(
            f'<defs><pattern id="grid" width="{cs}" height="{cs}" patternUnits="userSpaceOnUse" '
            f'y="{top}"><path d="M {cs} 0 L 0 0 0 {cs}" fill="none" stroke="{GRIDLINE}"/>'
            "</pattern></defs>"
        )
        add(f'<rect y="{top}" width="{w * cs}" height="{h * cs}" fill="url(#grid)"/>')
    # Static obstacles as horizontal runs: one rect per run instead of one per cell.
    add(f'<g fill="{STATIC}">')
    for r in range(h):
        row = rep.grid.blocked[r]
        c = 0
        while c < w:
            if row[c]:
                c0 = c
                while c < w and row[c]:
                    c += 1
                x, y, span = c0 * cs, top + r * cs, (c - c0) * cs
                add(f'<rect x="{x}" y="{y}" width="{span}" height="{cs}"/>')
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
    top = HEADER_PX
    for i in range(rep.num_agents):
        per_frame = [
            {(int(r), int(c)) for r, c in rep.guidance_cells(int(t))[i]}
            if rep.present[int(t), i]
            else set()
            for t in steps
        ]
        color = _hex(_light(_agent_color(i), 0.45))
        d = cs * 0.36
        for r, c in sorted(set().union(*per_frame)):
            vis = ["1" if (r, c) in f else "0" for f in per_frame]
            anim = _discrete("opacity", vis, times, dur)
            out.append(
                f'<rect x="{_fmt(c * cs + d)}" y="{_fmt(top + r * cs + d)}" '
                f'width="{_fmt(cs - 2 * d)}" height="{_fmt(cs - 2 * d)}" fill="{color}" '
                f'opacity="{vis[0]}">{anim}</rect>'
            )
    return out


def _svg_entities(
    rep: Replay, cs: int, steps: np.ndarray, times: Sequence[float], dur: float
) -> list[str]:
    """Goals (filled once reached), dynamic obstacles and agents, animated over ``steps``."""
    top = HEADER_PX
    out: list[str] = []
    add = out.append
    d = cs * 0.1
    side = _fmt(cs - 2 * d)
    for i, (r, c) in enumerate(rep.goals):
        color = _agent_color(i)
        fills = ["1" if rep.arrived[int(t), i] else "0" for t in steps]
        add(
            f'<rect x="{_fmt(c * cs + d)}" y="{_fmt(top + r * cs + d)}" width="{side}" '
            f'height="{side}" fill="{_hex(_light(color, 0.7))}" fill-opacity="{fills[0]}" '
            f'stroke="{color}" stroke-width="{max(1, cs // 9)}">'
            f"{_discrete('fill-opacity', fills, times, dur)}</rect>"
        )

    d = cs * 0.14
    side = _fmt(cs - 2 * d)
    for j in range(rep.dynamic.shape[1]):
        xs = [float(rep.dynamic[int(t), j, 1] * cs + d) for t in steps]
        ys = [float(top + rep.dynamic[int(t), j, 0] * cs + d) for t in steps]
        add(
            f'<rect class="obstacle" x="{_fmt(xs[0])}" y="{_fmt(ys[0])}" width="{side}" '
            f'height="{side}" fill="{DYNAMIC}" stroke="{DYNAMIC_EDGE}">'
            f"{_glide(('x', 'y'), xs, ys, times, dur)}</rect>"
        )

    rad = cs * 0.38
    for i in range(rep.num_agents):
        color = _agent_color(i)
        xs = [float(rep.positions[int(t), i, 1] * cs + cs / 2) for t in steps]
        ys = [float(top + rep.positions[int(t), i, 0] * cs + cs / 2) for t in steps]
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
            f'stroke="{_hex(_dark(color))}">'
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
