"""The arena contract: a broken arena gets one clear ArenaError, a user's own arena just works.

Every arena here is assets/flocking.xml with a small edit to its text, so each test shows what breaks.
"""

import re

import jax
import numpy as np
import pytest

import mjflock
from mjflock.reference import CReference

FLOCKING = (mjflock.ASSETS / "flocking.xml").read_text()


def replace(xml: str, old: str, new: str) -> str:
    assert old in xml, f"the edit expects {old!r} in the arena"
    return xml.replace(old, new)


def drop(xml: str, pattern: str) -> str:
    """The arena without every line that matches ``pattern`` (a regex)."""
    lines = xml.splitlines(keepends=True)
    kept = [line for line in lines if not re.search(pattern, line)]
    assert len(kept) < len(lines), f"the edit expects a line matching {pattern!r}"
    return "".join(kept)


def with_rays(xml: str, num_rays: int) -> str:
    """The arena with every agent's rangefinders replaced by ``num_rays`` rays spread over -90..90 degrees."""
    xml = drop(xml, r'name="agent\d+_rf\d+"')
    angles = np.radians(np.linspace(-90, 90, num_rays))
    agents = re.findall(r'<geom name="(agent\d+)"/>', xml)
    for agent in agents:
        sites = "".join(f'\n      <site name="{agent}_rf{k}" zaxis="{np.cos(a):.6f} {np.sin(a):.6f} 0"/>'
                        for k, a in enumerate(angles))
        xml = replace(xml, f'<geom name="{agent}"/>', f'<geom name="{agent}"/>{sites}')
    sensors = "".join(f'\n    <rangefinder site="{agent}_rf{k}" cutoff="5"/>'
                      for agent in agents for k in range(num_rays))
    return replace(xml, "<sensor>", f"<sensor>{sensors}")


def without_agent2(xml: str) -> str:
    xml = re.sub(r'\s*<body name="agent2".*?</body>', "", xml, flags=re.DOTALL)
    return drop(xml, r'"agent2[_"]')


def refused(xml: str, match: str) -> str:
    """Load ``xml`` expecting an ArenaError matching ``match``; the message is one sentence."""
    with pytest.raises(mjflock.ArenaError, match=match) as err:
        mjflock.load_arena(xml)
    msg = str(err.value)
    assert "\n" not in msg and msg.endswith("."), msg
    return msg


def test_the_shipped_arena_loads():
    arena = mjflock.load_arena(FLOCKING)
    assert (arena.num_agents, arena.num_rays, arena.num_obstacles, arena.map_size) == (3, 7, 10, 36.0)
    np.testing.assert_allclose(np.degrees(arena.ray_angle), np.arange(-90, 91, 30), atol=1e-4)
    assert arena.ray_range == 5.0


@pytest.mark.parametrize("xml, match", [
    pytest.param(replace(FLOCKING, "</worldbody>", ""), r"is not valid MJCF \(.+\); fix the XML", id="malformed-xml"),
    pytest.param(drop(FLOCKING, r'<site name="target"'), r'has no target; add <site name="target"', id="no-target"),
    pytest.param(drop(FLOCKING, r'(joint|motor) name="agent1_[xy]"'),
                 r"agent1 has no slide joint 'agent1_x'; give each agent body two slide joints", id="agent-without-joints"),
    pytest.param(drop(FLOCKING, r'<motor name="agent2_'),
                 r"joint 'agent2_x' needs exactly one motor \(found 0\); add <motor joint=\"agent2_x\"/>",
                 id="agent-without-motors"),
    pytest.param(drop(FLOCKING, r'name="agent\d_rf\d"'), r"agent0 has no rangefinders; add sites agent0_rf0",
                 id="no-rangefinders"),
    pytest.param(replace(FLOCKING, '<rangefinder name="agent1_rf3" site="agent1_rf3" cutoff="5"/>',
                         '<rangefinder name="agent1_rf3" site="agent1_rf3"/>'),
                 r"rangefinder on 'agent1_rf3' has no cutoff; set cutoff to its maximum range", id="no-cutoff"),
    pytest.param(replace(FLOCKING, '<geom name="obstacle_round2" type="capsule" size="2 1"/>',
                         '<geom name="obstacle_round2" type="cylinder" size="2 1"/>'),
                 r"'obstacle_round2' is a cylinder, which MJX's ray casting cannot see .* vertical capsule",
                 id="cylinder"),
    pytest.param(replace(FLOCKING, '<geom name="obstacle_round2" type="capsule" size="2 1"/>',
                         '<geom name="obstacle_round2" type="ellipsoid" size="2 2 1"/>'),
                 r"'obstacle_round2' has type ellipsoid, which mjflock's rangefinders do not support; use a sphere",
                 id="ellipsoid"),
    pytest.param(drop(FLOCKING, r'<numeric name="map_size"'), r'has no <numeric name="map_size">: add it inside <custom>',
                 id="no-map-size"),
    pytest.param(re.sub(r' material="\w+"', "", drop(FLOCKING, r"<material ")),
                 r"has no <material>, which MJX's rangefinders need; add one to <asset>", id="no-material"),
    # Mistakes that used to load and then quietly do something else (found in review).
    pytest.param(re.sub(r'agent(\d)_rf1"', r'agent\1_rf9"', FLOCKING),
                 r"the rangefinder on site 'agent0_rf9' would be ignored: .* numbered without gaps", id="ray-number-gap"),
    pytest.param(FLOCKING.replace('"agent0_rf1"', '"agent0_rfl"'),
                 r"the rangefinder on site 'agent0_rfl' would be ignored", id="misnamed-ray-site"),
    pytest.param(replace(FLOCKING, '<numeric name="obstacle_area"', '<numeric name="obstacle_areas"'),
                 r"<numeric name=\"obstacle_areas\"> is not one mjflock reads; did you mean 'obstacle_area'\?",
                 id="misspelt-numeric"),
    pytest.param(replace(FLOCKING, '<numeric name="obstacle_area" data="12"/>', '<numeric name="obstacle_area" data="-8"/>'),
                 r"obstacle_area must lie in \(0, map_size / 2\] \(it is -8\)", id="negative-obstacle-area"),
    pytest.param(replace(FLOCKING, '<numeric name="obstacle_area" data="12"/>', '<numeric name="obstacle_area" data="30"/>'),
                 r"obstacle_area must lie in \(0, map_size / 2\] \(it is 30\)", id="obstacle-area-beyond-map"),
    pytest.param(replace(FLOCKING, '<numeric name="start_area" data="2"/>', '<numeric name="start_area" data="-1"/>'),
                 r"start_area must lie in \[0, map_size / 2\)", id="negative-start-area"),
    pytest.param(re.sub(r'<body name="(agent\d)" pos="([^"]+)"', r'<body name="\1" pos="\2" euler="0 0 90"', FLOCKING),
                 r"joint 'agent0_x' must slide along the world's x axis: .* leave body agent0 unturned", id="turned-agent"),
    pytest.param(replace(FLOCKING, '<joint name="agent1_y" axis="0 1 0"/>',
                         '<joint name="agent1_y" axis="0 1 0"/><joint name="agent1_z" type="slide" axis="0 0 1"/>'),
                 r"agent1 has 3 joints; give it only the slide joints agent1_x and agent1_y", id="third-joint"),
    pytest.param(replace(FLOCKING, '<motor name="agent0_x" joint="agent0_x" gear="1" ctrlrange="-1 1"/>',
                         '<motor name="agent0_x" joint="agent0_x" gear="1" ctrlrange="-1 1"/><motor joint="agent0_x"/>'),
                 r"joint 'agent0_x' needs exactly one motor \(found 2\); remove all but one", id="two-motors"),
    pytest.param(FLOCKING.replace('"agent2', '"agent3'),
                 r"body 'agent3' comes after agent0..agent1 with a gap; number the agents", id="agent-number-gap"),
    pytest.param(replace(FLOCKING, 'integrator="Euler"', 'integrator="RK4"'),
                 r'set <option integrator="Euler"/>', id="rk4"),
    pytest.param(replace(FLOCKING, '<body name="obstacle_round0" pos="-10 6 1"',
                         '<body name="obstacle_round0" pos="-10 6 9"'),
                 r"obstacle geom 'obstacle_round0' does not reach the agents' height \(z = 0.2\)",
                 id="obstacle-above-plane"),
    pytest.param(replace(FLOCKING, '<geom name="obstacle_round0" type="capsule" size="2 1"/>',
                         '<geom name="obstacle_round0" type="capsule" size="2 1" group="3"/>'),
                 r"geom 'obstacle_round0' stands in the agents' plane but is in geom group 3; put obstacles and walls "
                 r"in group 0", id="obstacle-outside-group-0"),
    pytest.param(replace(FLOCKING, '<geom name="obstacle_round0" type="capsule" size="2 1"/>',
                         '<geom name="obstacle_round0" type="capsule" size="2 1"/>'
                         '<geom name="obstacle_round0_cap" type="box" pos="1 0 0" size="1 1 1"/>'),
                 r"obstacle body 'obstacle_round0' has more than one geom in the agents' plane \('obstacle_round0' "
                 r"and 'obstacle_round0_cap'\).* give every obstacle its own body", id="obstacle-of-two-geoms"),
])
def test_broken_arena_is_refused_with_one_clear_error(xml, match):
    refused(xml, match)


@pytest.mark.parametrize("kept", ["round", pytest.param("square", marks=pytest.mark.slow),  # CI's 15 min
                                  pytest.param("none", marks=pytest.mark.slow)])
def test_an_arena_with_one_kind_of_drawn_obstacle_or_none_draws_layouts(kept):
    """Round-only (and square-only, and no obstacle bodies beside ``obstacle_area``) arenas draw their layouts."""
    xml = FLOCKING
    for kind in {"round", "square"} - {kept}:
        xml = re.sub(rf'\s*<body name="obstacle_{kind}\d".*?</body>', "", xml, flags=re.DOTALL)
    env = mjflock.make(xml)
    state = env.reset(jax.random.PRNGKey(0))
    counts = {"round": (5, 0), "square": (0, 5), "none": (0, 0)}[kept]
    assert (state.layout.obstacles.circle_pos.shape[0], state.layout.obstacles.box_pos.shape[0]) == counts
    assert env.step(state, np.zeros((3, 2)))[1].obs.shape == (3, env.obs_size)


def test_scenery_out_of_the_agents_plane_is_left_out_of_the_scene():
    ceiling = '<geom name="ceiling" type="box" pos="0 0 9" size="18 18 0.5"/>'
    arena = mjflock.load_arena(replace(FLOCKING, "</worldbody>", ceiling + "</worldbody>"))
    plain = mjflock.load_arena(FLOCKING)
    np.testing.assert_array_equal(arena.static_square_pos, plain.static_square_pos)  # the walls, no ceiling


def test_cylinder_error_says_why_and_what_to_use():
    xml = replace(FLOCKING, '<geom name="obstacle_square4" type="box" size="2 2 1"/>',
                  '<geom name="obstacle_square4" type="cylinder" size="2 1"/>')
    msg = refused(xml, "cylinder")
    assert "MJX" in msg and "rays pass through it" in msg and "capsule" in msg


def test_unknown_arena_name_lists_the_shipped_ones():
    shipped = sorted(p.stem for p in mjflock.ASSETS.glob("*.xml"))
    assert "flocking" in shipped
    with pytest.raises(mjflock.ArenaError, match="no arena file 'flockng'") as err:
        mjflock.make("flockng")
    assert all(name in str(err.value) for name in shipped)


def test_infeasible_layout_is_refused_before_training():
    # Obstacles 20 to 22 wide drawn within 12 of the centre: the start area is almost always covered.
    xml = replace(FLOCKING, '<numeric name="obstacle_size_range" data="3 5"/>',
                  '<numeric name="obstacle_size_range" data="20 22"/>')
    mjflock.load_arena(xml)  # the arena itself is well-formed
    for _ in range(2):  # the second make reads the rate computed by the first, and refuses alike
        with pytest.raises(mjflock.ArenaError, match=r"only \d+\.\d% of drawn layouts start without a collision, so "
                                                     r"resets would draw \d+ layouts on average; give the agents room: a "):
            mjflock.make(xml)


@pytest.fixture
def registry(monkeypatch):
    """An empty arena registry for one test, so registrations do not leak into others."""
    monkeypatch.setattr(mjflock, "_REGISTRY", {})


def test_register_round_trip_and_errors(registry, tmp_path):
    path = tmp_path / "two_agents.xml"
    path.write_text(without_agent2(FLOCKING))
    mjflock.register("two_agents", path)
    mjflock.register("eleven_rays", lambda: with_rays(FLOCKING, 11))
    names = mjflock.registered()
    assert names["two_agents"] == str(path) and names["flocking"].endswith("flocking.xml")
    assert "eleven_rays" in names
    assert mjflock.resolve_arena("two_agents").num_agents == 2
    assert mjflock.resolve_arena("eleven_rays").num_rays == 11

    with pytest.raises(ValueError, match="an arena named 'two_agents' is already registered; pass overwrite=True"):
        mjflock.register("two_agents", path)
    mjflock.register("two_agents", mjflock.ASSETS / "flocking.xml", overwrite=True)
    with pytest.raises(ValueError, match="'corridor' is a shipped arena"):
        mjflock.register("corridor", path)
    assert mjflock.resolve_arena("two_agents").num_agents == 3
    with pytest.raises(mjflock.ArenaError, match="no MJCF file at '.*missing.xml'"):
        mjflock.register("missing", tmp_path / "missing.xml")
    assert "missing" not in mjflock.registered()


@pytest.mark.parametrize("num_agents, num_rays", [  # the second shape behind the marker (CI's 15 min)
    pytest.param(3, 11, marks=pytest.mark.slow), (2, 5)])
def test_users_arena_just_works(registry, tmp_path, num_agents, num_rays):
    """Other ray counts and flock sizes: register, make by name, reset and step; rays match mj_ray."""
    xml = FLOCKING if num_agents == 3 else without_agent2(FLOCKING)
    path = tmp_path / "mine.xml"
    path.write_text(with_rays(xml, num_rays))
    mjflock.register("mine", path)
    env = mjflock.make("mine")
    n, k = num_agents, num_rays
    assert (env.num_agents, env.num_rays, env.obs_size) == (n, k, 2 + 2 * (n - 1) + k + 2)
    np.testing.assert_allclose(env.arena.ray_angle, np.radians(np.linspace(-90, 90, k)), atol=1e-5)

    @jax.jit
    def reset_and_step(key):
        s = env.reset(key)
        a = jax.random.uniform(jax.random.fold_in(key, 1), (n, 2), minval=-1, maxval=1)
        return s, *env.step(s, a)

    s0, s1, out = reset_and_step(jax.random.PRNGKey(0))
    assert s0.readings.shape == s1.readings.shape == (n, k)
    assert out.obs.shape == (n, env.obs_size) and out.reward.shape == (n,)
    np.testing.assert_array_equal(out.obs[:, 2 * n:2 * n + k], s1.readings)
    assert out.info["reward/cross"].shape == (n,) and np.isfinite(np.asarray(out.reward)).all()

    ref = CReference(env.arena)
    ref.place(s1.layout.obstacles)
    hits = 0
    for s in (s0, s1):
        ref.set_state(np.asarray(s.qpos, np.float64), np.asarray(s.qvel, np.float64))
        expected = ref.rangefinders(np.asarray(env.positions(s)), np.asarray(s.heading))
        np.testing.assert_allclose(s.readings, expected, atol=2e-5)
        hits += int((expected < env.arena.ray_range).sum())
    assert hits > 0, "no ray hit anything: the comparison with mj_ray would mean little"
