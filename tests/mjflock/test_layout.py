"""Layout draws valid by construction: the paper's layouts kept, flocks of any size started apart, resets of the
ended envs only."""

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjflock
from mjflock import arenas, layout
from mjflock.arena import ArenaError


def _reference_draw(env, key):
    """The paper's draw as it reads, written plainly: 128 i.i.d. starts in the disk (the first whose agents are
    apart), a target on the edge, each obstacle the first of 8 candidates off them, the whole redrawn until valid.
    Returns the layout and whether its first draw had an i.i.d. start apart."""
    c, p = env._consts, env.default_params
    n = env.num_agents

    def once(k):
        k_start, k_target, k_obst = jax.random.split(k, 3)
        k_centre, k_r, k_a = jax.random.split(k_start, 3)
        centre = jax.random.uniform(k_centre, (2,), minval=-c.start_area, maxval=c.start_area)
        r = c.start_radius * jnp.sqrt(jax.random.uniform(k_r, (128, n)))
        a = jax.random.uniform(k_a, (128, n), maxval=2 * jnp.pi)
        pos = centre + jnp.stack([r * jnp.cos(a), r * jnp.sin(a)], axis=-1)
        gap = jnp.linalg.norm(pos[:, :, None] - pos[:, None, :], axis=-1)
        need = c.agent_radius[:, None] + c.agent_radius[None, :] + p.start_separation
        ok = jnp.all((gap >= need) | jnp.eye(n, dtype=bool), axis=(1, 2))
        start = pos[jnp.argmax(ok)]
        target = layout._draw_target(k_target, c.map_size, c.target_margin)
        obstacles = layout._draw_obstacles(k_obst, env._arena_scene, c.obstacle_area, c.obstacle_size_range, start,
                                           target, c.agent_radius, p.start_clearance, p.target_clearance)
        return layout.Layout(obstacles, start, target), ok.any()

    first, apart = once(jax.random.fold_in(key, 0))

    def body(carry):
        i, _, _ = carry
        lay, _ = once(jax.random.fold_in(key, i))
        return i + 1, lay, layout.is_valid(lay, env._static, c, p)

    valid = layout.is_valid(first, env._static, c, p)
    _, lay, _ = jax.lax.while_loop(lambda s: ~s[2], body, (jnp.int32(1), first, valid))
    return lay, apart


def test_the_papers_arena_draws_the_papers_layouts(env):
    keys = jax.random.split(jax.random.PRNGKey(11), 2000)
    ours = jax.jit(jax.vmap(env.draw))(keys)
    ref, apart = jax.jit(jax.vmap(lambda k: _reference_draw(env, k)))(keys)
    same = np.ones(len(keys), bool)
    for a, b in zip(jax.tree.leaves(ours), jax.tree.leaves(ref), strict=True):
        same &= np.all(np.asarray(a == b).reshape(len(keys), -1), axis=1)
    # Every key whose first draw had an i.i.d. start apart draws the same layout to the bit; the others (about 4
    # in 10,000) start on the lattice instead of redrawing.
    assert np.all(same[np.asarray(apart)]), np.flatnonzero(~same & np.asarray(apart))[:5]
    assert same.mean() > 0.99
    # The batched draw (a resets' batch: first 32 candidates each, the rest where none of those is apart) draws
    # the very same layouts.
    for a, b in zip(jax.tree.leaves(env.draw_batch(keys)), jax.tree.leaves(ours), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow  # two more draw programs to compile; the default run keeps under CI's 15 minutes
def test_the_batched_draw_redraws_each_key_as_the_per_key_draw_does(env):
    # A wall of a disk beside the start area, which about half the first draws touch: the batched draw's rounds
    # must give every key the layout the per-key redraw loop gives it (the first valid of fold_in(key, 0), 1, ...).
    c, p, st = env._consts, env.default_params, env._static
    f32 = lambda x: jnp.asarray(x, jnp.float32)  # noqa: E731
    static = type(st)(f32([[3.0, 0.0]]), f32([1.5]), st.box_pos, st.box_half, st.box_yaw)
    keys = jax.random.split(jax.random.PRNGKey(3), 256)
    per_key = jax.jit(jax.vmap(lambda k: layout.draw_layout(k, env._arena_scene, static, c, p)))(keys)
    batched = jax.jit(lambda k: layout.draw_layout_batch(k, env._arena_scene, static, c, p))(keys)
    for a, b in zip(jax.tree.leaves(batched), jax.tree.leaves(per_key), strict=True):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    first = jax.vmap(lambda k: layout.draw_once(jax.random.fold_in(k, 0), env._arena_scene, c, p))(keys)
    redrawn = ~jax.vmap(layout.is_valid, in_axes=(0, None, None, None))(first, static, c, p)
    assert 0.2 < float(redrawn.mean()) < 0.8  # both kinds of key are there
    assert bool(jax.vmap(layout.is_valid, in_axes=(0, None, None, None))(batched, static, c, p).all())


@pytest.mark.slow  # its rare branches; the default run holds draw_batch to draw on the paper's arena (above)
def test_the_batched_start_is_the_per_key_start_on_every_branch(env):
    # A start disk (radius 1.3) where one i.i.d. candidate in ~50 is apart, 64 tried first: per batch of 64 about 16
    # starts miss among those (all 128 tried for them; for the whole batch where more than 16 miss), and some miss
    # among all 128 and take the lattice.
    consts = dataclasses.replace(env._consts, start_radius=1.3, first_candidates=64)
    sep = env.default_params.start_separation
    keys = jax.random.split(jax.random.PRNGKey(2), 1280).reshape(20, 64, 2)
    per_key = jax.vmap(jax.vmap(lambda k: layout._draw_start(k, consts, sep)))(keys)
    batched = jax.vmap(lambda k: layout._draw_start_batch(k, consts, sep))(keys)  # its branches, run as selects
    np.testing.assert_array_equal(np.asarray(batched), np.asarray(per_key))
    one = jax.jit(lambda k: layout._draw_start_batch(k, consts, sep))  # and as branches: another program, equal
    for i in range(len(keys)):  # to a rounding of its sines
        np.testing.assert_allclose(np.asarray(one(keys[i])), np.asarray(per_key[i]), rtol=0, atol=1e-6)
    ok = jax.vmap(jax.vmap(lambda k: layout._iid_start(k, consts, sep, 64)[2]))(keys)
    lattice = ~jax.vmap(jax.vmap(lambda k: layout._iid_start(k, consts, sep)[2]))(keys)
    misses = np.asarray((~ok).sum(axis=1))
    assert lattice.any() and (misses > 16).any() and ((misses > 0) & (misses <= 16)).any(), misses


def _packed(agents, radius=0.2):
    """Twice the radius of the disk a triangular packing of ``agents`` start disks (diameter 2r + sep) fills."""
    need = 2 * radius + mjflock.Params().start_separation
    return 2 * need / 2 * np.sqrt(agents / 0.9069)


def test_sixty_four_agents_start_apart_in_twice_their_packing_radius():
    radius = _packed(64)
    env = mjflock.make(arenas.build(agents=64, start_radius=radius, round_obstacles=0, square_obstacles=0,
                                    walls=False, map_size=60.0))
    assert env.layout_valid_rate == 1.0
    lay = jax.jit(jax.vmap(env.draw))(jax.random.split(jax.random.PRNGKey(0), 64))
    start = np.asarray(lay.start)  # (64 draws, 64 agents, 2)
    gap = np.linalg.norm(start[:, :, None] - start[:, None], axis=-1) + np.eye(64) * 1e9
    assert gap.min() >= 0.4 + mjflock.Params().start_separation
    spread = np.linalg.norm(start - start.mean(axis=1, keepdims=True), axis=-1).max()
    assert spread <= 2 * radius
    assert len({tuple(np.round(s[0], 4)) for s in start}) == 64  # every draw a different start


def test_a_flock_of_sixteen_in_the_disk_a_user_gives_it_starts():
    # 16 agents of radius 0.5, no obstacles, no walls, map 60: the i.i.d. draw needed a start radius of about 9.
    env = mjflock.make(arenas.build(agents=16, agent_radius=0.5, start_radius=6.0, round_obstacles=0,
                                    square_obstacles=0, walls=False, map_size=60.0))
    assert env.layout_valid_rate == 1.0


def test_a_start_disk_too_small_for_its_flock_is_refused_with_the_radius_it_needs():
    with pytest.raises(ArenaError, match=r"start_radius of at least 5\.3 holds 16 agents 2\.1 apart, it is 1\)"):
        mjflock.make(arenas.build(agents=16, agent_radius=0.5, start_radius=1.0, round_obstacles=0,
                                  square_obstacles=0, walls=False, map_size=60.0))


def test_a_target_is_kept_off_walls_that_cover_the_maps_edge():
    env = mjflock.make("corridor")
    assert env._target_blockers is not None and mjflock.make("flocking")._target_blockers is None
    assert env.layout_valid_rate == 1.0


@pytest.mark.slow  # step_pooled is the batch path the default run holds (below); this one is 75 s on the CI's CPU
def test_batched_autoreset_resets_the_ended_envs_in_rounds_with_the_per_env_result(env):
    # Episodes of 3 steps: all 8 envs end together, twice the reset room of 4, so the resets take two rounds.
    num, params = 8, dataclasses.replace(env.default_params, max_steps=3)
    assert mjflock.env.reset_room(num) == 4
    keys = jax.random.split(jax.random.PRNGKey(4), 4)

    def roll(step):
        def body(s, k):
            s, o = step(k, s, jnp.zeros((num, 3, 2)))
            return s, (o.obs, o.reward, o.terminated | o.truncated, s.layout.start)
        return jax.jit(lambda k: jax.lax.scan(body, env.reset_batch(k, num, params), keys)[1])

    batch = lambda k, s, a: env.step_autoreset_batch(k, s, a, params)  # noqa: E731
    per_env = lambda k, s, a: jax.vmap(env.step_autoreset, in_axes=(0, 0, 0, None))(jax.random.split(k, num), s, a, params)  # noqa: E731
    a, b = roll(batch)(jax.random.PRNGKey(3)), roll(per_env)(jax.random.PRNGKey(3))
    assert int(a[2].sum()) == num  # every env ended at the third step
    np.testing.assert_array_equal(np.asarray(a[3]), np.asarray(b[3]))  # the same new layouts
    np.testing.assert_array_equal(np.asarray(a[2]), np.asarray(b[2]))
    for x, y in zip(a[:2], b[:2], strict=True):  # one program against another: equal to a rounding
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=1e-5)


@pytest.mark.slow  # four programs of their own: 84 s on a 2-core CPU; the README's example runs step_pooled by default
def test_pooled_autoreset_starts_ended_envs_from_first_states_made_ahead_in_order(env):
    # Episodes of 2 steps in 4 envs: every env ends at every second step, so the ring of 8 is refilled every
    # second step; the k-th episode to start, anywhere in the batch, starts from the k-th first state made.
    num, params = 4, dataclasses.replace(env.default_params, max_steps=2)
    pool = env.reset_pooled(jax.random.PRNGKey(5), num, params)
    made = jax.jit(lambda j: env._first_states(jax.random.fold_in(pool.key, j), num, params))
    ahead = [made(j) for j in range(6)]  # the refills, in order
    row = lambda tree, i: jax.tree.map(lambda x: x[i], tree)  # noqa: E731
    started = 0
    action = jnp.full((num, 3, 2), 0.3)
    for _ in range(6):
        stepped, ref = env.step_batch(pool.envs, action, params)
        pool, out = env.step_pooled(pool, action, params)
        done = np.asarray(ref.terminated | ref.truncated)
        np.testing.assert_array_equal(np.asarray(out.info["final_obs"]), np.asarray(ref.obs))
        np.testing.assert_array_equal(np.asarray(out.reward), np.asarray(ref.reward))
        for i in range(num):
            want = row(ahead[started // num], started % num) if done[i] else row(stepped, i)
            started += int(done[i])
            for a, b in zip(jax.tree.leaves(row(pool.envs, i)), jax.tree.leaves(want), strict=True):
                np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        np.testing.assert_array_equal(np.asarray(out.obs), np.asarray(pool.envs.obs))
        assert int(pool.left) >= num  # a whole batch can always end at the next step
    assert started == 12 and int(pool.refills) == 2 + 2  # 8 made ahead, then 4 whenever fewer than 4 are left
