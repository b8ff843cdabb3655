"""The six reward terms on hand-built states, and their weighted sum inside one env step (Table I, L = 36)."""

import jax
import jax.numpy as jnp
import numpy as np

from mjflock import rewards


def test_terms_are_named_in_table_order():
    assert rewards.TERMS == ("nav", "flock", "col", "cross", "time", "stab")


def test_distances():
    pos = jnp.array([[0.0, 0.0], [3.0, 0.0], [0.0, 3.0]])
    # Flock centre (1, 1): |(-1, -1)| = sqrt 2, |(2, -1)| = |(-1, 2)| = sqrt 5.
    np.testing.assert_allclose(rewards.flock_distance(pos), [np.sqrt(2), np.sqrt(5), np.sqrt(5)], rtol=1e-6)
    # Target (3, 4): |(-3, -4)| = 5, |(0, -4)| = 4, |(-3, -1)| = sqrt 10.
    np.testing.assert_allclose(rewards.target_distance(pos, jnp.array([3.0, 4.0])), [5, 4, np.sqrt(10)], rtol=1e-6)


def test_nav_rewards_getting_closer():
    # 5 -> 4.5 is 0.5 closer; 4 -> 4.2 is 0.2 further; 3 -> 3 no change.
    np.testing.assert_allclose(rewards.nav(jnp.array([5.0, 4.0, 3.0]), jnp.array([4.5, 4.2, 3.0])), [0.5, -0.2, 0.0],
                               atol=1e-6)


def test_flock_penalises_only_beyond_the_threshold():
    prev = jnp.array([2.5, 1.0, 1.0, 2.0])
    now = jnp.array([2.0, 2.0, 1.2, 1.0])
    # th_f = 1.5: relu(1.0) - relu(0.5) = 0.5; relu(-0.5) - relu(0.5) = -0.5; both inside: 0;
    # relu(0.5) - relu(-0.5) = 0.5 (coming back inside counts only the part beyond the threshold).
    np.testing.assert_allclose(rewards.flock(prev, now, 1.5), [0.5, -0.5, 0.0, 0.5], atol=1e-6)


def test_col_uses_the_nearest_reading():
    readings = jnp.array([
        [5.0, 0.5, 3.0],  # d_obs = 0.5: (0.5 - 1)^3 = -0.125
        [5.0, 1.0, 5.0],  # d_obs = 1 is not < th_col: 0
        [5.0, 5.0, 5.0],  # nothing in range: 0
        [0.0, 2.0, 2.0],  # touching: (0 - 1)^3 = -1
    ])
    np.testing.assert_allclose(rewards.col(readings, 1.0), [-0.125, 0.0, 0.0, -1.0], atol=1e-6)
    # th_col = 2: (0.5 - 2)^3 = -3.375, (1 - 2)^3 = -1, 0, (0 - 2)^3 = -8.
    np.testing.assert_allclose(rewards.col(readings, 2.0), [-3.375, -1.0, 0.0, -8.0], atol=1e-6)


def test_cross_sums_over_close_neighbours():
    pos = jnp.array([[0.0, 0.0], [1.0, 0.0], [0.0, 0.5], [10.0, 0.0]])
    # d01 = 1, d02 = 0.5, d12 = sqrt(1.25) = 1.1180, agent 3 far from all (th_cross = 1.5):
    # agent0: (1 - 1.5)^3 + (0.5 - 1.5)^3 = -0.125 - 1 = -1.125
    # agent1: (1 - 1.5)^3 + (1.1180 - 1.5)^3 = -0.125 - 0.05573 = -0.18073
    # agent2: (0.5 - 1.5)^3 + (1.1180 - 1.5)^3 = -1 - 0.05573 = -1.05573
    d12 = np.sqrt(1.25)
    expected = [-1.125, -0.125 + (d12 - 1.5) ** 3, -1.0 + (d12 - 1.5) ** 3, 0.0]
    np.testing.assert_allclose(rewards.cross(pos, 1.5), expected, rtol=1e-5)
    np.testing.assert_allclose(expected[1], -0.18073, atol=1e-5)


def test_time_and_stab():
    np.testing.assert_array_equal(rewards.time(3), [-1.0, -1.0, -1.0])
    np.testing.assert_allclose(rewards.stab(jnp.array([0.0, 0.5, 1.0])), [0.0, -0.5, -1.0])


def test_step_reward_is_the_table_weighted_sum_of_its_terms(env, jit_reset, jit_step):
    """A state where every term is non-zero for some agent; reward = (c / 36) . terms with Table I's c."""
    s = jit_reset(jax.random.PRNGKey(0))
    obst = s.layout.obstacles
    home = env.arena.agent_home
    # Agent 0 at the origin pushes +x at half force: velocity 0.25 per step (accel_max 0.5 x |F| 0.5), so it
    # ends at (0.25, 0), facing +x. Agents 1 and 2 stay 1.2 apart: r_cross = (1.2 - 1.5)^3 = -0.027 each.
    pos = np.array([[0.0, 0.0], [-3.0, 3.0], [-3.0, 4.2]])
    target = jnp.array([16.0, 0.0])
    # One round obstacle straight ahead, 0.7 from where agent 0 ends: r_col = (0.7 - 1)^3 = -0.027.
    r0 = float(obst.circle_radius[0])
    circles = (obst.circle_pos + 100.0).at[0].set(jnp.array([0.25 + 0.7 + r0, 0.0]))
    obst = obst.replace(circle_pos=circles, box_pos=obst.box_pos + 100.0)
    qpos = s.qpos.at[env.arena.qpos_adr].set(jnp.asarray(pos - home, jnp.float32))
    s = s.replace(qpos=qpos, layout=s.layout.replace(obstacles=obst, target=target),
                  d_target=rewards.target_distance(jnp.asarray(pos), target), d_flock=rewards.flock_distance(pos))
    action = jnp.array([[0.0, 0.0], [-1.0, 0.0], [-1.0, 0.0]])  # |F| = (a0 + 1) / 2 = 0.5, 0, 0; angle pi * a1 = 0
    s2, out = jit_step(s, action)
    assert not bool(out.terminated)
    terms = np.stack([np.asarray(out.info[f"reward/{t}"]) for t in rewards.TERMS])

    moved = pos + [[0.25, 0.0], [0.0, 0.0], [0.0, 0.0]]
    np.testing.assert_allclose(env.positions(s2), moved, atol=1e-6)
    unit = env.default_params.unit  # r_nav and r_flock are in pixels: unit = 20 per unit (Table I)
    np.testing.assert_allclose(terms[0], unit * np.array([0.25, 0.0, 0.0]), atol=1e-4)  # r_nav: 16 -> 15.75, x 20
    fd0 = np.linalg.norm(pos - pos.mean(0), axis=-1)
    fd1 = np.linalg.norm(moved - moved.mean(0), axis=-1)
    np.testing.assert_allclose(terms[1], unit * (np.maximum(fd0 - 1.5, 0) - np.maximum(fd1 - 1.5, 0)), atol=1e-4)
    np.testing.assert_allclose(terms[2], [-0.027, 0.0, 0.0], atol=1e-5)
    np.testing.assert_allclose(terms[3], [0.0, -0.027, -0.027], atol=1e-5)
    np.testing.assert_array_equal(terms[4], [-1.0, -1.0, -1.0])
    np.testing.assert_allclose(terms[5], [-0.5, 0.0, 0.0], atol=1e-6)
    assert np.all(np.abs(terms).max(axis=1) > 0.01), "every term must count somewhere for the sum to be checked"

    c = np.array([0.25, 0.5, 80.0, 40.0, 1.0, 1.0])  # Table I: rho = c / L, L = 36
    np.testing.assert_allclose(out.reward, c / 36.0 @ terms, rtol=1e-5, atol=1e-7)
    np.testing.assert_allclose(s2.ep_return, out.reward, rtol=1e-6)
