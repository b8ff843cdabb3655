"""Rangefinders turned with each agent's heading, and the planar geometry they share with collisions.

Every shape an agent can meet is a vertical prism, so the world at the rays' height is planar:
round shapes are circles and square shapes are boxes turned about z. A ray is cast against their
cross-sections in closed form; ``tests/mjflock/test_parity.py`` checks the readings against
``mujoco.mj_ray`` (MuJoCo C) on the same scene, ``tests/mjflock/test_sensors.py`` on hand-built
shapes. Other agents are not seen (the paper's rangefinders measure "distances between obstacles and the agent").
"""

from __future__ import annotations

import jax.numpy as jnp

_BIG = 1e9


# Sums, maxima and minima over an axis of two (x, y) are written out as elementwise ops: XLA makes
# every reduction a kernel of its own on a GPU, where these geometric terms are otherwise one fused
# loop; the training loop's iteration is a few hundred such small kernels back to back.
def dot(a, b):
    """Dot product of planar vectors over their last axis (of size 2): (..., 2), (..., 2) -> (...)."""
    return a[..., 0] * b[..., 0] + a[..., 1] * b[..., 1]


def length(v):
    """Length of planar vectors (..., 2) -> (...)."""
    return jnp.sqrt(dot(v, v))


def ray_circles(origin, direction, centre, radius):
    """Distance along unit ``direction`` from ``origin`` to each circle; ``_BIG`` where it misses.

    Shapes: origin, direction (..., 2); centre (G, 2), radius (G,) -> (..., G).
    An origin inside a circle reads 0.
    """
    rel = origin[..., None, :] - centre
    b = dot(rel, direction[..., None, :])
    c = dot(rel, rel) - radius**2
    disc = b * b - c
    t = -b - jnp.sqrt(jnp.maximum(disc, 0.0))
    hit = (disc >= 0) & (t >= 0) & (radius > 0)
    return jnp.where(c <= 0, 0.0, jnp.where(hit, t, _BIG))


def _to_box_frame(v, yaw):
    c, s = jnp.cos(yaw), jnp.sin(yaw)
    return jnp.stack([c * v[..., 0] + s * v[..., 1], -s * v[..., 0] + c * v[..., 1]], axis=-1)


def ray_boxes(origin, direction, centre, half, yaw):
    """Distance along unit ``direction`` from ``origin`` to each box; ``_BIG`` where it misses.

    Shapes: origin, direction (..., 2); centre (G, 2), half (G, 2), yaw (G,) -> (..., G).
    Slab method in each box's frame. An origin inside a box reads 0.
    """
    o = _to_box_frame(origin[..., None, :] - centre, yaw)
    d = _to_box_frame(jnp.broadcast_to(direction[..., None, :], o.shape), yaw)
    safe = jnp.where(jnp.abs(d) < 1e-12, 1e-12, d)
    t1 = (-half - o) / safe
    t2 = (half - o) / safe
    # A ray parallel to a slab is inside it for all t or for none.
    inside_slab = jnp.abs(o) <= half
    lo = jnp.where(jnp.abs(d) < 1e-12, jnp.where(inside_slab, -_BIG, _BIG), jnp.minimum(t1, t2))
    hi = jnp.where(jnp.abs(d) < 1e-12, jnp.where(inside_slab, _BIG, -_BIG), jnp.maximum(t1, t2))
    tmin = jnp.maximum(lo[..., 0], lo[..., 1])
    tmax = jnp.minimum(hi[..., 0], hi[..., 1])
    inside = inside_slab[..., 0] & inside_slab[..., 1]
    hit = (tmax >= jnp.maximum(tmin, 0.0)) & (half[..., 0] > 0) & (half[..., 1] > 0)
    return jnp.where(inside, 0.0, jnp.where(hit, jnp.maximum(tmin, 0.0), _BIG))


def circle_distance(point, centre, radius):
    """Signed distance from points (..., 2) to circles (G,): negative inside. -> (..., G)."""
    return length(point[..., None, :] - centre) - radius


def box_distance(point, centre, half, yaw):
    """Signed distance from points (..., 2) to boxes (G,): negative inside. -> (..., G)."""
    p = jnp.abs(_to_box_frame(point[..., None, :] - centre, yaw)) - half
    outside = length(jnp.maximum(p, 0.0))
    inside = jnp.minimum(jnp.maximum(p[..., 0], p[..., 1]), 0.0)
    return jnp.where((half[..., 0] > 0) & (half[..., 1] > 0), outside + inside, _BIG)


def ray_directions(heading, ray_angle):
    """Unit ray directions (n, K, 2) for headings (n,) and relative ray angles (K,)."""
    a = heading[:, None] + ray_angle[None, :]
    return jnp.stack([jnp.cos(a), jnp.sin(a)], axis=-1)


def ray_origins(pos, heading, ray_offset):
    """Ray origins (n, K, 2): agent centres plus the site offsets turned with the heading."""
    c, s = jnp.cos(heading)[:, None], jnp.sin(heading)[:, None]
    ox, oy = ray_offset[None, :, 0], ray_offset[None, :, 1]
    return pos[:, None, :] + jnp.stack([c * ox - s * oy, s * ox + c * oy], axis=-1)


def rangefinders(pos, heading, scene, ray_angle, ray_offset, ray_range):
    """Readings (n, K) of every agent's rays against the scene, clipped to ``ray_range``.

    ``scene`` is a :class:`mjflock.layout.Scene` (circles and boxes, obstacles and walls together).
    """
    origin = ray_origins(pos, heading, ray_offset)
    direction = ray_directions(heading, ray_angle)
    # Every shape's distance side by side, then one minimum (one reduction: a GPU kernel, not two).
    t = jnp.concatenate([
        jnp.full(origin.shape[:-1] + (1,), _BIG),
        ray_circles(origin, direction, scene.circle_pos, scene.circle_radius),
        ray_boxes(origin, direction, scene.box_pos, scene.box_half, scene.box_yaw),
    ], axis=-1).min(-1)
    return jnp.minimum(t, ray_range)


def clearance(points, scene):
    """Signed distance (...,) from each point to the nearest shape of the scene."""
    return jnp.concatenate([
        jnp.full(points.shape[:-1] + (1,), _BIG),
        circle_distance(points, scene.circle_pos, scene.circle_radius),
        box_distance(points, scene.box_pos, scene.box_half, scene.box_yaw),
    ], axis=-1).min(-1)
