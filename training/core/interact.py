"""Acting, stepping and storing, and evaluating: the loops that run a learner's actors in the environment.

``online_chunk`` is Algorithm 1's second loop (act with exploration noise, step every env, store, update);
``evaluate`` plays the current actors on fixed episodes through ``training.core.evaluate``'s rollout engine, the
same one the demonstrations and the recorded episodes use. Both are pure functions of a :class:`TrainState`,
vmapped over runs by ``training.core.xla.chunk_programs``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from training.core import buffer as rb
from training.core.evaluate import Explorer, rollout_metrics
from training.core.learner import LOSS_METRICS, Form, Learner, TrainState, is_static, loss_metrics, pick

CHUNK_STATS = ("episodes_done", "success", "return", "length")
"""Sums over an online chunk's ended episodes: how many ended, succeeded, their returns and lengths."""


def noise_std(form: Form, episodes, total_episodes):
    """The Gaussian noise's std after ``episodes`` of ``total_episodes``: linear from noise_start to noise_end."""
    frac = jnp.clip(episodes / jnp.maximum(total_episodes, 1), 0.0, 1.0)
    return form.noise_start + frac * form.noise_delta


def perturbation(form: Form, eps, ou_state, std):
    """This step's noise on the actors' outputs and the OU process's new state, from Gaussian draws ``eps``.

    ``ou_state`` is the process before the step (zero at an episode's start); its new state is returned
    whatever the form, so a run's state has one shape.
    """
    if is_static(form.ou) and not form.ou:  # the process is not needed, and its state stays as it is
        return std * eps, ou_state
    ou_next = (1.0 - form.ou_theta) * ou_state + form.ou_sigma * eps
    return pick(form.ou, lambda: ou_next, lambda: std * eps), ou_next


def online_chunk(learner: Learner, ts: TrainState, demos: rb.BufferState | None, iterations: int, total_episodes):
    """``iterations`` online iterations (Algorithm 1, second loop); a run stops at ``total_episodes``.

    ``demos`` is None when no run of the program learns from demonstrations online (static: it
    saves the demonstration minibatch's compute).

    Each iteration steps ``num_envs`` environments with exploration noise, stores the transitions
    and makes ``updates_per_iteration`` updates per agent.
    """
    w = learner.weights(ts.switches, "online", learner.cfg.demo_td)
    env, cfg, form = learner.env, learner.cfg, learner.form_of(ts)
    # The chunk's randomness that needs nothing from the loop is drawn up front, in one batched call:
    # the exploration noise, the minibatches' random bits (their rows follow from the buffer's size
    # in the loop), and the layouts and first states (rangefinder readings, observation) of the
    # episodes that may start at each iteration (the draw is most of a reset's cost). The
    # sequential loop, whose latency sets the GPU time of the paper's 20M iterations, then holds no
    # reset but a select: on this CPU an autoreset step at one env cost 100 us with the draw inside
    # and 24 us without; making the first state beforehand too took it from 21 to 16 us in one call
    # (benchmarks/iteration_latency_cpu.md).
    key, k_chunk = jax.random.split(ts.key)

    count = max(cfg.updates_per_iteration, 1)

    def draws(k):
        k_noise, k_env, k_upd = jax.random.split(k, 3)
        layouts = jax.vmap(env.draw, in_axes=(0, None))(jax.random.split(k_env, cfg.num_envs), learner.params)
        fresh = jax.vmap(env.reset_from, in_axes=(0, None))(layouts, learner.params)
        bits = learner.minibatch_bits(k_upd, demos is not None, lead=(count,))
        return jax.random.normal(k_noise, (cfg.num_envs, learner.n, 2)), fresh, bits

    xs = jax.vmap(draws)(jax.random.split(k_chunk, iterations))
    step = jax.vmap(env.step_autoreset_to, in_axes=(0, 0, 0, None))

    def iteration(carry, x):
        ts, total = carry
        noise, fresh, bits = x
        active = ts.episodes < total_episodes
        obs = ts.env_state.obs
        perturb, ou_state = perturbation(form, noise, ts.explore, noise_std(form, ts.episodes,
                                                                                      total_episodes))
        # The noise goes onto the actors' outputs, then back into the env's action range. The barrier keeps
        # XLA from fusing this forward pass into the actor's Adam step, a kernel that reads the same
        # weights: fused, the env step waited for the whole update even with ``sample_first`` (H100
        # target: longest chain 39 kernels with the fusion, 31 without; benchmarks/gpu_kernels.md). It
        # computes nothing and leaves the numbers as they were.
        u = learner.output(jax.lax.optimization_barrier(ts.nets.actor), obs, form)
        action = learner.action_of(u + perturb, form)
        env_state, out = step(fresh, ts.env_state, action, learner.params)
        tr = rb.Transition(obs, action, out.reward, out.info["final_obs"], out.terminated, out.truncated)
        done = out.terminated | out.truncated
        # The iteration's minibatches: drawn from the buffer with ``tr`` in it, gathered from the buffer
        # as it was (buffer.gather_appended), and ``tr`` written after the gather (buffer.written_after),
        # so that XLA writes it in place. Gathered from the written buffer, the write was fused into the
        # gather and the whole buffer copied every iteration (8.8 ms instead of 1.1 ms per CPU
        # iteration at 300,000 rows); without the order, XLA copies it to be safe.
        # ``benchmarks/train_throughput.py`` and tests/training/test_learner.py count such copies.
        # With ``sample_first`` the minibatches come from the buffer without ``tr``, which waits for them alike.
        batches = learner.gather(ts.buffer, demos, *bits, form, None if cfg.sample_first else tr)
        buffer = rb.add(ts.buffer, rb.written_after(tr, batches))
        # Only the networks are frozen once a run has its episodes: masking the buffer would copy it.
        sampled = ts.buffer if cfg.sample_first else buffer
        learn = active & (sampled.size >= jnp.maximum(form.learning_starts, cfg.batch_size))
        nets, met = learner.updates(ts.nets, batches, w, form, learn, ts.pretrain_steps)
        new = ts.replace(
            nets=nets, env_state=env_state, buffer=buffer,
            # A new episode, a new random process (a form without one leaves the state as it was).
            explore=ou_state if ou_state is ts.explore else jnp.where(done[:, None, None], 0.0, ou_state),
            iterations=ts.iterations + active.astype(jnp.int32),
            episodes=ts.episodes + jnp.where(active, done.sum(), 0).astype(jnp.int32),
            env_steps=ts.env_steps + jnp.where(active, cfg.num_envs, 0).astype(jnp.int32),
        )
        # The chunk's statistics are sums carried in one vector. As the scan's per-iteration outputs
        # they cost the GPU loop body a reduction and a write per metric and iteration: about 20 of
        # its 174 kernels (benchmarks/iteration_latency_gpu.md).
        ended = done & active
        stats = jnp.stack([ended.sum(), (ended & out.info["success"]).sum(),
                           jnp.where(ended, out.info["episode/return"], 0.0).sum(),
                           jnp.where(ended, out.info["episode/length"], 0).sum()]).astype(jnp.float32)
        return (new, total + jnp.concatenate([stats, learn[None], jnp.where(learn, met, 0.0)])), None

    size = len(CHUNK_STATS) + 1 + len(LOSS_METRICS)
    (ts, total), _ = jax.lax.scan(iteration, (ts, jnp.zeros(size)), xs)
    ts = ts.replace(key=key)
    stats, learned, met = jnp.split(total, [len(CHUNK_STATS), len(CHUNK_STATS) + 1])
    # Loss metrics: the mean over the iterations that made updates.
    return ts, dict(zip(CHUNK_STATS, stats, strict=True)) | loss_metrics(met / jnp.maximum(learned, 1))

def evaluate(learner: Learner, ts: TrainState, key: jax.Array, num_episodes: int, total_episodes=1):
    """Episodes of the current actors: success rate, return, flock distance, length, force.

    Noise-free, or with the training's noise as it is after ``ts.episodes`` of ``total_episodes``
    (``eval_noise`` 'exploring'); one random process per episode. The layouts come from ``key`` alone.
    """
    form, actor = learner.form_of(ts), ts.nets.actor
    if is_static(form.eval_noise) and not form.eval_noise:
        return rollout_metrics(learner.env, learner.policy_fn(actor, form), key, num_episodes, learner.params)
    std = noise_std(form, ts.episodes, total_episodes)

    def controller(k, obs, ou_state):
        eps = jax.random.normal(k, obs.shape[:-1] + (2,))
        perturb, ou_state = perturbation(form, eps, ou_state, std)
        u = learner.output(actor, obs, form)
        return learner.action_of(pick(form.eval_noise, lambda: u + perturb, lambda: u), form), ou_state

    k_noise = jax.random.fold_in(key, 1)  # the layouts' key is ``key`` itself, as for noise-free episodes
    explore = Explorer(k_noise, jnp.zeros((num_episodes, learner.n, 2)), controller)
    return rollout_metrics(learner.env, None, key, num_episodes, learner.params, explore=explore)
