"""Per-episode draw of the obstacles, the flock's start and the target.

An episode never starts in collision: a draw that leaves any agent closer than
``Params.start_clearance`` to a shape, two agents overlapping, or the target inside a shape is
drawn again (``lax.while_loop``). Each part is drawn from several candidates at once so that the
loop almost never runs; ``mjflock.make`` refuses an arena whose layouts are rarely valid.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct

from mjflock import sensors

_CANDIDATES = 8
# Agents starting close together rarely keep their distances by chance (with start_radius 1.5 and
# 1.5 apart, one random start in 17 does), so the start gets many candidates: they are cheap, and a
# redraw of the whole layout under vmap makes every env wait for the unluckiest one.
_START_CANDIDATES = 128


@struct.dataclass
class Scene:
    """Planar shapes at the rays' height: circles and boxes turned about z."""

    circle_pos: jax.Array  # (Gc, 2)
    circle_radius: jax.Array  # (Gc,)
    box_pos: jax.Array  # (Gb, 2)
    box_half: jax.Array  # (Gb, 2)
    box_yaw: jax.Array  # (Gb,)

    def concat(self, other: Scene) -> Scene:
        return jax.tree.map(lambda a, b: jnp.concatenate([a, b], axis=0), self, other)


@struct.dataclass
class Layout:
    """One episode's draw: the randomised obstacles, the agents' start and the target."""

    obstacles: Scene
    start: jax.Array  # (n, 2)
    target: jax.Array  # (2,)


def _first_valid(valid, values):
    """values[i] for the first i where valid[i] (index 0 if none): valid (C,), values (C, ...)."""
    return values[jnp.argmax(valid)]


def _draw_start(key, centre_area, radius, agent_radius, separation):
    n = agent_radius.shape[0]
    k_centre, k_r, k_a = jax.random.split(key, 3)
    centre = jax.random.uniform(k_centre, (2,), minval=-centre_area, maxval=centre_area)
    r = radius * jnp.sqrt(jax.random.uniform(k_r, (_START_CANDIDATES, n)))
    a = jax.random.uniform(k_a, (_START_CANDIDATES, n), maxval=2 * jnp.pi)
    pos = centre + jnp.stack([r * jnp.cos(a), r * jnp.sin(a)], axis=-1)  # (C, n, 2)
    gap = jnp.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
    need = agent_radius[:, None] + agent_radius[None, :] + separation
    ok = jnp.all((gap >= need) | jnp.eye(n, dtype=bool), axis=(1, 2))
    return _first_valid(ok, pos)


def _draw_target(key, map_size, margin):
    k_side, k_along = jax.random.split(key)
    side = jax.random.randint(k_side, (), 0, 4)
    half = map_size / 2 - margin
    along = jax.random.uniform(k_along, (), minval=-half, maxval=half)
    xy = jnp.array([[half, along], [-half, along], [along, half], [along, -half]])
    return xy[side]


def _draw_obstacles(key, arena_scene: Scene, area, size_range, start, target, agent_radius, clearance, target_clear):
    """Re-draw positions (and sizes) of the randomised obstacles, keeping them off the start and target."""
    k_rp, k_rs, k_bp, k_bs = jax.random.split(key, 4)
    keep = jnp.concatenate([start, target[None]], axis=0)
    keep_r = jnp.concatenate([agent_radius + clearance, jnp.array([target_clear])])

    def positions(k, m):
        return jax.random.uniform(k, (m, _CANDIDATES, 2), minval=-area, maxval=area)

    def sizes(k, m, default):
        if size_range is None:
            return jnp.broadcast_to(default[:, None], (m, _CANDIDATES))
        return jax.random.uniform(k, (m, _CANDIDATES), minval=size_range[0], maxval=size_range[1]) / 2

    mc = arena_scene.circle_pos.shape[0]
    c_pos = positions(k_rp, mc)
    c_rad = sizes(k_rs, mc, arena_scene.circle_radius)
    c_gap = jnp.linalg.norm(c_pos[:, :, None, :] - keep, axis=-1) - c_rad[..., None] - keep_r
    c_ok = jnp.all(c_gap > 0, axis=-1)
    pick = jnp.argmax(c_ok, axis=1)
    circle_pos = jnp.take_along_axis(c_pos, pick[:, None, None], axis=1)[:, 0]
    circle_radius = jnp.take_along_axis(c_rad, pick[:, None], axis=1)[:, 0]

    mb = arena_scene.box_pos.shape[0]
    b_pos = positions(k_bp, mb)
    b_half = sizes(k_bs, mb, arena_scene.box_half[:, 0]) if mb else jnp.zeros((0, _CANDIDATES))
    b_half2 = jnp.stack([b_half, b_half], axis=-1)
    if size_range is None and mb:
        b_half2 = jnp.broadcast_to(arena_scene.box_half[:, None, :], (mb, _CANDIDATES, 2))
    yaw = jnp.broadcast_to(arena_scene.box_yaw[:, None], (mb, _CANDIDATES))
    flat = lambda x: x.reshape((-1,) + x.shape[2:])  # noqa: E731
    b_gap = sensors.box_distance(keep, flat(b_pos), flat(b_half2), flat(yaw)).T.reshape(mb, _CANDIDATES, len(keep))
    b_ok = jnp.all(b_gap - keep_r > 0, axis=-1)
    pick = jnp.argmax(b_ok, axis=1) if mb else jnp.zeros((0,), jnp.int32)
    box_pos = jnp.take_along_axis(b_pos, pick[:, None, None], axis=1)[:, 0]
    box_half = jnp.take_along_axis(b_half2, pick[:, None, None], axis=1)[:, 0]
    return Scene(circle_pos, circle_radius, box_pos, box_half, arena_scene.box_yaw)


def layout_is_valid(layout: Layout, static: Scene, agent_radius, map_size, clearance, separation, target_clear):
    """True when no agent touches a shape, another agent or the map edge and the target is free."""
    scene = layout.obstacles.concat(static)
    n = agent_radius.shape[0]
    agent_gap = sensors.clearance(layout.start, scene) - agent_radius
    gap = jnp.linalg.norm(layout.start[:, None] - layout.start[None], axis=-1)
    pairs = (gap >= agent_radius[:, None] + agent_radius[None] + separation) | jnp.eye(n, dtype=bool)
    inside = jnp.all(jnp.abs(layout.start) + agent_radius[:, None] < map_size / 2)
    return (
        jnp.all(agent_gap > clearance)
        & jnp.all(pairs)
        & inside
        & (sensors.clearance(layout.target, scene) > target_clear)
    )


def draw_once(key, arena_scene: Scene, consts, params) -> Layout:
    """One draw of an episode layout, not yet checked (see :func:`is_valid`)."""
    k_start, k_target, k_obst = jax.random.split(key, 3)
    start = _draw_start(k_start, consts.start_area, consts.start_radius, consts.agent_radius,
                        params.start_separation)
    target = _draw_target(k_target, consts.map_size, consts.target_margin)
    if consts.obstacle_area is None:
        obstacles = arena_scene
    else:
        obstacles = _draw_obstacles(k_obst, arena_scene, consts.obstacle_area, consts.obstacle_size_range,
                                    start, target, consts.agent_radius, params.start_clearance,
                                    params.target_clearance)
    return Layout(obstacles, start, target)


def is_valid(layout: Layout, static: Scene, consts, params):
    """:func:`layout_is_valid` with the arena's numbers and the env's clearances."""
    return layout_is_valid(layout, static, consts.agent_radius, consts.map_size, params.start_clearance,
                           params.start_separation, params.target_clearance)


def draw_layout(key, arena_scene: Scene, static: Scene, consts, params) -> Layout:
    """Draw one valid episode layout; redraws (rarely) until it is valid.

    ``arena_scene`` holds the randomised obstacles as the MJCF places them, ``static`` the walls,
    ``consts`` the arena's layout numbers (see :class:`mjflock.env.EnvConsts`).
    """

    def body(carry):
        i, _, _ = carry
        layout = draw_once(jax.random.fold_in(key, i), arena_scene, consts, params)
        return i + 1, layout, is_valid(layout, static, consts, params)

    first = draw_once(jax.random.fold_in(key, 0), arena_scene, consts, params)
    _, layout, _ = jax.lax.while_loop(lambda c: ~c[2], body, (jnp.int32(1), first, is_valid(first, static, consts, params)))
    return layout
