"""What a drawing of a replayed run shows: the part of the map, pixels per cell, colours, legend."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from mapfbench.replay import Replay

__all__ = [
    "AGENT_COLORS",
    "HEADER_PX",
    "MIN_CELL",
    "View",
    "agent_color",
    "canvas_size",
    "choose_view",
    "dark",
    "default_cell_size",
    "frame_steps",
    "hex_color",
    "legend_marks",
    "light",
    "rgb",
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


MIN_CELL = 8
"""Fewest pixels per cell of an automatic size: a robot is a disc of about 6 pixels."""
MAX_CELL = 32
CROP_MARGIN = 2
"""Cells kept around the robots' region when a large map is cropped to it."""
MIN_WIDTH = 320
"""Narrowest drawing, so that the header and the legend fit beside a small map."""
LEGEND_ROW_PX = 18
CHAR_PX = 6
"""Width of an average legend character of the 11 px font, for the layout."""


def default_cell_size(height: int, width: int, target: int = 420) -> int:
    """Pixels per cell so that the longer side is about ``target`` (between
    :data:`MIN_CELL` and :data:`MAX_CELL`)."""
    return int(np.clip(target // max(height, width, 1), MIN_CELL, MAX_CELL))


@dataclass(frozen=True)
class View:
    """The part of the map a drawing shows, and its pixels per cell."""

    row0: int
    col0: int
    height: int
    width: int
    cell: int
    cropped: bool = False
    """True when the map was cropped to the robots' region."""

    def inside(self, r: int, c: int) -> bool:
        return self.row0 <= r < self.row0 + self.height and self.col0 <= c < self.col0 + self.width

    def region(self, shape: tuple[int, int]) -> str:
        """The rows and columns shown, for example ``rows 3-40, cols 0-99 of 100x100``."""
        r1, c1 = self.row0 + self.height - 1, self.col0 + self.width - 1
        return f"rows {self.row0}-{r1}, cols {self.col0}-{c1} of {shape[0]}x{shape[1]}"

    def describe(self, shape: tuple[int, int]) -> str:
        """``8 px per cell`` and, when cropped, the region shown (see :meth:`region`)."""
        text = f"{self.cell} px per cell"
        if self.cropped:
            text += f", cropped to the robots' region: {self.region(shape)}"
        return text


def choose_view(rep: Replay, cell: int | None = None, target: int = 420) -> View:
    """What to draw of ``rep``: the whole map at ``cell`` pixels per cell when given.

    Otherwise the whole map when it fits ``target`` pixels at :data:`MIN_CELL` or more per
    cell; a larger map is cropped to the robots' region (every cell a robot occupies, its
    start and its goal, :data:`CROP_MARGIN` cells around), drawn at :data:`MIN_CELL` or
    more, so that robots and goals stay visible on a 100x100 map.
    """
    h, w = rep.grid.shape
    if cell is not None:
        return View(0, 0, h, w, cell)
    if target // max(h, w) >= MIN_CELL:
        return View(0, 0, h, w, default_cell_size(h, w, target))
    cells = np.concatenate([rep.positions.reshape(-1, 2), rep.starts, rep.goals]).astype(int)
    r0, c0 = np.maximum(cells.min(axis=0) - CROP_MARGIN, 0)
    r1, c1 = np.minimum(cells.max(axis=0) + CROP_MARGIN, [h - 1, w - 1])
    vh, vw = int(r1 - r0 + 1), int(c1 - c0 + 1)
    cropped = (vh, vw) != (h, w)
    return View(int(r0), int(c0), vh, vw, default_cell_size(vh, vw, target), cropped)


def legend_items(rep: Replay, view: View) -> list[tuple[str, str]]:
    """``(mark, text)`` of the legend: robot, goal, obstacles, guidance where drawn, and
    the part of the map shown when cropped."""
    items = [
        ("robot", "robot"),
        ("goal", "its goal (filled: reached)"),
        ("static", "static obstacle"),
    ]
    if rep.dynamic.shape[1]:
        items.append(("dynamic", "dynamic obstacle"))
    if rep.guidance is not None:
        items.append(("guidance", "remaining guidance"))
    if view.cropped:
        items.append(("", f"cropped to {view.region(rep.grid.shape)}"))
    return items


def legend_layout(items: list[tuple[str, str]], width: int) -> list[tuple[int, int, str, str]]:
    """``(x, row, mark, text)`` of each legend item, wrapped to ``width`` pixels."""
    out, x, row = [], 4, 0
    for mark, text in items:
        need = (16 if mark else 0) + CHAR_PX * len(text) + 12
        if x > 4 and x + need > width:
            x, row = 4, row + 1
        out.append((x, row, mark, text))
        x += need
    return out


def canvas_size(rep: Replay, view: View) -> tuple[int, int]:
    """Pixel width and height of a drawing of ``rep`` shown as ``view``."""
    width = max(view.width * view.cell, MIN_WIDTH)
    rows = 1 + max(r for _, r, _, _ in legend_layout(legend_items(rep, view), width))
    return width, HEADER_PX + view.height * view.cell + rows * LEGEND_ROW_PX + 4


def legend_marks(
    rep: Replay, view: View
) -> list[tuple[str, tuple[int, int, int, int], str | None, str | None, str]]:
    """The legend's shapes and texts in pixels, for both writers: ``(kind, box, fill,
    outline, text)``, kind ``disc``, ``box`` or ``text``."""
    width, _ = canvas_size(rep, view)
    top = HEADER_PX + view.height * view.cell + 2
    color = agent_color(0)
    look = {
        "robot": ("disc", 0, color, hex_color(dark(color))),
        "goal": ("box", 1, None, color),
        "static": ("box", 0, STATIC, STATIC),
        "dynamic": ("box", 0, DYNAMIC, DYNAMIC_EDGE),
        "guidance": ("box", 3, hex_color(light(color, 0.45)), None),
    }
    out = []
    for x, row, mark, text in legend_layout(legend_items(rep, view), width):
        y = top + row * LEGEND_ROW_PX
        if mark:
            kind, d, fill, edge = look[mark]
            out.append((kind, (x + d, y + 3 + d, x + 12 - d, y + 15 - d), fill, edge, ""))
        tx = x + (16 if mark else 0)
        out.append(("text", (tx, y + 2, tx, y + 2), None, None, text))
    return out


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


def rgb(color: str) -> tuple[int, int, int]:
    c = color.lstrip("#")
    return (int(c[0:2], 16), int(c[2:4], 16), int(c[4:6], 16))


def light(color: str, amount: float = 0.6) -> tuple[int, int, int]:
    r, g, b = rgb(color)
    return tuple(round(v + (255 - v) * amount) for v in (r, g, b))  # type: ignore[return-value]


def dark(color: str, amount: float = 0.4) -> tuple[int, int, int]:
    return tuple(round(v * (1.0 - amount)) for v in rgb(color))  # type: ignore[return-value]


def hex_color(rgb: Sequence[int]) -> str:
    return "#" + "".join(f"{int(v):02x}" for v in rgb)


def agent_color(i: int) -> str:
    return AGENT_COLORS[i % len(AGENT_COLORS)]
