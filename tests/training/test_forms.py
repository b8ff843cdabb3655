"""A run's form (input scaling, action head, exploration noise, evaluation noise, warm-up): each switch changes what it
says and nothing else, traced forms compute what static ones do, and a sweep's runs are labelled and recorded."""

import dataclasses
import json
from functools import partial

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjflock.env import action_from_force, force_vector
from training.core import buffer as rb
from training.core.config import (
    PRESETS,
    RunConfig,
    config_from_json,
    parse_sweep_entry,
    program_runs,
    stacked_forms,
    sweep_configs,
)
from training.core.interact import evaluate, noise_std, online_chunk, perturbation
from training.core.learner import FORM_FIELDS, Form, Learner, LearnerConfig
from training.core.networks import cartesian_head, polar_head
from training.variants import VARIANTS

SMALL = LearnerConfig(hidden=(8,), buffer_size=64, batch_size=16, learning_starts=16)


def _traced(form: Form) -> Form:
    """The same form as traced arrays, as a program with a sweep carries it."""
    return jax.tree.map(jnp.asarray, form)


def test_input_scaling_none_feeds_raw_observations_to_actors_and_critics(env):
    fixed = Learner(env, SMALL)
    raw = Learner(env, dataclasses.replace(SMALL, input_scaling="none"))
    obs = jax.random.normal(jax.random.PRNGKey(0), (4, env.num_agents, env.obs_size)) * 10
    np.testing.assert_array_equal(raw.scale(obs, raw.form), obs)
    np.testing.assert_allclose(fixed.scale(obs, fixed.form), obs * fixed.obs_scale, rtol=1e-6)
    assert not np.allclose(fixed.obs_scale, 1.0)  # the scaling is not the identity, so the two differ
    # The critic: raw sees the observation as it is; fixed rescales the other agents' positions once more.
    critic = fixed.critic.init(jax.random.PRNGKey(1), obs[0], jnp.zeros((env.num_agents, 2)))
    u = jnp.zeros((4, env.num_agents, 2))
    np.testing.assert_array_equal(raw._q(critic, obs, u, raw.form), raw.critic.apply(critic, obs, u))
    np.testing.assert_allclose(fixed._q(critic, obs, u, fixed.form), fixed.critic.apply(critic, obs * fixed.critic_ratio, u))
    # Nothing else of the form changes.
    assert dataclasses.replace(raw.form, scaled=1.0) == fixed.form


def test_the_action_head_decides_outputs_actions_and_what_the_critic_takes(env):
    cart = Learner(env, SMALL)
    polar = Learner(env, dataclasses.replace(SMALL, action_head="polar"))
    y = 3 * jax.random.normal(jax.random.PRNGKey(0), (64, env.num_agents, 2))
    np.testing.assert_array_equal(polar._head(y, polar.form), polar_head(y))
    np.testing.assert_array_equal(cart._head(y, cart.form), cartesian_head(y))
    u = jnp.array([[0.3, -0.4], [1.5, 0.2], [-2.0, -2.0]])
    np.testing.assert_array_equal(polar.action_of(u, polar.form), jnp.clip(u, -1, 1))  # the action, clipped
    np.testing.assert_array_equal(cart.action_of(u, cart.form), action_from_force(u))  # the action of a force
    a = jnp.array([[0.0, 0.5], [-1.0, 1.0]])
    np.testing.assert_array_equal(polar.output_of(a, polar.form), a)  # the critic and BC see actions
    np.testing.assert_array_equal(cart.output_of(a, cart.form), force_vector(a))  # or the forces they mean
    assert dataclasses.replace(polar.form, polar=0.0) == cart.form


def test_the_signed_polar_head_puts_no_force_at_the_tanh_centre(env):
    """'polar_signed': the same tanh head as 'polar', read as a signed magnitude along the angle."""
    signed = Learner(env, dataclasses.replace(SMALL, action_head="polar_signed"))
    y = 3 * jax.random.normal(jax.random.PRNGKey(0), (64, env.num_agents, 2))
    np.testing.assert_array_equal(signed._head(y, signed.form), polar_head(y))
    # By hand: (m, angle / pi) -> m (cos, sin)(pi angle / pi), clipped to [-1, 1]^2 first.
    u = jnp.array([[0.0, 0.7], [0.5, 0.0], [-0.5, 0.0], [0.8, 0.5], [1.5, -0.5], [-1.0, 1.0]])
    force = np.array([[0.0, 0.0], [0.5, 0.0], [-0.5, 0.0], [0.0, 0.8], [0.0, -1.0], [1.0, 0.0]])
    np.testing.assert_allclose(force_vector(signed.action_of(u, signed.form)), force, atol=1e-6)
    # An env action's output has m >= 0 and means the same force again.
    a = jax.random.uniform(jax.random.PRNGKey(1), (32, 2), minval=-1.0, maxval=1.0)
    back = signed.output_of(a, signed.form)
    assert np.all(np.asarray(back[:, 0]) >= 0)
    np.testing.assert_allclose(force_vector(signed.action_of(back, signed.form)), force_vector(a), atol=1e-5)
    # The gradient of |F| in the network's magnitude number is largest at no force (the 'polar' reading's least).
    def force_size(head, y0):
        u = head._head(jnp.stack([y0, jnp.zeros_like(y0)]), head.form)
        return jnp.linalg.norm(force_vector(head.action_of(u, head.form)) + 1e-9)
    polar = Learner(env, dataclasses.replace(SMALL, action_head="polar"))
    zero_signed, zero_polar = 0.0, -20.0  # where each head puts (about) no force
    assert force_size(signed, jnp.float32(zero_signed)) < 1e-6 and force_size(polar, jnp.float32(zero_polar)) < 1e-6
    assert abs(float(jax.grad(partial(force_size, signed))(jnp.float32(0.01)))) > 0.99
    assert abs(float(jax.grad(partial(force_size, polar))(jnp.float32(-3.0)))) < 0.01


def test_critics_on_forces_see_the_force_each_head_means(env):
    """``critic_action='force'``: Q_i takes the forces the outputs mean; 'output' takes the outputs themselves."""
    obs = jax.random.normal(jax.random.PRNGKey(0), (4, env.num_agents, env.obs_size))
    u = jax.random.uniform(jax.random.PRNGKey(1), (4, env.num_agents, 2), minval=-1.0, maxval=1.0)
    base = Learner(env, SMALL)
    critic = base.critic.init(jax.random.PRNGKey(2), obs[0], u[0])
    for head, force in (("polar", force_vector(u)), ("polar_signed", None), ("cartesian", u)):
        on_output = Learner(env, dataclasses.replace(SMALL, action_head=head))
        on_force = Learner(env, dataclasses.replace(SMALL, action_head=head, critic_action="force"))
        if force is None:  # the signed head: m along the angle, by hand
            ang = jnp.pi * u[..., 1]
            force = u[..., :1] * jnp.stack([jnp.cos(ang), jnp.sin(ang)], -1)
        scaled = obs * base.critic_ratio
        np.testing.assert_allclose(on_force._q(critic, obs, u, on_force.form), base.critic.apply(critic, scaled, force),
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_array_equal(on_output._q(critic, obs, u, on_output.form), base.critic.apply(critic, scaled, u))
        assert dataclasses.replace(on_force.form, critic_force=0.0) == on_output.form


def test_ou_noise_follows_its_recursion_and_gaussian_noise_has_no_state(env):
    ou = Learner(env, dataclasses.replace(SMALL, noise="ou", ou_theta=0.25, ou_sigma=0.5))
    gauss = Learner(env, SMALL)
    eps = [jax.random.normal(jax.random.PRNGKey(i), (2, env.num_agents, 2)) for i in range(3)]
    x = jnp.zeros((2, env.num_agents, 2))
    for e in eps:  # x <- x - theta x + sigma eps, by hand
        want = 0.75 * x + 0.5 * e
        noise, x = perturbation(ou.form, e, x, std=99.0)
        np.testing.assert_allclose(noise, want, rtol=1e-6)
        np.testing.assert_allclose(x, want, rtol=1e-6)
    state = jnp.ones((2, env.num_agents, 2))
    noise, after = perturbation(gauss.form, eps[0], state, std=0.2)
    np.testing.assert_allclose(noise, 0.2 * eps[0], rtol=1e-6)
    assert after is state  # no process to carry: the state is left as it was
    # Traced, a Gaussian form still carries a state of one shape, and its noise is the same.
    traced_noise, _ = perturbation(_traced(gauss.form), eps[0], state, std=0.2)
    np.testing.assert_allclose(traced_noise, noise, rtol=1e-6)
    assert noise_std(Form.of(dataclasses.replace(SMALL, noise_end=0.3)), 500, 1000) == pytest.approx(0.3)


@pytest.mark.slow  # an online chunk of its own: 51 s on a 2-core CPU, for CI's 15 minutes
def test_ou_state_restarts_at_every_episode_start(env):
    """In the online loop an env's noise process is zero again after its episode ends, and moves while it runs."""
    cfg = dataclasses.replace(SMALL, noise="ou", num_envs=4, learning_starts=10**6)  # no updates: only acting
    learner = Learner(env, cfg, params=env.default_params.replace(max_steps=3))  # episodes of at most 3 steps
    ts = jax.jit(learner.init)(jax.random.PRNGKey(0), VARIANTS["maddpg"])
    chunk = jax.jit(partial(online_chunk, learner), static_argnums=2)
    seen_running = False
    for _ in range(4):
        before = int(ts.episodes)
        ts, _ = chunk(ts, None, 1, 10**9)
        x = np.asarray(ts.explore)
        ended = np.asarray(ts.env_state.t) == 0  # the envs whose episode ended in this iteration restarted
        assert int(ts.episodes) - before == int(ended.sum())
        assert np.all(x[ended] == 0.0)
        seen_running |= bool(np.any(x[~ended] != 0.0))
    assert seen_running


def test_traced_forms_compute_what_static_ones_do(env):
    """One online chunk of a run whose form is traced (as in a sweep) against the same form as Python numbers: the
    paper's form with the signed head and critics on forces, where every switch differs from the default (each
    traced switch selects between both sides, so a wrong side shows here; one config keeps CI's compile time down)."""
    for cfg in (dataclasses.replace(SMALL, input_scaling="none", action_head="polar_signed", critic_action="force",
                                    noise="ou"),):
        static, traced = Learner(env, cfg), Learner(env, cfg, traced_form=True)
        ts = jax.jit(traced.init)(jax.random.PRNGKey(0), VARIANTS["maddpg"], _traced(traced.form))
        rows = jax.tree.map(lambda x: jax.random.uniform(jax.random.PRNGKey(2), (16,) + x.shape).astype(x.dtype),
                            traced.example)
        ts = ts.replace(buffer=rb.add(ts.buffer, rows))
        a, _ = jax.jit(partial(online_chunk, static), static_argnums=2)(ts, None, 3, 10**9)
        b, _ = jax.jit(partial(online_chunk, traced), static_argnums=2)(ts, None, 3, 10**9)
        assert int(a.nets.updates) == int(b.nets.updates) == 3
        for x, y in zip(jax.tree.leaves(a.nets), jax.tree.leaves(b.nets), strict=True):
            np.testing.assert_allclose(x, y, rtol=2e-5, atol=2e-6)


@pytest.mark.slow  # two evaluation programs of their own: 71 s on a 2-core CPU; the presets evaluate noise-free
def test_evaluation_noise_plays_the_training_noise_only_when_asked(env):
    """One traced program plays both forms (as a sweep would), beside the noise-free form compiled as Python
    numbers: two compiles instead of three keep CI's time down."""
    quiet = Learner(env, SMALL)
    loud = Learner(env, dataclasses.replace(SMALL, eval_noise="exploring", noise_start=1.0, noise_end=1.0))
    ts = jax.jit(quiet.init)(jax.random.PRNGKey(0), VARIANTS["maddpg"])
    key = jax.random.PRNGKey(5)
    traced = Learner(env, SMALL, traced_form=True)
    play = jax.jit(lambda ts: evaluate(traced, ts, key, 8, 100))
    a = jax.jit(lambda ts: evaluate(quiet, ts, key, 8, 100))(ts)
    b, c = play(ts.replace(form=_traced(loud.form))), play(ts.replace(form=_traced(quiet.form)))
    assert float(a["force"]) != pytest.approx(float(b["force"]), rel=1e-3)  # noise moves the agents
    for m in a:  # noise-free is the actor's own rollout, traced or not
        assert float(c[m]) == pytest.approx(float(a[m]), rel=1e-5, abs=1e-6)


def test_sweep_entries_are_read_and_refused_with_one_sentence():
    assert parse_sweep_entry("input_scaling=none,noise_end=0.3,learning_starts=32") == {
        "input_scaling": "none", "noise_end": 0.3, "learning_starts": 32}
    for bad, why in [("lr=0.1", "field among"), ("noise_end=lots", "takes a number"), ("action_head=radial", "action_head"),
                     ("noise=ou,noise=gaussian", "twice"), ("input_scaling", "field=value")]:
        with pytest.raises(ValueError, match=why):
            sweep_configs(LearnerConfig(), (bad,))
    with pytest.raises(ValueError, match="twice"):
        sweep_configs(LearnerConfig(), ("noise=ou", "noise=ou"))
    assert set(FORM_FIELDS) <= {f.name for f in dataclasses.fields(LearnerConfig)}


def test_a_sweep_labels_its_runs_records_its_entries_and_comes_back_from_config_json():
    protocol, learner = PRESETS["smoke"]
    cfg = RunConfig(preset="smoke", variants=("maddpg", "pwd"), num_seeds=2, sweep=("input_scaling=none",),
                    protocol=protocol, learner=learner).validate()
    runs = program_runs(cfg)
    assert [(r.label, r.seed) for r in runs] == [
        ("maddpg", 0), ("maddpg", 1), ("maddpg[input_scaling=none]", 0), ("maddpg[input_scaling=none]", 1),
        ("pwd", 0), ("pwd", 1), ("pwd[input_scaling=none]", 0), ("pwd[input_scaling=none]", 1)]
    assert [r.learner.input_scaling for r in runs] == ["fixed", "fixed", "none", "none"] * 2
    forms = stacked_forms(runs)
    np.testing.assert_array_equal(forms.scaled, [1, 1, 0, 0, 1, 1, 0, 0])
    # config.json keeps the sweep (and the learner's choices), and a resumed run rebuilds the same runs.
    record = json.loads(json.dumps(dataclasses.asdict(cfg)))
    back = config_from_json(record)
    assert back == cfg and program_runs(back) == runs
    # An older config.json with the option that no longer exists is read past.
    assert config_from_json(record | {"gpu_sample_first": True}) == cfg
