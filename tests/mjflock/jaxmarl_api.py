"""JaxMARL's API as code written for JaxMARL uses it, checked on any env: mjflock's wrapper in the default run, and
JaxMARL's own environments beside it where JaxMARL is installed (``test_jaxmarl.py``), so that the check is the
convention and not our reading of it."""

import jax
import jax.numpy as jnp


def check_conventions(env, key):
    """One reset and one step of ``env`` with sampled actions, every JaxMARL convention asserted on the way.

    Returns ``(obs, state, actions, (obs, state, rewards, dones, infos))`` for further checks.
    """
    agents = env.agents
    assert isinstance(agents, list) and len(agents) == env.num_agents and all(isinstance(a, str) for a in agents)
    for agent in agents:
        for space in (env.observation_space(agent), env.action_space(agent)):
            assert all(hasattr(space, name) for name in ("low", "high", "shape", "dtype", "sample", "contains"))
    k_reset, k_act, k_step = jax.random.split(key, 3)
    obs, state = env.reset(k_reset)
    assert list(obs) == agents, "observations are keyed by agent, in agent order"
    for agent in agents:
        assert obs[agent].shape == tuple(env.observation_space(agent).shape)
    actions = {a: env.action_space(a).sample(k) for a, k in zip(agents, jax.random.split(k_act, len(agents)),
                                                                 strict=True)}
    for agent in agents:
        assert bool(env.action_space(agent).contains(actions[agent]))
    out = env.step(k_step, state, actions)
    assert len(out) == 5, "step returns (obs, state, rewards, dones, infos)"
    new_obs, new_state, rewards, dones, infos = out
    assert list(new_obs) == agents and list(rewards) == agents
    assert set(dones) == {*agents, "__all__"}
    assert jax.tree.structure(new_state) == jax.tree.structure(state), "the state keeps its structure"
    for agent in agents:
        assert new_obs[agent].shape == obs[agent].shape
        assert jnp.shape(rewards[agent]) == () and jnp.issubdtype(jnp.asarray(rewards[agent]).dtype, jnp.floating)
        assert jnp.shape(dones[agent]) == () and jnp.asarray(dones[agent]).dtype == jnp.bool_
    assert jnp.shape(dones["__all__"]) == () and isinstance(infos, dict)
    return obs, state, actions, out
