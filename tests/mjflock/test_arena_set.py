"""An env over a set of arenas: each episode is its member's own episode (layout, readings, rewards, ends)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjflock
from mjflock import arenas
from mjflock.arena_set import FAR, ArenaSetEnv

# A member unlike the paper's arena in everything a set may vary: no walls, a smaller map, more boxes than circles.
OPEN = arenas.build(walls=False, map_size=30.0, round_obstacles=2, square_obstacles=7, obstacle_size_range=(2.0, 4.0))


@pytest.fixture(scope="module")
def env():
    return mjflock.make(["flocking", OPEN])


@pytest.fixture(scope="module")
def draws(env):
    keys = jax.random.split(jax.random.PRNGKey(3), 48)
    return keys, env.draw_batch(keys)


def test_a_comma_string_and_a_list_make_the_same_set(env):
    other = mjflock.make("flocking,dense")
    assert isinstance(other, ArenaSetEnv) and other.arena.name == "flocking+dense"
    assert other.arena.sha256 != mjflock.make(["dense", "flocking"]).arena.sha256  # the order is the set's
    assert env.obs_size == env.members[0].obs_size and env.arena.map_size == 36.0


def test_each_layout_is_its_members_own_draw_with_walls_and_padding(env, draws):
    keys, batch = draws
    which = np.asarray(batch.arena)
    assert set(which.tolist()) == {0, 1}  # both members are drawn
    pick = jax.vmap(jax.random.split)(keys)
    for i in range(len(keys)):
        member = env.members[which[i]]
        own = member.scene(member.draw(pick[i, 1]))
        got = jax.tree.map(lambda x, i=i: np.asarray(x)[i], batch.obstacles)
        c, b = own.circle_pos.shape[0], own.box_pos.shape[0]
        np.testing.assert_array_equal(got.circle_pos[:c], own.circle_pos)
        np.testing.assert_array_equal(got.box_half[:b], own.box_half)
        assert np.all(got.circle_pos[c:] == FAR) and np.all(got.circle_radius[c:] == 0)
        assert np.all(got.box_pos[b:] == FAR) and np.all(got.box_half[b:] == 0)
        assert float(batch.map_size[i]) == member.arena.map_size
    one = env.draw(keys[5])
    for a, b in zip(jax.tree.leaves(one), jax.tree.leaves(jax.tree.map(lambda x: x[5], batch)), strict=True):
        np.testing.assert_allclose(a, b, atol=1e-6)


def test_an_episode_plays_as_on_its_own_arena(env, draws):
    """Readings, rewards, collisions with the map's edge and walls: the set's step is the member's, in each member."""
    keys, batch = draws
    which = np.asarray(batch.arena)
    actions = jax.random.uniform(jax.random.PRNGKey(1), (12, env.num_agents, 2), minval=-1, maxval=1)
    for j in (0, 1):
        i = int(np.flatnonzero(which == j)[0])
        layout = jax.tree.map(lambda x, i=i: x[i], batch)
        member = env.members[j]
        own = member.draw(jax.vmap(jax.random.split)(keys)[i, 1])  # compiled by the test above
        s, m = env.reset_from(layout), member.reset_from(own)
        np.testing.assert_allclose(s.obs, m.obs, atol=1e-5)
        for a in actions:
            s, out = env.step(s, a)
            m, ref = member.step(m, a)
            np.testing.assert_allclose(out.obs, ref.obs, atol=1e-4)
            np.testing.assert_allclose(out.reward, ref.reward, rtol=1e-5, atol=1e-6)
            assert bool(out.terminated) == bool(ref.terminated)
            if bool(ref.terminated):
                break


def test_a_set_that_differs_in_what_the_policies_see_is_refused():
    with pytest.raises(mjflock.ArenaError, match="rays"):
        mjflock.make("flocking,wide_rays")
    with pytest.raises(mjflock.ArenaError, match="agents"):
        mjflock.make(["flocking", "swarm6"])
    with pytest.raises(mjflock.ArenaError, match="at least two"):
        mjflock.make(["flocking"])


def test_per_arena_fields_are_refused_not_answered_from_one_member(env):
    with pytest.raises(AttributeError, match="members"):
        env.arena.static_round_pos  # noqa: B018
    assert env.arena.ray_range == env.members[0].arena.ray_range


@pytest.mark.slow  # step_pooled's program with every member's draw in its refill: 50 s on a 2-core CPU
def test_pooled_steps_run_episodes_of_every_member(env):
    pool = env.reset_pooled(jax.random.PRNGKey(0), 16)
    step = jax.jit(env.step_pooled)
    seen = set(np.asarray(pool.envs.layout.arena).tolist())
    for _ in range(30):
        pool, _out = step(pool, jnp.zeros((16, env.num_agents, 2)).at[..., 0].set(1.0))
        seen |= set(np.asarray(pool.envs.layout.arena).tolist())
    assert seen == {0, 1}
