"""The JaxMARL wrapper: JaxMARL's conventions (``jaxmarl_api.py``), the same numbers as the FlockEnv underneath, resets
where episodes end, tracing under vmap and jit, and, behind the slow marker, JaxMARL itself driving it."""

import subprocess
import sys
import venv
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjflock import Params
from mjflock.jaxmarl import JaxMARLFlockEnv
from mjflock.pettingzoo import ParallelFlockEnv
from tests.mjflock.jaxmarl_api import check_conventions

ROOT = Path(__file__).resolve().parents[2]


@pytest.fixture(scope="module")
def wrapped(env):
    return JaxMARLFlockEnv(env)  # the session's env: its compiled entry points are shared with test_env.py


def _still(wrapped):
    return {a: jnp.array([-1.0, 0.0]) for a in wrapped.agents}  # no force


def _at_target(env, state):
    """``state`` with the target moved onto the flock: the next step succeeds."""
    return state.replace(layout=state.layout.replace(target=env.positions(state).mean(axis=0)))


def test_follows_jaxmarls_conventions_with_the_envs_numbers(env, wrapped):
    key = jax.random.PRNGKey(3)
    obs, state, actions, (new_obs, new_state, rewards, dones, infos) = check_conventions(wrapped, key)
    k_reset, _, k_step = jax.random.split(key, 3)
    np.testing.assert_array_equal(np.stack([obs[a] for a in wrapped.agents]), env.reset(k_reset).obs)
    base_state, out = env.step_autoreset(k_step, state, jnp.stack([actions[a] for a in wrapped.agents]))
    np.testing.assert_array_equal([rewards[a] for a in wrapped.agents], out.reward)
    np.testing.assert_array_equal(np.stack([new_obs[a] for a in wrapped.agents]), out.obs)
    jax.tree.map(np.testing.assert_array_equal, new_state, base_state)
    assert all(bool(wrapped.observation_space(a).contains(new_obs[a])) for a in wrapped.agents)
    assert all(v.shape[0] == env.num_agents for v in infos.values()), "every info leaf has a leading agent axis"
    assert "final_obs" not in infos
    np.testing.assert_array_equal(infos["reward/nav"], out.info["reward/nav"])
    assert infos["success"].tolist() == [bool(out.info["success"])] * env.num_agents
    assert wrapped.agents == ["agent_0", "agent_1", "agent_2"] and wrapped.name == "mjflock_flocking"
    assert wrapped.observation_space("agent_1").shape == (env.obs_size,)


def test_an_ended_episode_begins_again_from_the_steps_key(env, wrapped):
    state = _at_target(env, env.reset(jax.random.PRNGKey(0)))
    key = jax.random.PRNGKey(5)
    obs, new, rewards, dones, infos = wrapped.step(key, state, _still(wrapped))
    assert bool(dones["__all__"]) and all(bool(dones[a]) for a in wrapped.agents)
    assert infos["terminated"].all() and not infos["truncated"].any() and infos["success"].all()
    assert int(new.t) == 0
    np.testing.assert_array_equal(np.stack([obs[a] for a in wrapped.agents]), env.reset(key).obs)
    # step_env: the same step without the reset; the state and the true last observation stay.
    last_obs, last, last_rewards, last_dones, _ = wrapped.step_env(key, state, _still(wrapped))
    assert int(last.t) == 1 and bool(last_dones["__all__"])
    assert [float(last_rewards[a]) for a in wrapped.agents] == [float(rewards[a]) for a in wrapped.agents]
    assert not np.allclose(last_obs["agent_0"], obs["agent_0"])
    # reset_state: the next episode's first state, given.
    given = env.reset(jax.random.PRNGKey(7))
    obs, new, *_ = wrapped.step(key, state, _still(wrapped), reset_state=given)
    jax.tree.map(np.testing.assert_array_equal, new, given)
    # A step that does not end the episode keeps going; the step limit ends it as a truncation, done as well.
    running = env.reset(jax.random.PRNGKey(0))
    obs, new, _, dones, infos = wrapped.step(key, running, _still(wrapped))
    assert not bool(dones["__all__"]) and int(new.t) == 1 and not infos["truncated"].any()
    limit = running.replace(t=jnp.int32(env.default_params.max_steps - 1))
    obs, new, _, dones, infos = wrapped.step(key, limit, _still(wrapped))
    assert bool(dones["__all__"]) and bool(dones["agent_1"]) and int(new.t) == 0
    assert infos["truncated"].all() and not infos["terminated"].any()


def test_traces_under_vmap_and_jit(wrapped):
    """A batch of envs: vmap over keys, states and dicts of actions; traced abstractly (compiling it is the slow test)."""
    keys = jax.random.split(jax.random.PRNGKey(0), 8)
    obs, states = jax.eval_shape(jax.jit(jax.vmap(wrapped.reset)), keys)
    assert obs["agent_2"].shape == (8, wrapped.env.obs_size) and states.qpos.shape[0] == 8
    actions = {a: jax.ShapeDtypeStruct((8, 2), jnp.float32) for a in wrapped.agents}
    obs, _, rewards, dones, infos = jax.eval_shape(jax.jit(jax.vmap(wrapped.step)), keys, states, actions)
    assert obs["agent_0"].shape == (8, wrapped.env.obs_size) and rewards["agent_1"].shape == (8,)
    assert dones["__all__"].shape == (8,) and infos["success"].shape == (8, 3) and infos["force"].shape == (8, 3)


def test_refuses_bad_input(env, wrapped):
    state = env.reset(jax.random.PRNGKey(0))
    key = jax.random.PRNGKey(1)
    with pytest.raises(ValueError, match=r"missing \['agent_2'\], unknown \['agent_7'\]"):
        wrapped.step(key, state, {"agent_0": jnp.zeros(2), "agent_1": jnp.zeros(2), "agent_7": jnp.zeros(2)})
    with pytest.raises(ValueError, match=r"the action of agent_1 must have shape \(2,\)"):
        wrapped.step(key, state, {"agent_0": jnp.zeros(2), "agent_1": jnp.zeros(3), "agent_2": jnp.zeros(2)})
    with pytest.raises(TypeError, match="a dict keyed by agent.*use FlockEnv.step"):
        wrapped.step(key, state, jnp.zeros((3, 2)))
    with pytest.raises(KeyError, match="no agent named 'agent_9'"):
        wrapped.observation_space("agent_9")
    with pytest.raises(ValueError, match="pass params only with an arena"):
        JaxMARLFlockEnv(env, Params(speed_max=0.4))


def test_flockenv_declares_its_spaces(env):
    space = env.observation_space()
    assert space.shape == (env.num_agents, env.obs_size)
    state = env.reset(jax.random.PRNGKey(2))
    assert bool(space.contains(state.obs))
    assert not bool(space.contains(state.obs.at[1, 2 * env.num_agents].set(env.arena.ray_range + 0.1)))
    assert not bool(space.contains(state.obs[0])), "a wrong shape is outside"
    np.testing.assert_array_equal(space.high[:, 2 * env.num_agents:-2], env.arena.ray_range)
    slow = env.observation_space(Params(speed_max=0.4))
    assert slow.high[0, -1] == pytest.approx(0.4, rel=1e-4) and slow.high[0, 0] == pytest.approx(36.8)
    action = env.action_space()
    assert action.shape == (env.num_agents, 2)
    draws = jax.vmap(action.sample)(jax.random.split(jax.random.PRNGKey(0), 64))
    assert draws.shape == (64, env.num_agents, 2) and float(draws.min()) >= -1 and float(draws.max()) <= 1
    assert float(draws.min()) < -0.9 and float(draws.max()) > 0.9, "samples fill the box"
    # The wrappers declare one agent's row of it.
    pz = ParallelFlockEnv("flocking", seed=0).observation_space("agent_0")
    np.testing.assert_array_equal(pz.low, space.low[0])
    np.testing.assert_array_equal(pz.high, space.high[0])


@pytest.mark.slow  # compiles the wrapper's step batched inside a scan: about 40 s on a 2-core CPU
def test_a_jitted_vmapped_rollout_matches_the_envs_one_by_one(env, wrapped):
    push = {a: jnp.array([1.0, 0.0]) for a in wrapped.agents}  # full force east: episodes end at the wall

    def rollout(key):
        k_reset, k_steps = jax.random.split(key)
        _, state = wrapped.reset(k_reset)

        def body(state, k):
            obs, state, rewards, dones, _ = wrapped.step(k, state, push)
            return state, (obs["agent_0"], rewards["agent_2"], dones["__all__"])

        return jax.lax.scan(body, state, jax.random.split(k_steps, 40))[1]

    keys = jax.random.split(jax.random.PRNGKey(4), 3)
    obs, rewards, dones = jax.jit(jax.vmap(rollout))(keys)
    assert dones.any(axis=1).all(), "each env ends an episode and begins the next"
    for e, key in enumerate(keys):
        k_reset, k_steps = jax.random.split(key)
        state = env.reset(k_reset)
        for t, k in enumerate(jax.random.split(k_steps, 40)):
            state, out = env.step_autoreset(k, state, jnp.tile(jnp.array([1.0, 0.0]), (3, 1)))
            np.testing.assert_allclose(obs[e, t], out.obs[0], atol=1e-5)
            np.testing.assert_allclose(rewards[e, t], out.reward[2], atol=1e-5)
            assert bool(dones[e, t]) == bool(out.terminated | out.truncated)


JAXMARL_SCRIPT = """
import inspect, jax, jax.numpy as jnp, jaxmarl
from jaxmarl.environments.multi_agent_env import MultiAgentEnv
from jaxmarl.environments import spaces as jaxmarl_spaces
from jaxmarl.wrappers.baselines import LogWrapper
from mjflock.jaxmarl import JaxMARLFlockEnv
from mjflock import spaces
from tests.mjflock.jaxmarl_api import check_conventions

ours = JaxMARLFlockEnv("flocking")
for name in ("reset", "step", "step_env", "get_obs", "observation_space", "action_space"):
    theirs = list(inspect.signature(getattr(MultiAgentEnv, name)).parameters)[1:]
    assert list(inspect.signature(getattr(ours, name)).parameters) == theirs, (name, theirs)
box = jaxmarl_spaces.Box(-1.0, 1.0, (2,))
assert {n for n in vars(box)} == {n for n in vars(spaces.Box(-1.0, 1.0, (2,)))}, vars(box)
check_conventions(jaxmarl.make("MPE_simple_spread_v3", action_type="Continuous"), jax.random.PRNGKey(0))
check_conventions(ours, jax.random.PRNGKey(0))
logged = LogWrapper(ours)
obs, state = logged.reset(jax.random.PRNGKey(1))
push = {a: jnp.array([1.0, 0.0]) for a in ours.agents}
ended = 0
for t in range(40):
    obs, state, rewards, dones, infos = logged.step(jax.random.PRNGKey(2 + t), state, push)
    ended += int(infos["returned_episode"][0])
assert ended >= 1 and infos["returned_episode_lengths"].shape == (3,), infos
print("jaxmarl", jaxmarl.__version__, "ok")
"""


@pytest.mark.slow  # installs JaxMARL from the package index into a fresh virtual environment (network, a minute)
def test_jaxmarl_itself_drives_the_wrapper(tmp_path):
    """JaxMARL 0.2.0 beside this Python's packages (its pins held to ours by constraints.txt): our signatures are
    its MultiAgentEnv's, the convention check passes on its simple_spread as on ours, and its LogWrapper counts our
    episodes."""
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "jaxmarl==0.2.0",
                              "-c", str(ROOT / "constraints.txt")], capture_output=True, text=True, timeout=900)
    assert install.returncode == 0, install.stderr[-3000:]
    run = subprocess.run([str(python), "-c", JAXMARL_SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=900,
                         env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "JAX_PLATFORMS": "cpu",
                              "PYTHONPATH": str(ROOT)})
    assert run.returncode == 0 and "ok" in run.stdout, run.stderr[-3000:]
