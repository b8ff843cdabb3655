"""Top-down frames of the flocking task as RGB arrays, rasterised with numpy: no OpenGL context, display or extra
package, so they come the same on a headless CI machine as on a laptop.

    frame = render.render_state(env, state)            # (480, 480, 3) uint8: one state of one env
    frames = render.render_states(env, states)         # (T, 480, 480, 3): states stacked along a time axis, trails

A frame shows the map's edge, the static walls, the episode's obstacles, the target with its arrival circle
(``d_arrive``), each agent in its colour with its path so far, and every rangefinder ray from its origin to what it
reads: red where it sees something closer than its range, grey where it sees nothing. Shapes are drawn by their
signed distance to each pixel's centre, which gives a one-pixel antialiased edge.

MuJoCo's own renderer would need an OpenGL context (EGL, OSMesa or a display), which a headless machine often lacks,
and would draw the arena's 3D bodies, not the rays as the env casts them; the task is planar, so a plane is drawn.
``python -m viz.replay --out x.gif`` (or ``.mp4``, ``.png``) writes these frames as files; the PettingZoo wrapper's
``render_mode="rgb_array"`` returns them.
"""

from __future__ import annotations

import numpy as np

from mjflock.arena import Arena

PALETTE = np.array([[31, 119, 180], [255, 127, 14], [44, 160, 44], [214, 39, 40], [148, 103, 189],
                    [140, 86, 75], [227, 119, 194], [127, 127, 127], [188, 189, 34], [23, 190, 207]], np.uint8)
WALL = (77, 77, 82)
OBSTACLE = (115, 115, 122)
TARGET = (217, 38, 38)
RAY_NEAR = (230, 40, 40)
RAY_FAR = (160, 160, 160)
EDGE = (0, 0, 0)
BACKGROUND = (255, 255, 255)


def agent_colors(n: int) -> np.ndarray:
    """(n, 3) uint8 colour of each agent, the same in every view (frames, pictures, rerun recordings)."""
    return PALETTE[np.arange(n) % len(PALETTE)]


class Canvas:
    """An RGB image over a square of the plane, ``lo`` to ``hi`` in both x and y (y up), with antialiased shapes."""

    def __init__(self, size: int, lo: float | tuple[float, float], hi: float | tuple[float, float]):
        if size < 16:
            raise ValueError(f"render: a frame must be at least 16 pixels wide, not {size}.")
        self.size = int(size)
        self.lo = np.broadcast_to(np.asarray(lo, np.float64), (2,))
        span = float(np.max(np.broadcast_to(np.asarray(hi, np.float64), (2,)) - self.lo))
        self.scale = self.size / span  # pixels per unit
        self.image = np.empty((self.size, self.size, 3), np.float32)
        self.image[:] = BACKGROUND

    def _window(self, lo, hi):
        """Pixel rows and columns covering the world box [lo, hi] (one pixel of margin), and their centres."""
        c0, c1 = np.floor((np.asarray(lo) - self.lo) * self.scale - 1).astype(int), \
            np.ceil((np.asarray(hi) - self.lo) * self.scale + 1).astype(int)
        cols = np.arange(max(c0[0], 0), min(c1[0], self.size))
        rows = np.arange(max(self.size - c1[1], 0), min(self.size - c0[1], self.size))
        x = self.lo[0] + (cols + 0.5) / self.scale
        y = self.lo[1] + (self.size - rows - 0.5) / self.scale
        return rows, cols, x[None, :], y[:, None]

    def _paint(self, rows, cols, distance, color, alpha):
        """Blend ``color`` where the signed distance (world units, negative inside) covers each pixel."""
        if rows.size == 0 or cols.size == 0:
            return
        cover = np.clip(0.5 - distance * self.scale, 0.0, 1.0)[..., None] * alpha
        block = self.image[rows[0]:rows[-1] + 1, cols[0]:cols[-1] + 1]
        block *= 1.0 - cover
        block += cover * np.asarray(color, np.float32)

    def disk(self, center, radius: float, color, alpha: float = 1.0, ring: float | None = None):
        """A filled disk, or with ``ring`` (a width) its circle alone."""
        c = np.asarray(center, np.float64)
        rows, cols, x, y = self._window(c - radius - (ring or 0), c + radius + (ring or 0))
        d = np.hypot(x - c[0], y - c[1]) - radius
        self._paint(rows, cols, d if ring is None else np.abs(d) - ring / 2, color, alpha)

    def box(self, center, half, yaw: float, color, alpha: float = 1.0):
        """A rectangle of half-sizes ``half``, turned by ``yaw`` about its centre."""
        c, h = np.asarray(center, np.float64), np.asarray(half, np.float64)
        reach = float(np.hypot(*h))
        rows, cols, x, y = self._window(c - reach, c + reach)
        cos, sin = np.cos(yaw), np.sin(yaw)
        u, v = cos * (x - c[0]) + sin * (y - c[1]), -sin * (x - c[0]) + cos * (y - c[1])
        qx, qy = np.abs(u) - h[0], np.abs(v) - h[1]
        d = np.hypot(np.maximum(qx, 0), np.maximum(qy, 0)) + np.minimum(np.maximum(qx, qy), 0)
        self._paint(rows, cols, d, color, alpha)

    def segment(self, p, q, width: float, color, alpha: float = 1.0):
        """A line from ``p`` to ``q``, ``width`` world units wide."""
        p, q = np.asarray(p, np.float64), np.asarray(q, np.float64)
        rows, cols, x, y = self._window(np.minimum(p, q) - width, np.maximum(p, q) + width)
        pq = q - p
        t = np.clip(((x - p[0]) * pq[0] + (y - p[1]) * pq[1]) / max(float(pq @ pq), 1e-12), 0.0, 1.0)
        d = np.hypot(x - p[0] - t * pq[0], y - p[1] - t * pq[1]) - width / 2
        self._paint(rows, cols, d, color, alpha)

    def rgb(self) -> np.ndarray:
        """The image, (size, size, 3) uint8."""
        return np.clip(np.rint(self.image), 0, 255).astype(np.uint8)


def world_view(arena: Arena) -> tuple[float, float]:
    """The square a frame of the arena's frame shows: the map and one unit around it."""
    half = arena.map_size / 2
    return -half - 1.0, half + 1.0


def _shapes(canvas: Canvas, circles, boxes, color, limit: float):
    for p, r in zip(*circles, strict=True):
        if r > 0 and np.all(np.abs(p) < limit + r):  # parked shapes of an obstacle pool lie far outside
            canvas.disk(p, float(r), color)
    for p, h, y in zip(*boxes, strict=True):
        if np.all(h > 0) and np.all(np.abs(p) < limit + h.max()):
            canvas.box(p, h, float(y), color)


def draw(arena: Arena, d_arrive: float, target, pos, heading, readings, obstacles=None, trail=None,
         world: bool = True, view: tuple | None = None, size: int = 480) -> np.ndarray:
    """One frame, (size, size, 3) uint8, from numpy numbers.

    Args:
        arena: the arena (its map, walls, agent radii and rays).
        d_arrive: the arrival radius drawn around ``target`` (2,).
        pos, heading, readings: the agents' positions (n, 2), headings (n,) and ray readings (n, K).
        obstacles: the episode's obstacles (a :class:`mjflock.layout.Scene` of numpy arrays), or None.
        trail: the agents' positions so far (t+1, n, 2), drawn as paths; None draws none.
        world: positions in the arena's frame: the map's edge and the walls are drawn. False: relative positions
            (a demonstration without its layout), agents and rays alone.
        view: ``(lo, hi)``, the square shown; by default :func:`world_view` (``world``) or one around ``pos``.
        size: pixels per side.
    """
    pos, heading, readings = np.asarray(pos, np.float64), np.asarray(heading), np.asarray(readings)
    target = np.asarray(target, np.float64)
    if view is None:
        if world:
            view = world_view(arena)
        else:
            lo, hi = np.minimum(pos.min(0), target) - 4, np.maximum(pos.max(0), target) + 4
            view = (lo, lo + float(np.max(hi - lo)))
    canvas = Canvas(size, *view)
    line = 1.2 / canvas.scale  # a line about a pixel wide
    half = arena.map_size / 2
    if world:
        for a, b in [((-half, -half), (half, -half)), ((half, -half), (half, half)), ((half, half), (-half, half)),
                     ((-half, half), (-half, -half))]:
            canvas.segment(a, b, 1.5 * line, EDGE)
        _shapes(canvas, (arena.static_round_pos, arena.static_round_radius),
                (arena.static_square_pos, arena.static_square_half, arena.static_square_yaw), WALL, half)
    if obstacles is not None:
        _shapes(canvas, (np.asarray(obstacles.circle_pos), np.asarray(obstacles.circle_radius)),
                (np.asarray(obstacles.box_pos), np.asarray(obstacles.box_half), np.asarray(obstacles.box_yaw)),
                OBSTACLE, half)
    canvas.disk(target, float(d_arrive), TARGET, alpha=0.8, ring=1.5 * line)
    canvas.disk(target, 0.2, TARGET)
    colors = agent_colors(len(pos))
    if trail is not None:
        trail = np.asarray(trail, np.float64)
        for i in range(len(pos)):
            for t in range(len(trail) - 1):
                canvas.segment(trail[t, i], trail[t + 1, i], 1.5 * line, colors[i])
    for i in range(len(pos)):
        c, s = np.cos(heading[i]), np.sin(heading[i])
        for k, angle in enumerate(arena.ray_angle):
            off = arena.ray_offset[k]
            origin = pos[i] + np.array([c * off[0] - s * off[1], s * off[0] + c * off[1]])
            d = float(readings[i, k])
            end = origin + d * np.array([np.cos(heading[i] + angle), np.sin(heading[i] + angle)])
            near = d < arena.ray_range - 1e-6
            canvas.segment(origin, end, line, RAY_NEAR if near else RAY_FAR, alpha=0.9 if near else 0.6)
    for i in range(len(pos)):
        canvas.disk(pos[i], float(arena.agent_radius[i]), colors[i])
    return canvas.rgb()


def positions(env, qpos) -> np.ndarray:
    """``env.positions`` in numpy, for any leading axes of ``qpos``."""
    return np.asarray(env.arena.agent_home) + np.asarray(qpos)[..., np.asarray(env.arena.qpos_adr)]


def render_state(env, state, trail=None, size: int = 480) -> np.ndarray:
    """The frame of one env's ``state`` (an :class:`mjflock.State`), (size, size, 3) uint8; ``trail`` as in
    :func:`draw`."""
    if np.ndim(state.t) != 0:
        raise ValueError(f"render_state draws one env's state; this one has a batch axis of {np.shape(state.t)} "
                         "(take one with jax.tree.map(lambda x: x[i], state), or use render_states for a time axis).")
    import jax

    state = jax.device_get(state)
    return draw(env.arena, float(env.default_params.d_arrive), state.layout.target, positions(env, state.qpos),
                state.heading, state.readings, state.layout.obstacles, trail, size=size)


def render_states(env, states, size: int = 480) -> np.ndarray:
    """Frames of states stacked along a leading time axis (one env's episode, as ``jax.lax.scan`` collects it),
    (T, size, size, 3) uint8, each with the agents' paths since the first state or the last reset (``t == 0``)."""
    import jax

    states = jax.device_get(states)
    if np.ndim(states.t) != 1:
        raise ValueError(f"render_states takes states stacked along one time axis; these have t of shape "
                         f"{np.shape(states.t)}.")
    pos = positions(env, states.qpos)
    out, start = [], 0
    for t in range(len(states.t)):
        start = t if int(states.t[t]) == 0 else start
        one = jax.tree.map(lambda x: x[t], states)  # noqa: B023
        out.append(draw(env.arena, float(env.default_params.d_arrive), one.layout.target, pos[t], one.heading,
                        one.readings, one.layout.obstacles, pos[start:t + 1], size=size))
    return np.stack(out)
