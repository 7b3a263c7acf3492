"""G2RL network input: observation images plus guidance channel, and the N_t-frame history."""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from mapfbench.observation import BLOCKED, Observation

if TYPE_CHECKING:
    from g2rl.config import G2RLConfig
    from g2rl.reward import GuidanceProgress

__all__ = [
    "DYNAMIC_RGB",
    "FRAME_CHANNELS",
    "FREE_RGB",
    "GUIDANCE_ON",
    "PALETTE",
    "ROBOT_RGB",
    "STATIC_RGB",
    "FrameHistory",
    "encode_frames",
    "frames_from_observation",
    "local_windows",
    "next_state",
]

FRAME_CHANNELS = 4
"""Channels of one frame I_t: R, G, B of the observation image, then the guidance channel."""

FREE_RGB = (255, 255, 255)
"""Free cells (and removed guidance cells) are white, as in the paper's figures."""
STATIC_RGB = (0, 255, 0)
"""Static obstacles and cells outside the map: green (the paper's reward figure)."""
DYNAMIC_RGB = (255, 255, 0)
"""Dynamic obstacles, and other robots in the multi-robot setting: yellow."""
ROBOT_RGB = (255, 0, 0)
"""The robot itself, at the centre pixel: red."""
GUIDANCE_ON = 255
"""Guidance-channel value of a remaining guidance cell (0 elsewhere)."""

# Rows indexed by cell class: 0 free, 1 static, 2 dynamic, 3 the robot.
PALETTE = np.array([FREE_RGB, STATIC_RGB, DYNAMIC_RGB, ROBOT_RGB], dtype=np.uint8)
"""RGB of each cell class (free, static, dynamic, robot), shape (4, 3) uint8."""

# Class of window value v via _CLASS_OF[min(v + 2, 2)]: BLOCKED -> static, EMPTY -> free,
# any entity id -> dynamic (the robot's own id is patched to class 3 afterwards).
_CLASS_OF = np.array([1, 0, 2], dtype=np.uint8)


def local_windows(
    blocked: np.ndarray, entity_map: np.ndarray, positions: np.ndarray, radius: int
) -> np.ndarray:
    """Entity-id fields of view of k robots in one world, without padding the whole map.

    The same values as :meth:`mapfbench.observation.Observation.windows` (``BLOCKED`` for
    static obstacles and cells off the map, ``EMPTY`` for free cells, else the entity id
    standing there), computed only on the ``k x (2r+1)^2`` cells in view; the training
    environment uses it every step.

    Parameters
    ----------
    blocked : numpy.ndarray of bool, shape (H, W)
        The static map (``Grid.blocked``).
    entity_map : numpy.ndarray of int, shape (H, W)
        Entity id in each cell, ``EMPTY`` where none (``Simulator.entity_map``).
    positions : numpy.ndarray of int, shape (k, 2)
        ``(row, col)`` of each window's centre.
    radius : int
        Half-size ``r`` of the field of view.

    Returns
    -------
    numpy.ndarray of int64, shape (k, 2r+1, 2r+1)
    """
    h, w = blocked.shape
    if entity_map.shape != blocked.shape:
        raise ValueError(f"entity_map has shape {entity_map.shape}, the map is {blocked.shape}")
    pos = np.asarray(positions, dtype=np.int64).reshape(-1, 2)
    if len(pos) == 1:
        r0, c0 = int(pos[0, 0]) - radius, int(pos[0, 1]) - radius
        r1, c1 = r0 + 2 * radius + 1, c0 + 2 * radius + 1
        if r0 >= 0 and c0 >= 0 and r1 <= h and c1 <= w:  # inside the map: plain slices
            win = np.where(blocked[r0:r1, c0:c1], BLOCKED, entity_map[r0:r1, c0:c1])
            return win.astype(np.int64, copy=False)[None]
    offs = np.arange(-radius, radius + 1)
    rows = pos[:, 0, None] + offs  # (k, f)
    cols = pos[:, 1, None] + offs
    inside = ((rows >= 0) & (rows < h))[:, :, None] & ((cols >= 0) & (cols < w))[:, None, :]
    # clamp into the map (np.clip is several times slower on these tiny arrays)
    flat = (np.minimum(np.maximum(rows, 0), h - 1) * w)[:, :, None] + np.minimum(
        np.maximum(cols, 0), w - 1
    )[:, None, :]
    free = inside & ~blocked.reshape(-1)[flat]
    return np.where(free, entity_map.reshape(-1)[flat], np.int64(BLOCKED))


def encode_frames(windows: np.ndarray, self_ids: np.ndarray, guidance: np.ndarray) -> np.ndarray:
    """Frames I_t of k robots (section "Local RL Planner"), vectorized over robots.

    Each frame is the paper's observation image, one pixel per cell of the field of view
    with the robot at the centre: free cells white, static obstacles (and cells outside
    the map) green, dynamic obstacles yellow, the robot red; plus a guidance channel
    holding the remaining global guidance inside the view (cells the robot has already
    collected are free, white cells with guidance 0).

    Parameters
    ----------
    windows : numpy.ndarray of int, shape (k, fov, fov)
        Entity-id windows (:meth:`mapfbench.observation.Observation.windows` or
        :func:`local_windows`): ``BLOCKED``, ``EMPTY`` or an entity id.
    self_ids : numpy.ndarray of int, shape (k,)
        Entity id of each window's robot: drawn red; every other entity is a dynamic
        obstacle (other robots too, as in the paper's multi-robot extension).
    guidance : numpy.ndarray of bool, shape (k, fov, fov)
        Remaining guidance cells in view (:meth:`g2rl.reward.GuidanceProgress.window`).

    Returns
    -------
    numpy.ndarray of uint8, shape (k, fov, fov, 4)
        Channels R, G, B, guidance (0 or 255).

    Raises
    ------
    ValueError
        If the shapes do not match.
    """
    win = np.asarray(windows)
    if win.ndim != 3 or win.shape[1] != win.shape[2]:
        raise ValueError(f"windows must have shape (k, fov, fov), got {win.shape}")
    ids = np.asarray(self_ids).reshape(-1)
    if ids.shape != (win.shape[0],):
        raise ValueError(f"expected {win.shape[0]} self ids, got shape {ids.shape}")
    guide = np.asarray(guidance, dtype=bool)
    if guide.shape != win.shape:
        raise ValueError(f"guidance has shape {guide.shape}, windows {win.shape}")
    cls = _CLASS_OF[np.minimum(win + 2, 2)]
    cls[win == ids[:, None, None]] = 3
    out = np.empty((*win.shape, FRAME_CHANNELS), dtype=np.uint8)
    out[..., :3] = PALETTE[cls]
    np.multiply(guide, GUIDANCE_ON, out=out[..., 3], casting="unsafe")
    return out


def frames_from_observation(
    observation: Observation,
    progress: GuidanceProgress,
    agents: np.ndarray | None = None,
    guidance: np.ndarray | None = None,
) -> np.ndarray:
    """Frames of several robots of one world, from a mapfbench :class:`Observation`.

    For the multi-robot solver: robot ``a`` is agent ``a`` of the observation and row
    ``a`` of ``progress``; the other agents and the dynamic obstacles are dynamic
    obstacles to it. The field of view is ``2 * progress.radius + 1``. ``guidance``, the
    robots' ``progress.window`` where the caller has it already, saves computing it again.

    Returns
    -------
    numpy.ndarray of uint8, shape (k, fov, fov, 4)
    """
    idx = (
        np.arange(observation.num_agents)
        if agents is None
        else np.asarray(agents, dtype=np.int64).reshape(-1)
    )
    windows = observation.windows(idx, progress.radius)
    if guidance is None:
        guidance = progress.window(observation.positions[idx], idx)
    return encode_frames(windows, idx, guidance)


class FrameHistory:
    """The last ``n_t`` frames of k robots: the network input S_t (section "Local RL Planner").

    S_t = {I_{t-(N_t-1)}, ..., I_{t-1}, I_t} is stored oldest first, newest last, in
    ``config.input_frames`` slots. Slots not yet filled since the last :meth:`reset`
    (before the robot's first steps) are empty, all-zero frames; with ``n_t <
    input_frames`` (the paper's N_t ablation) the first ``input_frames - n_t`` slots stay
    empty for ever ("we keep the same network input size in all the cases and use empty
    observation images").

    Parameters
    ----------
    k : int
        Robots (or independent training worlds), one history each.
    config : G2RLConfig
        Reads ``fov``, ``n_t`` and ``input_frames``.
    """

    __slots__ = ("_buf", "fov", "input_frames", "k", "n_t")

    def __init__(self, k: int, config: G2RLConfig) -> None:
        if k < 1:
            raise ValueError(f"a frame history needs at least one robot, got k={k}")
        self.k = int(k)
        self.fov = int(config.fov)
        self.n_t = int(config.n_t)
        self.input_frames = int(config.input_frames)
        self._buf = np.zeros(
            (self.k, self.input_frames, self.fov, self.fov, FRAME_CHANNELS), dtype=np.uint8
        )

    @property
    def shape(self) -> tuple[int, int, int, int]:
        """Shape of one robot's state: ``(input_frames, fov, fov, 4)``."""
        return (self.input_frames, self.fov, self.fov, FRAME_CHANNELS)

    def reset(self, robots: np.ndarray | list[int] | None = None) -> None:
        """Empty the history of ``robots`` (all when omitted)."""
        if robots is None:
            self._buf[:] = 0
        else:
            self._buf[np.asarray(robots, dtype=np.int64)] = 0

    def push(self, frames: np.ndarray, robots: np.ndarray | list[int] | None = None) -> None:
        """Append the newest frame of each robot, dropping the one older than ``n_t`` frames.

        Parameters
        ----------
        frames : numpy.ndarray of uint8, shape (k, fov, fov, 4) or (len(robots), ...)
        robots : array of int, optional
            Rows of the history that ``frames`` belong to (all when omitted).
        """
        f = np.asarray(frames)
        t, n = self.input_frames, self.n_t
        buf = self._buf
        if robots is None:
            if f.shape != (self.k, self.fov, self.fov, FRAME_CHANNELS):
                raise ValueError(
                    f"expected frames of shape {(self.k, *self.shape[1:])}, got {f.shape}"
                )
            if n > 1:
                buf[:, t - n : t - 1] = buf[:, t - n + 1 : t]  # numpy copes with the overlap
            buf[:, t - 1] = f
            return
        idx = np.asarray(robots, dtype=np.int64).reshape(-1)
        if f.shape != (len(idx), self.fov, self.fov, FRAME_CHANNELS):
            raise ValueError(
                f"expected frames of shape {(len(idx), *self.shape[1:])}, got {f.shape}"
            )
        if n > 1:
            buf[idx, t - n : t - 1] = buf[idx, t - n + 1 : t]
        buf[idx, t - 1] = f

    def state(self, robots: np.ndarray | list[int] | None = None) -> np.ndarray:
        """S_t of each robot, shape (k, input_frames, fov, fov, 4) uint8 (a copy)."""
        if robots is None:
            return self._buf.copy()
        return self._buf[np.asarray(robots, dtype=np.int64)]

    def state_dict(self) -> dict[str, np.ndarray]:
        return {"frames": self._buf.copy()}

    def load_state_dict(self, state: dict[str, np.ndarray]) -> None:
        frames = np.asarray(state["frames"], dtype=np.uint8)
        if frames.shape != self._buf.shape:
            raise ValueError(f"frame history of shape {frames.shape}, expected {self._buf.shape}")
        self._buf[:] = frames


def next_state(state: np.ndarray, frame: np.ndarray, n_t: int) -> np.ndarray:
    """S_{t+1} from S_t and the new frame I_{t+1}, exactly as :class:`FrameHistory` builds it.

    The last ``n_t`` slots shift left by one (the oldest of them is dropped) and
    ``frame`` goes last; slots before them are copied unchanged (empty frames). (The
    replay stores whole next states since n-step returns; this pins the frame history.)

    Parameters
    ----------
    state : numpy.ndarray, shape (..., input_frames, fov, fov, C)
    frame : numpy.ndarray, shape (..., fov, fov, C)
        Leading (batch) axes must match ``state``'s.
    n_t : int
        Frames of history in use, 1..input_frames.

    Returns
    -------
    numpy.ndarray
        A new array of ``state``'s shape and dtype.
    """
    s = np.asarray(state)
    f = np.asarray(frame)
    if s.ndim < 4:
        raise ValueError(f"state must have shape (..., T, fov, fov, C), got {s.shape}")
    t = s.shape[-4]
    if not 1 <= n_t <= t:
        raise ValueError(f"n_t must be in 1..{t}, got {n_t}")
    if f.shape != s.shape[:-4] + s.shape[-3:]:
        raise ValueError(f"frame has shape {f.shape}, expected {s.shape[:-4] + s.shape[-3:]}")
    out = s.copy()
    if n_t > 1:
        out[..., t - n_t : t - 1, :, :, :] = s[..., t - n_t + 1 : t, :, :, :]
    out[..., t - 1, :, :, :] = f
    return out
