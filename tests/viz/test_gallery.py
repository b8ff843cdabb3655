"""The gallery of arenas: each passes the arena checks and runs; the README's minimal example loads."""

import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import mjflock
from training import apf

GALLERY = {"dense": (3, 7, 20, 0), "corridor": (3, 7, 6, 2), "swarm6": (6, 7, 10, 0), "wide_rays": (3, 11, 10, 0)}
"""name -> (agents, rays, randomised obstacles, static walls besides the map's four)."""

STEPS = 5


def readme_example() -> str:
    text = (mjflock.ASSETS / "README.md").read_text()
    section = text[text.index("## Write your own arena"):]
    return re.search(r"```xml\n(.*?)```", section, re.S).group(1)


@pytest.mark.parametrize("name", sorted(GALLERY))
def test_gallery_arena_loads_and_runs(name):
    env = mjflock.make(name)  # the arena checks, and a check that drawn layouts are mostly valid
    a = env.arena
    agents, rays, obstacles, walls = GALLERY[name]
    assert (a.num_agents, a.num_rays, a.num_obstacles, len(a.static_geom) - 4) == (agents, rays, obstacles, walls)
    assert env.obs_size == 2 + 2 * (agents - 1) + rays + 2
    policy_fn, policy_params = apf.apf_policy(env, apf.preset("standard"))

    @jax.jit
    def run(key):
        state = env.reset_batch(key, 2)

        def body(state, _):
            state, out = env.step_batch(state, policy_fn(policy_params, state.obs))
            return state, (out.obs, out.reward, jax.vmap(env.positions)(state))

        return jax.vmap(env.positions)(state), jax.lax.scan(body, state, length=STEPS)[1]

    first, (obs, reward, pos) = run(jax.random.PRNGKey(1))
    assert obs.shape == (STEPS, 2, agents, env.obs_size) and bool(jnp.isfinite(obs).all() & jnp.isfinite(reward).all())
    readings = obs[..., 2 * agents:2 * agents + rays]
    assert float(readings.min()) >= 0 and float(readings.max()) <= a.ray_range
    moved = np.linalg.norm(np.asarray(pos[-1]) - np.asarray(first), axis=-1)
    assert moved.min() > 0.5, "the APF should move every agent within a few steps"


def test_readme_minimal_example_loads():
    env = mjflock.make(readme_example())
    assert (env.num_agents, env.num_rays, env.arena.num_obstacles, env.obs_size) == (2, 3, 2, 9)


def documented_rates() -> dict[str, float]:
    """The APF success rate of each arena in assets/README.md's gallery table."""
    text = (mjflock.ASSETS / "README.md").read_text()
    section = text[text.index("## Gallery"):text.index("## Write your own arena")]
    return {m.group(1): float(m.group(2)) for m in re.finditer(r"^\| `(\w+)` \|.*\| ([0-9.]+) \|$", section, re.M)}


@pytest.mark.slow
@pytest.mark.parametrize("name", ["flocking", *sorted(GALLERY)])
def test_apf_solves_the_arena_at_its_documented_rate(name):
    documented = documented_rates()
    assert name in documented, f"assets/README.md's gallery table has no row for {name}"
    env = mjflock.make(name)
    rate = apf.evaluate_apf(env, apf.preset("standard"), jax.random.PRNGKey(0), 500)["success_rate"]
    assert abs(rate - documented[name]) <= 0.03, f"{name}: APF success {rate:.3f}, README says {documented[name]:.3f}"
