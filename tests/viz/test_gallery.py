"""The gallery of arenas: each passes the arena checks and runs; the README's minimal example loads."""

import re
import types

import jax
import numpy as np
import pytest

import mjflock
from mjflock.layout import Layout, Scene
from mjflock.reference import CFlockEnv
from training import apf

GALLERY = {"dense": (3, 7, 20, 0), "corridor": (3, 7, 6, 2), "swarm6": (6, 7, 10, 0), "wide_rays": (3, 11, 10, 0)}
"""name -> (agents, rays, randomised obstacles, static walls besides the map's four)."""

STEPS = 5


def readme_example() -> str:
    text = (mjflock.ASSETS / "README.md").read_text()
    section = text[text.index("## Write your own arena"):]
    return re.search(r"```xml\n(.*?)```", section, re.S).group(1)


@pytest.mark.parametrize("name", sorted(GALLERY))
def test_gallery_arena_passes_the_checks_and_runs_in_mujoco_c(name):
    env = mjflock.make(name)  # the arena checks, and a check that drawn layouts are mostly valid
    a = env.arena
    agents, rays, obstacles, walls = GALLERY[name]
    assert (a.num_agents, a.num_rays, a.num_obstacles, len(a.static_geom) - 4) == (agents, rays, obstacles, walls)
    assert env.obs_size == 2 + 2 * (agents - 1) + rays + 2
    # A few steps of the MuJoCo C reference from the MJCF's own placement, straight at the target. The
    # MJX env runs every gallery arena for 500 episodes in the slow test below.
    ref = CFlockEnv(a, env.default_params)
    obstacles = Scene(a.round_pos, a.round_radius, a.square_pos, a.square_half, a.square_yaw)
    start = types.SimpleNamespace(layout=Layout(obstacles, a.agent_home, a.target_pos), qpos=a.model.qpos0,
                                  qvel=np.zeros(a.model.nv), heading=np.zeros(agents))
    obs = ref.reset_from(start)
    first = ref.positions()
    for _ in range(STEPS):
        to_target = obs[:, 0:2]
        action = np.stack([np.ones(agents), np.arctan2(to_target[:, 1], to_target[:, 0]) / np.pi], axis=-1)
        obs, reward, terminated, _, _ = ref.step(action)
        assert obs.shape == (agents, env.obs_size) and np.isfinite(obs).all() and np.isfinite(reward).all()
        assert not terminated
    readings = obs[:, 2 * agents:2 * agents + rays]
    assert readings.min() >= 0 and readings.max() <= a.ray_range and readings.min() < a.ray_range
    speed = env.default_params.speed_max
    np.testing.assert_allclose(np.linalg.norm(ref.positions() - first, axis=-1), speed * STEPS, rtol=1e-6)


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
