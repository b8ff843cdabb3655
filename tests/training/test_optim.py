"""optim.step: optax.adam's numbers where kept, nothing changed where dropped, and no copies for the choice."""


import jax
import jax.numpy as jnp
import numpy as np
import optax
import pytest

from benchmarks.hlo import copies_with_dim
from training.core import buffer as rb
from training.core import optim
from training.core.learner import Learner, LearnerConfig
from training.variants import VARIANTS

LR = 3e-3


def _tree(key):
    ka, kb = jax.random.split(key)
    return {"w": jax.random.normal(ka, (3, 5, 4)), "b": jax.random.normal(kb, (3, 4))}


def _equal(a, b):
    return all(np.array_equal(x, y) for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b), strict=True))


def test_kept_steps_equal_optax_adam_bit_for_bit():
    """Ten steps of stacked agents' parameters (as the learner vmaps them), each compared leaf by leaf."""
    opt = optim.init(LR)
    params = _tree(jax.random.PRNGKey(0))
    state = jax.vmap(opt.init)(params)
    ours = jax.jit(jax.vmap(lambda g, s, p: optim.step(g, s, p, jnp.bool_(True), LR)))
    ref_opt = optax.adam(LR)

    @jax.jit
    def theirs(g, s, p):
        u, s = jax.vmap(ref_opt.update)(g, s, p)
        return optax.apply_updates(p, u), s

    p1, s1, p2, s2 = params, state, params, state
    for i in range(10):
        scale = 10.0 ** (i % 3 - 1)
        g = jax.tree.map(lambda x, s=scale: s * x, _tree(jax.random.PRNGKey(i + 1)))
        p1, s1 = ours(g, s1, p1)
        p2, s2 = theirs(g, s2, p2)
        assert _equal(p1, p2) and _equal(s1, s2), f"step {i}"
    assert not _equal(p1, params)  # the comparison compared moving parameters
    assert int(s1[0].count[0]) == 10


def test_dropped_step_changes_nothing_even_before_the_first_step():
    """count 0 makes the dropped branch's bias correction divide by zero: none of it may leak out."""
    opt = optim.init(LR)
    params = _tree(jax.random.PRNGKey(0))
    state = jax.vmap(opt.init)(params)
    g = _tree(jax.random.PRNGKey(1))
    p, s = jax.jit(jax.vmap(lambda g, s, p: optim.step(g, s, p, jnp.bool_(False), LR)))(g, state, params)
    assert _equal(p, params) and _equal(s, state)
    kept, _ = jax.jit(jax.vmap(lambda g, s, p: optim.step(g, s, p, jnp.bool_(True), LR)))(g, state, params)
    assert not _equal(kept, params)


def test_soft_update_kept_and_dropped():
    t, s = {"a": jnp.array([1.0, 2.0])}, {"a": jnp.array([3.0, 6.0])}
    np.testing.assert_allclose(optim.soft_update(t, s, jnp.bool_(True), 0.25)["a"], [1.5, 3.0])
    assert _equal(optim.soft_update(t, s, jnp.bool_(False), 0.25), t)


@pytest.mark.slow  # a compiled program's copies (a speed check, ~20 s): behind the marker for CI's 15 minutes
def test_update_kept_or_dropped_by_a_traced_flag_adds_no_copies(env):
    """The scanned update with a traced keep flag compiles with no more parameter-sized copies than without.

    Selecting between the old and the new networks after an optax.adam step added two copies per
    parameter (optim's docstring); hidden layers of 13 units give the parameters shapes nothing else has.
    """
    cfg = LearnerConfig(hidden=(13, 13), buffer_size=500)
    learner = Learner(env, cfg)
    ts = learner.init(jax.random.PRNGKey(0), VARIANTS["pwd"])
    buffer = rb.from_arrays(jax.tree.map(lambda x: jnp.zeros((500,) + x.shape, x.dtype), learner.example))
    w = learner.weights(ts.switches, "online")

    def hlo(traced):
        def run(nets, keep):
            def body(nets, i):
                bits = learner.minibatch_bits(jax.random.fold_in(jax.random.PRNGKey(1), i), False)
                batch = learner.gather(buffer, None, *bits, learner.form)
                return learner.update(nets, *batch, w, learner.form, keep if traced else True)[0], None
            return jax.lax.scan(body, nets, jnp.arange(4))[0]
        return jax.jit(run).lower(ts.nets, jnp.bool_(True)).compile().as_text()

    plain, flagged = len(copies_with_dim(hlo(False), 13)), len(copies_with_dim(hlo(True), 13))
    assert flagged <= plain, (plain, flagged)
