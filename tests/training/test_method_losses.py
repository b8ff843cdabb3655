"""Each method's actor and critic losses, as its switches make them, against the paper's formulas computed by hand
from the networks' raw outputs on a tiny batch: a flipped sign or a swapped weight in the learner fails here.

For agent i, with q = Q_i(o, a), y = r_i + gamma (1 - terminated) Q'_i(o', pi'(o')), a_i = pi_i(o_i) and
q_pi = Q_i(o, a with a_i):

    TD      = mean (q - y)^2                          L2 = ||theta_Q||_2
    PG      = -mean q_pi                              BC = mean ||a_i - a_demo,i||^2
    beta    = alpha_actor * mean |q_pi|               (the paper's form; no gradient)

    pretraining  PwD-MARL           critic TD + alpha_critic L2, actor PG + beta BC
                 PwD no BC          critic TD + alpha_critic L2, actor PG
                 PwD no RL          critic TD + alpha_critic L2, actor beta BC
                 PwD no overfitting critic TD,                   actor PG + beta BC
                 SVL-MARL           critic 0,                     actor beta BC
    online       every method but MARLwD: critic TD, actor PG (MARLwD: test_learner's Q-filter test)
"""

import dataclasses
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjflock.env import force_vector
from training.core import buffer as rb
from training.core.interact import online_chunk
from training.core.learner import Learner, LearnerConfig
from training.variants import VARIANTS

CFG = LearnerConfig(hidden=(8, 8), buffer_size=64, batch_size=8, alpha_critic=0.1, alpha_actor=2.5)

# (variant, phase) -> the loss each network should have: critic (td weight, l2 weight), actor (pg weight, bc weight)
EXPECTED = {
    ("pwd", "pretrain"): ((1, 1), (1, 1)),
    ("pwd_no_bc", "pretrain"): ((1, 1), (1, 0)),
    ("pwd_no_rl", "pretrain"): ((1, 1), (0, 1)),
    ("pwd_no_overfitting", "pretrain"): ((1, 0), (1, 1)),
    ("svl", "pretrain"): ((0, 0), (0, 1)),
    ("pwd", "online"): ((1, 0), (1, 0)),
    ("maddpg", "online"): ((1, 0), (1, 0)),
    ("svl", "online"): ((1, 0), (1, 0)),
    ("pwd_online_bc", "pretrain"): ((1, 1), (1, 1)),
}


@pytest.fixture(scope="module")
def setup(env):
    """A learner, random networks of 3 agents and a batch of 8 random transitions (agent 0's view)."""
    learner = Learner(env, CFG)
    ts = jax.jit(learner.init)(jax.random.PRNGKey(0), VARIANTS["pwd"])
    made = jax.tree.map(lambda x: jax.random.uniform(jax.random.PRNGKey(1), (8,) + x.shape, minval=-1.0).astype(x.dtype),
                        learner.example)
    made = made.replace(obs=made.obs * 5, next_obs=made.next_obs * 5,
                        terminated=jnp.arange(8) % 3 == 0, truncated=jnp.zeros(8, bool))
    filled = rb.add(ts.buffer, made)
    bits, _ = learner.minibatch_bits(jax.random.PRNGKey(2), False)
    raw = rb.gather(filled, rb.indices(bits, filled.size))  # every agent's minibatch as stored: (n, M, ...)
    batch, _ = learner.gather(filled, None, bits, None, learner.form)
    losses_fn = jax.jit(learner._agent_losses, static_argnums=0)
    return learner, ts.nets, batch, raw, losses_fn


def _by_hand(learner, nets, raw_batch):
    """TD, L2, PG, BC and beta of agent 0 from the networks' own apply functions and jnp alone."""
    first = lambda t: jax.tree.map(lambda x: x[0], t)  # noqa: E731
    actor_apply, critic_apply = learner.actor.apply, learner.critic.apply
    b = raw_batch
    obs = b.obs * learner.obs_scale                       # the actors' view (fixed scaling)
    nxt = b.next_obs * learner.obs_scale
    force = force_vector(b.action)                        # the Cartesian head: the critic sees forces

    def head(y):                                          # y / max(1, |y|)
        return y / jnp.maximum(1.0, jnp.linalg.norm(y, axis=-1, keepdims=True))

    def q(params, o, a):                                  # the critic's view: the other agents rescaled once more
        return critic_apply(params, o * learner.critic_ratio, a)

    agent = [jax.tree.map(lambda x, j=j: x[j], nets.target_actor) for j in range(learner.n)]
    next_a = jnp.stack([head(actor_apply(agent[j], nxt[:, j])) for j in range(learner.n)], axis=1)
    y = b.reward[:, 0] + CFG.gamma * (1.0 - b.terminated.astype(jnp.float32)) * q(first(nets.target_critic), nxt, next_a)
    td = jnp.mean((q(first(nets.critic), obs, force) - y) ** 2)
    l2 = jnp.sqrt(sum(jnp.sum(p ** 2) for p in jax.tree.leaves(first(nets.critic))))
    a0 = head(actor_apply(first(nets.actor), obs[:, 0]))
    q_pi = q(first(nets.critic), obs, force.at[:, 0].set(a0))
    pg = -jnp.mean(q_pi)
    bc = jnp.mean(jnp.sum((a0 - force[:, 0]) ** 2, axis=-1))
    beta = CFG.alpha_actor * jnp.mean(jnp.abs(q_pi))
    return float(td), float(l2), float(pg), float(bc), float(beta)


@pytest.mark.parametrize("variant, phase", list(EXPECTED))
def test_each_method_has_the_papers_losses(setup, variant, phase):
    learner, nets, batch, raw, losses_fn = setup
    first = lambda t: jax.tree.map(lambda x: x[0], t)  # noqa: E731
    w = Learner.weights(VARIANTS[variant], phase)
    _, _, met = losses_fn(0, first(nets.actor), first(nets.critic), first(batch), None, nets.target_actor,
                          first(nets.target_critic), w, learner.form)
    loss_critic, loss_td, loss_actor, loss_pg, loss_bc = (float(x) for x in met[:5])
    td, l2, pg, bc, beta = _by_hand(learner, nets, first(raw))
    (w_td, w_l2), (w_pg, w_bc) = EXPECTED[(variant, phase)]
    assert loss_td == pytest.approx(td, rel=1e-4)
    assert loss_pg == pytest.approx(pg, rel=1e-4, abs=1e-6)
    assert loss_bc == pytest.approx(bc, rel=1e-4)
    assert loss_critic == pytest.approx(w_td * td + w_l2 * CFG.alpha_critic * l2, rel=1e-4, abs=1e-7)
    assert loss_actor == pytest.approx(w_pg * pg + w_bc * beta * bc, rel=1e-4, abs=1e-7)
    assert abs(pg) > 1e-3 and bc > 1e-3 and l2 > 1e-3  # every term is there to be told apart


@pytest.mark.slow  # a chunk of several updates compiled on its own: 62 s on a 2-core CPU, for CI's 15 minutes
def test_more_updates_per_iteration_are_that_many_updates_in_a_row(env):
    """``updates_per_iteration`` 3: one online iteration makes three updates, each on its own minibatch, the same as
    three calls of the update on the iteration's minibatches in turn."""
    cfg = dataclasses.replace(CFG, updates_per_iteration=3, learning_starts=8)
    learner = Learner(env, cfg)
    ts = jax.jit(learner.init)(jax.random.PRNGKey(0), VARIANTS["maddpg"])
    rows = jax.tree.map(lambda x: jax.random.uniform(jax.random.PRNGKey(3), (16,) + x.shape).astype(x.dtype),
                        learner.example)
    ts = ts.replace(buffer=rb.add(ts.buffer, rows))
    after, _ = jax.jit(partial(online_chunk, learner), static_argnums=2)(ts, None, 1, 10**9)
    assert int(after.nets.updates) == 3
    # The same updates by hand: the chunk's key schedule, its minibatches gathered from the buffer with the new
    # transition appended (the paper's store-first order), then three updates in turn.
    _, k_chunk = jax.random.split(ts.key)
    k_it = jax.random.split(k_chunk, 1)[0]
    _, _, k_upd = jax.random.split(k_it, 3)
    bits, _ = learner.minibatch_bits(k_upd, False, lead=(3,))
    tr = after.buffer  # the transition the iteration stored is row 16
    new = jax.tree.map(lambda x: x[16:17], rb.gather(tr, jnp.arange(17)))
    w = Learner.weights(VARIANTS["maddpg"], "online")
    nets = ts.nets
    for k in range(3):
        batch, _ = learner.gather(ts.buffer, None, bits[k], None, learner.form, new)
        nets, _ = jax.jit(learner.update)(nets, batch, None, w, learner.form)
    for x, y in zip(jax.tree.leaves(nets), jax.tree.leaves(after.nets), strict=True):
        np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-6)
