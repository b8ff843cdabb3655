"""The compiled online loop writes the replay buffer in place (no copy of it per iteration), and where its
minibatches come from."""


from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from benchmarks.hlo import NOT_KERNELS, computations, copies_with_dim, has_dim, instruction, main_loop_body
from training.core import buffer as rb
from training.core import losses
from training.core.interact import noise_std, online_chunk
from training.core.learner import Form, Learner, LearnerConfig, ProbeConfig
from training.variants import VARIANTS, stacked

CAPACITY = 3_001  # a size no other array of the program has
ITERATIONS = 23  # a chunk length no other dimension of the program has


@pytest.mark.parametrize("num_envs, updates, sample_first", [  # the options' variants behind the marker (CI's 15 min)
    (1, 1, False), pytest.param(4, 2, False, marks=pytest.mark.slow), pytest.param(1, 1, True, marks=pytest.mark.slow)])
def test_online_chunk_writes_the_buffer_in_place(env, num_envs, updates, sample_first):
    """Counts copies of buffer-sized arrays in the compiled chunk (once 5 per iteration, see buffer.written_after)."""
    cfg = LearnerConfig(hidden=(8,), buffer_size=CAPACITY, num_envs=num_envs, updates_per_iteration=updates,
                        learning_starts=8, sample_first=sample_first)
    learner = Learner(env, cfg)
    names = ["pwd", "marlwd"]  # MARLwD: the demonstration minibatch enters every update
    switches = stacked(names)
    ts = jax.eval_shape(jax.vmap(learner.init), jax.vmap(jax.random.PRNGKey)(jnp.arange(2)), switches)
    demos = rb.from_arrays(jax.tree.map(lambda x: jnp.zeros((50,) + x.shape, x.dtype), learner.example))
    chunk = jax.jit(jax.vmap(partial(online_chunk, learner), in_axes=(0, None, None, None)), static_argnums=2,
                    donate_argnums=0)
    hlo = chunk.lower(ts, demos, ITERATIONS, 10**9).compile().as_text()
    copies = copies_with_dim(hlo, CAPACITY)
    assert not copies, copies[:3]
    comps = computations(hlo)
    # One write of the buffer per iteration: its rows are one array (buffer.pack), not one per field (6 before 0617d40).
    capacity = has_dim(CAPACITY)
    writes = [i[0] for line in comps[main_loop_body(comps, CAPACITY)]
              if (i := instruction(line)) and i[2] not in NOT_KERNELS and capacity.search(i[1])]
    assert len(writes) == 1, writes
    # Nothing in the loop body is shaped by the chunk's length: no statistic is stacked per iteration (at
    # 771687c, 11 such writes per iteration; partial(online_chunk, learner) carries sums instead).
    sized = has_dim(ITERATIONS)
    stacked_out = [line for line in comps[main_loop_body(comps, CAPACITY)]
                   if (i := instruction(line)) and i[2] not in NOT_KERNELS and sized.search(i[1])]
    assert not stacked_out, stacked_out[:3]


def _same(a, b):
    """Whether two trees hold the same arrays, bit for bit."""
    return all(jnp.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


# The paper's order; the tuned preset's behind the marker (CI's 15 minutes).
@pytest.mark.parametrize("sample_first", [False, pytest.param(True, marks=pytest.mark.slow)])
def test_sample_first_leaves_the_new_transition_out_of_its_own_update(env, sample_first):
    """Two runs alike but for their env states make different transitions in one iteration.

    With ``sample_first`` the iteration's update draws from the 16 rows already stored, so the networks
    come out equal; storing first (the paper's order), the 48 draws of 3 agents from 17 rows include
    the new transition and the networks differ.
    """
    cfg = LearnerConfig(hidden=(8,), buffer_size=64, batch_size=16, learning_starts=16, sample_first=sample_first)
    learner = Learner(env, cfg)
    ts = jax.jit(learner.init)(jax.random.PRNGKey(0), VARIANTS["maddpg"])  # compiled: eager, it takes seconds
    k = jax.random.PRNGKey(1)
    rows = jax.tree.map(lambda x: jax.random.uniform(k, (16,) + x.shape).astype(x.dtype), learner.example)
    ts = ts.replace(buffer=rb.add(ts.buffer, rows))
    other = ts.replace(env_state=env.reset_batch(jax.random.PRNGKey(7), cfg.num_envs))
    chunk = jax.jit(partial(online_chunk, learner), static_argnums=2)
    a, _ = chunk(ts, None, 1, 10**9)
    b, _ = chunk(other, None, 1, 10**9)
    assert int(a.nets.updates) == int(b.nets.updates) == 1
    assert not jnp.array_equal(a.buffer.data.obs[16], b.buffer.data.obs[16])  # the transitions differ
    assert _same(a.nets, b.nets) == sample_first


@pytest.mark.slow  # for CI's 15 minutes: an online chunk compiled for this test alone
def test_online_chunk_statistics_add_up(env):
    """The chunk's carried sums agree with the state: episodes ended, successes among them, losses where it learned."""
    cfg = LearnerConfig(hidden=(8,), buffer_size=500, num_envs=8, learning_starts=100)
    learner = Learner(env, cfg)
    ts = jax.jit(learner.init)(jax.random.PRNGKey(3), VARIANTS["maddpg"])
    chunk = jax.jit(partial(online_chunk, learner), static_argnums=2)
    after, met = chunk(ts, None, 40, 10**9)
    ended = int(after.episodes - ts.episodes)
    assert ended > 0  # random forces end some of 8 envs' episodes in 40 steps (collisions)
    assert float(met["episodes_done"]) == ended
    assert 0 <= float(met["success"]) <= ended
    # The 320 transitions the chunk stored (the buffer started empty and does not wrap) account for every
    # step: those of the ended episodes, plus the ones the unfinished episodes have taken so far.
    stored = jax.device_get(after.buffer.data)
    assert int(after.buffer.size) == 40 * 8 and not np.any(np.asarray(ts.env_state.t))
    assert int((stored.terminated | stored.truncated)[:320].sum()) == ended
    assert float(met["length"]) == 40 * 8 - int(after.env_state.t.sum())
    # Returns: each episode's is its agents' mean summed reward, so the ended episodes' returns are every
    # stored reward's agent mean, less what the unfinished episodes have gathered so far.
    unfinished = float(np.asarray(after.env_state.ep_return).mean(-1).sum())
    np.testing.assert_allclose(float(met["return"]), stored.reward[:320].mean(-1).sum() - unfinished, rtol=1e-4, atol=1e-3)
    # Learning starts at iteration 13 (8 envs, 100 transitions): the losses average those 28 updates.
    assert int(after.nets.updates) == 28
    assert all(bool(jnp.isfinite(met[k])) and float(met[k]) != 0.0 for k in ("loss/critic", "loss/td", "loss/actor"))
    assert float(met["loss/qfilter_kept"]) == 1.0  # no demonstrations: the filter keeps everything


def _agent0(tree):
    """Agent 0's slice of a tree stacked over agents."""
    return jax.tree.map(lambda x: x[0], tree)


def _sampled(env, cfg, variant, rows_key, sample_key, rows=16, demos=False):
    """A fresh run of ``variant`` whose buffer holds ``rows`` random transitions, and a minibatch drawn from it
    (and a demonstration one from the same buffer if ``demos``): (learner, nets, batch, demo batch or None)."""
    learner = Learner(env, cfg)
    ts = jax.jit(learner.init)(jax.random.PRNGKey(0), VARIANTS[variant])
    made = jax.tree.map(lambda x: jax.random.uniform(jax.random.PRNGKey(rows_key), (rows,) + x.shape).astype(x.dtype),
                        learner.example)
    filled = rb.add(ts.buffer, made)
    bits = learner.minibatch_bits(jax.random.PRNGKey(sample_key), demos)
    batch, bc = learner.gather(filled, filled if demos else None, *bits, learner.form)
    return learner, ts.nets, batch, bc


def test_the_l2_term_only_where_the_phase_has_one(env):
    """With pretraining's weights the critic's loss and gradient are the TD ones plus alpha_critic * ||theta||_2
    and its gradient alpha_critic * theta / ||theta||; the online weights (``l2`` None) add nothing."""
    cfg = LearnerConfig(hidden=(8,), buffer_size=64, batch_size=16, alpha_critic=0.3)
    learner, nets, batch, _ = _sampled(env, cfg, "pwd", 1, 2)
    first = _agent0

    @jax.jit
    def agent0(w):
        return learner._agent_losses(0, first(nets.actor), first(nets.critic), first(batch), None,
                                     nets.target_actor, first(nets.target_critic), w, learner.form)

    pre = Learner.weights(VARIANTS["pwd"], "pretrain")
    assert float(pre.l2) == 1.0 and Learner.weights(VARIANTS["pwd"], "online").l2 is None
    _, g_l2, m_l2 = agent0(pre)
    _, g, m = agent0(pre.replace(l2=None))
    theta = first(nets.critic)
    norm = float(losses.l2_norm(theta))
    assert float(m_l2[0] - m[0]) == pytest.approx(0.3 * norm, rel=1e-4)  # loss/critic
    assert float(m_l2[1]) == float(m[1])  # loss/td
    for a, b, p in zip(jax.tree.leaves(g_l2), jax.tree.leaves(g), jax.tree.leaves(theta), strict=True):
        np.testing.assert_allclose(a - b, 0.3 * p / norm, rtol=1e-4, atol=1e-6)


def test_the_update_bootstraps_at_truncation_and_not_at_termination(env):
    """Through the learner's own losses: a truncated sample's TD target keeps gamma * Q'(o', pi'(o')), a terminated
    one's drops it (losses.td_target is tested alone in test_losses; this checks how the update wires it)."""
    cfg = LearnerConfig(hidden=(8,), buffer_size=64, batch_size=16)
    learner, nets, batch, _ = _sampled(env, cfg, "maddpg", 4, 5)
    first, w = _agent0, Learner.weights(VARIANTS["maddpg"], "online")

    @jax.jit
    def td(terminated, truncated):
        b = first(batch).replace(terminated=jnp.full(16, terminated), truncated=jnp.full(16, truncated))
        return learner._agent_losses(0, first(nets.actor), first(nets.critic), b, None, nets.target_actor,
                                     first(nets.target_critic), w, learner.form)[2][1]  # loss/td

    # By hand: the TD loss of agent 0's critic against r + gamma * (1 - terminated) * Q'.
    b = first(batch)
    f = learner.form
    q = learner._q(first(nets.critic), b.obs, b.action, f)
    q_next = learner._q(first(nets.target_critic), b.next_obs, learner._output_scaled(nets.target_actor, b.next_obs, f), f)
    for terminated, keep in ((False, 1.0), (True, 0.0)):
        want = float(jnp.mean((q - (b.reward[:, 0] + cfg.gamma * keep * q_next)) ** 2))
        for truncated in (False, True):
            assert float(td(terminated, truncated)) == pytest.approx(want, rel=1e-5)
    assert float(td(False, True)) != pytest.approx(float(td(True, False)), rel=1e-3)  # the two cases differ here


def test_marlwd_filters_its_demonstrations_and_pools_them_into_the_td_loss(env):
    """MARLwD's online update on hand-computed numbers: the BC term clones only the demonstrations the critic prefers
    to the policy's action (the Q-filter), and the TD loss is the mean over online and demonstration samples."""
    cfg = LearnerConfig(hidden=(16, 16), buffer_size=64, batch_size=16, demo_batch=8)
    learner, nets, batch, bc = _sampled(env, cfg, "marlwd", 1, 2, rows=40, demos=True)
    first, w = _agent0, Learner.weights(VARIANTS["marlwd"], "online")
    assert (float(w.qfilter), float(w.demo), float(w.bc), w.l2) == (1.0, 1.0, 1.0, None)
    b, d, actor, critic = first(batch), first(bc), first(nets.actor), first(nets.critic)
    f = learner.form
    _, _, met = jax.jit(learner._agent_losses, static_argnums=0)(0, actor, critic, b, d, nets.target_actor,
                                                                 first(nets.target_critic), w, f)

    def y(s):
        q_next = learner._q(first(nets.target_critic), s.next_obs, learner._output_scaled(nets.target_actor, s.next_obs, f),
                            f)
        return s.reward[:, 0] + cfg.gamma * (1.0 - s.terminated) * q_next

    se = jnp.sum((learner._q(critic, b.obs, b.action, f) - y(b)) ** 2)
    se_demo = jnp.sum((learner._q(critic, d.obs, d.action, f) - y(d)) ** 2)
    assert float(met[0]) == pytest.approx(float((se + se_demo) / (16 + 8)), rel=1e-5)  # loss/critic: 24 samples pooled
    a_demo = learner._head(learner.actor.apply(actor, d.obs[:, 0]), f)
    prefers = learner._q(critic, d.obs, d.action, f) > learner._q(critic, d.obs, d.action.at[:, 0].set(a_demo), f)
    assert 0 < int(prefers.sum()) < 8  # the filter keeps some demonstrations and drops others
    assert float(met[5]) == pytest.approx(float(prefers.mean()))  # loss/qfilter_kept
    want_bc = jnp.mean(prefers * jnp.sum((a_demo - d.action[:, 0]) ** 2, axis=-1))
    assert float(met[4]) == pytest.approx(float(want_bc), rel=1e-5)  # loss/bc


def test_exploration_noise_decays_linearly_in_episodes():
    form = Form.of(LearnerConfig(noise_start=0.3, noise_end=0.05))
    std = [float(noise_std(form, e, 1000)) for e in (0, 250, 1000, 5000)]
    assert std == pytest.approx([0.3, 0.2375, 0.05, 0.05])


def test_with_action_is_a_slice_update_written_as_a_select(env):
    learner = Learner(env, LearnerConfig(hidden=(8,)))
    a = jax.random.normal(jax.random.PRNGKey(0), (32, env.num_agents, 2))
    a_i = jax.random.normal(jax.random.PRNGKey(1), (32, 2))
    for i in range(env.num_agents):
        np.testing.assert_array_equal(learner._with_action(a, i, a_i), a.at[:, i].set(a_i))
        g = jax.grad(lambda x, a, i=i: jnp.sum(jnp.sin(learner._with_action(a, i, x)) * a), (0, 1))(a_i, a)
        want = jax.grad(lambda x, a, i=i: jnp.sum(jnp.sin(a.at[:, i].set(x)) * a), (0, 1))(a_i, a)
        for got, exp in zip(g, want, strict=True):
            np.testing.assert_array_equal(got, exp)


@pytest.mark.slow  # for CI's 15 minutes: an online chunk compiled for this test alone
def test_critic_warmup_holds_the_actors_for_its_first_online_updates(env):
    """With ``critic_warmup`` 3 after 5 pretraining updates, the first three online updates train the critics
    only; the fourth moves the actors too (without a warm-up the first does: the other tests' chunks)."""
    cfg = LearnerConfig(hidden=(8,), buffer_size=64, batch_size=16, learning_starts=16)
    learner = Learner(env, cfg, probe=ProbeConfig(critic_warmup=3))
    ts = jax.jit(learner.init)(jax.random.PRNGKey(0), VARIANTS["pwd"])
    rows = jax.tree.map(lambda x: jax.random.uniform(jax.random.PRNGKey(2), (16,) + x.shape).astype(x.dtype),
                        learner.example)
    ts = ts.replace(buffer=rb.add(ts.buffer, rows), pretrain_steps=jnp.int32(5),
                    nets=ts.nets.replace(updates=jnp.int32(5)))  # as if pretraining had made 5 updates
    start = ts.nets
    chunk = jax.jit(partial(online_chunk, learner), static_argnums=2)
    for i in range(4):
        ts, _ = chunk(ts, None, 1, 10**9)
        assert int(ts.nets.updates) == 6 + i  # the critics learn at every iteration
        assert not _same(ts.nets.critic, start.critic) and not _same(ts.nets.target_critic, start.target_critic)
        held = i < 3
        assert _same(ts.nets.actor, start.actor) == held, i
        assert _same(ts.nets.target_actor, start.target_actor) == held, i
        assert _same(ts.nets.actor_opt, start.actor_opt) == held, i


@pytest.mark.slow  # CI's 15 minutes: tests/training/test_train.py checks the option end to end, through the runner
def test_start_online_zeroes_adam_only_when_asked(env):
    """``online_fresh_optimizer``: the online phase starts from ``optax.adam``'s initial state; off, from pretraining's."""
    cfg = LearnerConfig(hidden=(8,), buffer_size=64, batch_size=16)
    learner = Learner(env, cfg)
    ts = jax.jit(learner.init)(jax.random.PRNGKey(0), VARIANTS["pwd"])
    demos = rb.add(ts.buffer, jax.tree.map(lambda x: jax.random.uniform(jax.random.PRNGKey(1), (32,) + x.shape)
                                           .astype(x.dtype), learner.example))
    trained, _ = jax.jit(learner.pretrain_chunk, static_argnums=2)(ts, demos, 3)
    assert int(trained.nets.actor_opt[0].count[0]) == 3
    assert learner.start_online(trained) is trained
    fresh = Learner(env, cfg, probe=ProbeConfig(online_fresh_optimizer=True)).start_online(trained)
    assert _same(fresh.nets.actor, trained.nets.actor) and _same(fresh.nets.critic, trained.nets.critic)
    vinit = jax.vmap(learner.opt.init)
    nets = trained.nets
    for got, want in ((fresh.nets.actor_opt, vinit(nets.actor)), (fresh.nets.critic_opt, vinit(nets.critic))):
        assert jax.tree.structure(got) == jax.tree.structure(want)
        for x, y in zip(jax.tree.leaves(got), jax.tree.leaves(want), strict=True):
            assert x.dtype == y.dtype and x.shape == y.shape
            np.testing.assert_array_equal(x, y)
