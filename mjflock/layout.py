"""Per-episode draw of the obstacles, the flock's start and the target.

An episode never starts in collision: a draw that leaves any agent closer than
``Params.start_clearance`` to a shape, two agents overlapping, or the target inside a shape is
drawn again (``lax.while_loop``). Each part is drawn valid by construction where it can be, so that
the loop almost never runs (under ``vmap`` every env would wait for the unluckiest one):

- the start: the paper's draw (up to 128 i.i.d. uniform candidates in the start disk, the first whose
  agents are apart) and, where none is apart, agents on random points of a randomly turned, shifted and
  jittered triangular lattice, apart by construction; the lattice alone where the flock has more than 8
  agents or the arena's i.i.d. starts would miss in more than one start in 100 (:func:`iid_start_fits`);
- the target: off the static shapes (several candidates where walls come near the map's edge);
- each drawn obstacle: the first of 8 candidates clear of the start and the target.

On the paper's arena the layouts are those of the plain redraw for every key whose first draw had an
i.i.d. start apart (99.96% of keys); ``mjflock.make`` reports the share of valid draws
(``FlockEnv.layout_valid_rate``), warns below 95% and refuses below 50%. :func:`draw_layout_batch` draws
a batch's layouts, the same ones, with the rare parts paid only where some layout of the batch needs them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np
from flax import struct

from mjflock import sensors

_CANDIDATES = 8
# Agents starting close together rarely keep their distances by chance (with start_radius 1.5 and
# 1.5 apart, one random start in 17 does), so the start gets many candidates: they are cheap, and a
# redraw of the whole layout under vmap makes every env wait for the unluckiest one.
_START_CANDIDATES = 128
# Above this many agents the i.i.d. candidates are skipped: their pair checks grow as n^2 per candidate and
# i.i.d. starts of a large flock are almost never apart (16 agents of radius 0.5 in a disk of radius 6: 0 in
# 10,000), so the lattice draws every start.
_IID_MAX_AGENTS = 8
_TARGET_CANDIDATES = 8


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


def _uniform(key, shape, minval=0.0, maxval=1.0):
    """``jax.random.uniform(key, shape, ...)``, drawn flat and reshaped: the same numbers (the counter is the
    flat index), but under ``vmap`` a draw of several dimensions compiles to 3-4x slower code on the CPU."""
    size = 1
    for d in shape:
        size *= d
    return jax.random.uniform(key, (size,), minval=minval, maxval=maxval).reshape(shape)


def _first_valid(valid, values):
    """values[i] for the first i where valid[i] (index 0 if none): valid (C,), values (C, ...)."""
    return values[jnp.argmax(valid)]


def _pairs_apart(pos, agent_radius, separation):
    """Whether every pair of agents is ``separation`` apart, per candidate: pos (C, n, 2) -> (C,).

    Each pair once, on squared distances: on the CPU a third of the all-pairs norm's cost."""
    n = agent_radius.shape[0]
    if n < 2:
        return jnp.ones(pos.shape[:-2], bool)
    i, j = np.triu_indices(n, 1)
    d = pos[..., i, :] - pos[..., j, :]
    need = agent_radius[i] + agent_radius[j] + separation
    return jnp.all(d[..., 0] ** 2 + d[..., 1] ** 2 >= need**2, axis=-1)


def _lattice_grid(radius, min_spacing):
    """Integer coordinates of a triangular lattice (numpy, (P, 2), in units of its spacing) that covers a disk of
    ``radius`` wherever it is shifted by less than a cell, at any spacing of at least ``min_spacing``."""
    m = int(np.ceil(radius / min_spacing)) + 2
    i, k = np.meshgrid(np.arange(-m, m + 1), np.arange(-m, m + 1), indexing="ij")
    pts = np.stack([i + k / 2, k * np.sqrt(3) / 2], axis=-1).reshape(-1, 2)
    return pts[np.linalg.norm(pts, axis=-1) <= m]


def lattice_spacing(n, radius, need, floor=0.0):
    """The start lattice's spacing and each agent's jitter, for ``n`` agents ``need`` apart in a disk of ``radius``.

    Wider than ``need`` where the disk holds about twice the agents at that spacing, so that the start is not a
    rigid grid; each agent then moves up to half the slack in a random direction, which keeps every pair
    ``need`` apart. Never below ``floor`` (see :func:`lattice_floor`). (numpy or jax numbers)"""
    need = need * (1 + 1e-3)  # pairs exactly ``need`` apart would fail the check by a rounding
    spacing = jnp.maximum(jnp.maximum(need, floor),
                          jnp.minimum(1.5 * need, radius * np.sqrt(np.pi / (np.sqrt(3) * n))))
    return spacing, (spacing - need) / 2


def lattice_floor(n, radius, need):
    """The lattice spacing for the arena's own ``need`` (its agents' diameter and the default ``start_separation``):
    the compiled draw holds a lattice of points for this spacing and no closer one (about ``5 n`` points, where
    one for any separation would need 10-20 times more and a third of a draw's time). A start drawn with a
    smaller separation keeps this spacing, apart all the more."""
    return float(lattice_spacing(n, radius, need)[0])


def _lattice_start(key, centre, radius, agent_radius, separation, floor):
    """``n`` agents on randomly chosen points of a randomly turned and shifted triangular lattice in the start
    disk, each jittered: apart by construction wherever the disk holds ``n`` points (``mjflock.make`` checks)."""
    n = agent_radius.shape[0]
    need = 2 * jnp.max(agent_radius) + separation
    spacing, jitter = lattice_spacing(n, radius, need, floor)
    grid = jnp.asarray(_lattice_grid(radius, floor), jnp.float32)
    k_turn, k_shift, k_pick, k_dir, k_len = jax.random.split(key, 5)
    turn = jax.random.uniform(k_turn, (), maxval=2 * jnp.pi)
    rot = jnp.array([[jnp.cos(turn), -jnp.sin(turn)], [jnp.sin(turn), jnp.cos(turn)]])
    shift = _uniform(k_shift, (2,)) * jnp.array([1.0, np.sqrt(3) / 2])
    pts = ((grid + shift) * spacing) @ rot.T
    inside = jnp.sum(pts**2, axis=-1) <= (radius - jitter) ** 2
    score = jnp.where(inside, _uniform(k_pick, (pts.shape[0],)), -1.0)
    best, pick = jax.lax.top_k(score, n)
    ang = _uniform(k_dir, (n,), maxval=2 * jnp.pi)
    step = jitter * jnp.sqrt(_uniform(k_len, (n,)))
    # Where the disk holds fewer than n points, the agents left over are put on its centre, on top of each
    # other: the start is then not apart and the layout is drawn again (mjflock.make refuses such an arena).
    pos = jnp.where((best >= 0)[:, None], pts[pick] + step[:, None] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1),
                    0.0)
    return centre + pos


def _iid_start(key, consts, separation, candidates=_START_CANDIDATES):
    """The paper's start draw: the start disk's centre, and the first of ``candidates`` i.i.d. uniform draws in it
    whose agents are all apart, with whether any is (``None`` for both above ``_IID_MAX_AGENTS`` agents).

    Fewer ``candidates`` draw the first ones of the same numbers (threefry's counter is the flat index), so where
    one of them is apart the start is the same."""
    n = consts.agent_radius.shape[0]
    k_centre, k_r, k_a = jax.random.split(key, 3)
    centre = jax.random.uniform(k_centre, (2,), minval=-consts.start_area, maxval=consts.start_area)
    if n > _IID_MAX_AGENTS or not consts.iid_start:  # the lattice alone (see iid_start_fits)
        return centre, None, None
    r = consts.start_radius * jnp.sqrt(_uniform(k_r, (candidates, n)))
    a = _uniform(k_a, (candidates, n), maxval=2 * jnp.pi)
    pos = centre + jnp.stack([r * jnp.cos(a), r * jnp.sin(a)], axis=-1)  # (C, n, 2)
    ok = _pairs_apart(pos, consts.agent_radius, separation)
    return centre, _first_valid(ok, pos), ok.any()


def _lattice_of(key, centre, consts, separation):
    return _lattice_start(jax.random.fold_in(key, 7), centre, consts.start_radius, consts.agent_radius, separation,
                          consts.lattice_floor)


def _draw_start(key, consts, separation):
    """The flock's start: up to ``_START_CANDIDATES`` i.i.d. uniform draws in the start disk, the first whose
    agents are all apart (the paper's draw); where none is, a lattice start (:func:`_lattice_start`)."""
    centre, iid, ok = _iid_start(key, consts, separation)
    lattice = _lattice_of(key, centre, consts, separation)
    return lattice if iid is None else jnp.where(ok, iid, lattice)


def iid_start_fits(accept: float) -> bool:
    """Whether an arena's starts are the paper's i.i.d. draw, where one candidate in ``1 / accept`` is apart: where
    at most one start in 100 would find none of its ``_START_CANDIDATES`` apart (on the paper's arena one in
    2,500). Elsewhere every start is drawn on the lattice, rather than a mixture of the two draws whose cost
    is both (a batch would compute the lattice for some of its starts at every draw)."""
    return (1.0 - accept) ** _START_CANDIDATES <= 0.01


def first_candidates(accept: float) -> int:
    """How many of a start's i.i.d. candidates every start of a batch tries first (:func:`_draw_start_batch`),
    where one candidate in ``1 / accept`` is apart: the fewest of 16, 32 and 64 that leave at most a fifth of
    the starts to try all of them (on the paper's arena 32: one start in 7 tries all), or all of them."""
    for c in (16, 32, 64):
        if (1.0 - accept) ** c <= 0.2:
            return c
    return _START_CANDIDATES


def _draw_start_batch(keys, consts, separation):
    """:func:`_draw_start` for a batch of keys: the same starts, at a half to two thirds of the cost.

    Each start tries its first ``consts.first_candidates`` i.i.d. candidates; the starts that found none apart,
    up to a quarter of the batch, try all of them, and if more did, the whole batch does; the lattice (needed by
    one start in 2,500 on the paper's arena) is computed only where some start of the batch needs it. These are
    branches of the batch, not of each start: under a further ``vmap`` every branch runs for every start, with
    the same result."""
    b = keys.shape[0]
    one = lambda c: jax.vmap(lambda k: _iid_start(k, consts, separation, c))  # noqa: E731
    first = min(consts.first_candidates, _START_CANDIDATES)
    centre, iid, ok = one(first)(keys)

    def lattice():
        return jax.vmap(_lattice_of, in_axes=(0, 0, None, None))(keys, centre, consts, separation)

    if iid is None:
        return lattice()
    if first < _START_CANDIDATES:
        room = max(1, b // 4)

        def the_rest(iid_ok):
            idx = jnp.nonzero(~iid_ok[1], size=room, fill_value=b)[0]
            _, more, more_ok = one(_START_CANDIDATES)(keys[jnp.minimum(idx, b - 1)])
            return iid_ok[0].at[idx].set(more, mode="drop"), iid_ok[1].at[idx].set(more_ok, mode="drop")

        def all_of_them(_):
            return one(_START_CANDIDATES)(keys)[1:]

        misses = b - ok.sum()
        iid, ok = jax.lax.cond(misses == 0, lambda x: x,
                               lambda x: jax.lax.cond(misses <= room, the_rest, all_of_them, x), (iid, ok))
    return jax.lax.cond(ok.all(), lambda: iid, lambda: jnp.where(ok[:, None, None], iid, lattice()))


def start_acceptance(n: int, radius: float, agent_radius, separation: float, samples: int = 32_768) -> float:
    """The share of i.i.d. start candidates (``n`` agents uniform in a disk of ``radius``) whose agents are all
    ``separation`` apart: a numpy estimate on ``samples`` candidates of a fixed seed, no program to compile
    (``nan`` above ``_IID_MAX_AGENTS`` agents, where none is drawn)."""
    if n > _IID_MAX_AGENTS:
        return float("nan")
    rng = np.random.default_rng(0)
    r = radius * np.sqrt(rng.random((samples, n)))
    a = rng.random((samples, n)) * 2 * np.pi
    pos = np.stack([r * np.cos(a), r * np.sin(a)], axis=-1)
    return float(jnp.mean(_pairs_apart(jnp.asarray(pos, jnp.float32), jnp.asarray(agent_radius, jnp.float32),
                                       separation)))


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
        return _uniform(k, (m, _CANDIDATES, 2), minval=-area, maxval=area)

    def sizes(k, m, default):
        if size_range is None:
            return jnp.broadcast_to(default[:, None], (m, _CANDIDATES))
        return _uniform(k, (m, _CANDIDATES), minval=size_range[0], maxval=size_range[1]) / 2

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


def _draw_clear_target(key, static: Scene | None, map_size, margin, target_clear):
    """The target (:func:`_draw_target` from ``key``), or where that one lies in a static shape, the first of
    further candidates (keys ``fold_in(key, j)``) that does not: walls that cover parts of the map's edge (a
    corridor) then cost no redraw of the whole layout."""
    first = _draw_target(key, map_size, margin)
    if static is None or static.circle_pos.shape[0] + static.box_pos.shape[0] == 0:
        return first
    more = jax.vmap(lambda j: _draw_target(jax.random.fold_in(key, j), map_size, margin))(
        jnp.arange(1, _TARGET_CANDIDATES))
    cands = jnp.concatenate([first[None], more], axis=0)
    return _first_valid(sensors.clearance(cands, static) > target_clear, cands)


def target_blockers(static: Scene, map_size, margin, target_clear) -> Scene | None:
    """The static shapes a drawn target must be kept off, or None where none comes near any place the target can
    be drawn (walls along the map's edge, as in the paper's arena): then the target needs no candidates.

    Checked on points every 0.05 units along the four segments the target is drawn on, with a unit to spare (a
    target_clearance raised later is still covered), so a shape that passes lies clear of every drawn target."""
    if static.circle_pos.shape[0] + static.box_pos.shape[0] == 0:
        return None
    half = map_size / 2 - margin
    along = np.arange(-half, half + 0.05, 0.05)
    edge = np.full_like(along, half)
    pts = np.concatenate([np.stack(p, -1) for p in ((edge, along), (-edge, along), (along, edge), (along, -edge))])
    near = float(jnp.min(sensors.clearance(jnp.asarray(pts, jnp.float32), static))) <= target_clear + 1.0
    return static if near else None


def draw_once(key, arena_scene: Scene, consts, params, static: Scene | None = None) -> Layout:
    """One draw of an episode layout, not yet checked (see :func:`is_valid`); ``static`` (the walls): the target
    avoids them."""
    k_start, k_target, k_obst = jax.random.split(key, 3)
    start = _draw_start(k_start, consts, params.start_separation)
    return _around_start(k_target, k_obst, start, arena_scene, consts, params, static)


def draw_once_batch(keys, arena_scene: Scene, consts, params, static: Scene | None = None) -> Layout:
    """``jax.vmap(draw_once)`` over ``keys``, the same layouts, the start by :func:`_draw_start_batch`."""
    ks = jax.vmap(lambda k: jax.random.split(k, 3))(keys)
    start = _draw_start_batch(ks[:, 0], consts, params.start_separation)
    return jax.vmap(_around_start, in_axes=(0, 0, 0, None, None, None, None))(
        ks[:, 1], ks[:, 2], start, arena_scene, consts, params, static)


def _around_start(k_target, k_obst, start, arena_scene: Scene, consts, params, static: Scene | None) -> Layout:
    """A drawn start's layout: the target, then the obstacles kept off both."""
    target = _draw_clear_target(k_target, static, consts.map_size, consts.target_margin, params.target_clearance)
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


def draw_layout(key, arena_scene: Scene, static: Scene, consts, params, blockers: Scene | None = None) -> Layout:
    """Draw one valid episode layout; redraws (rarely) until it is valid.

    ``arena_scene`` holds the randomised obstacles as the MJCF places them, ``static`` the walls,
    ``consts`` the arena's layout numbers (see :class:`mjflock.env.EnvConsts`), ``blockers`` the static shapes
    the target must avoid (:func:`target_blockers`). Each part of a draw is valid by construction where it can
    be (the start on a lattice when no i.i.d. candidate is apart; the target off the walls; each obstacle off the
    start and target), so on the gallery's arenas a redraw is needed in none of 10,000 draws; the loop remains
    for arenas whose shapes leave the start no room.
    """
    first = draw_once(jax.random.fold_in(key, 0), arena_scene, consts, params, blockers)
    return _redraw(key, first, arena_scene, static, consts, params, blockers)


def _redraw(key, first: Layout, arena_scene, static, consts, params, blockers) -> Layout:
    """``first`` (the draw from ``fold_in(key, 0)``) if valid, else the first valid of the draws from
    ``fold_in(key, 1)``, ``fold_in(key, 2)``, ..."""

    def body(carry):
        i, _, _ = carry
        layout = draw_once(jax.random.fold_in(key, i), arena_scene, consts, params, blockers)
        return i + 1, layout, is_valid(layout, static, consts, params)

    _, layout, _ = jax.lax.while_loop(lambda c: ~c[2], body, (jnp.int32(1), first, is_valid(first, static, consts, params)))
    return layout


def draw_layout_batch(keys, arena_scene: Scene, static: Scene, consts, params, blockers: Scene | None = None):
    """``jax.vmap(draw_layout)`` over ``keys`` (the same layouts), with the batch's rare costs paid only when some
    layout of the batch needs them: the lattice start (see :func:`_draw_start_batch`) and the redraw loop, whose
    every round under ``vmap`` would otherwise check the whole batch again."""
    first = draw_once_batch(jax.vmap(jax.random.fold_in, in_axes=(0, None))(keys, 0), arena_scene, consts, params,
                            blockers)
    valid = jax.vmap(is_valid, in_axes=(0, None, None, None))(first, static, consts, params)
    redraw = jax.vmap(_redraw, in_axes=(0, 0, None, None, None, None, None))
    return jax.lax.cond(valid.all(), lambda: first,
                        lambda: redraw(keys, first, arena_scene, static, consts, params, blockers))
