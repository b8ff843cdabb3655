"""Arenas made by a function (``mjflock.arenas``): the paper's arena by default, any flock size by its numbers."""

import dataclasses

import jax
import numpy as np
import pytest

import mjflock
from mjflock import arenas
from mjflock.arena import load_arena


def _fields(arena):
    return {f.name: getattr(arena, f.name) for f in dataclasses.fields(arena)
            if f.name not in ("path", "xml", "sha256", "model")}


def test_the_default_is_the_shipped_paper_arena_number_for_number():
    made, shipped = _fields(load_arena(arenas.build())), _fields(load_arena("flocking"))
    assert made.keys() == shipped.keys()
    for name, value in shipped.items():
        if value is None or isinstance(value, (str, tuple)):
            assert made[name] == value, name
        else:
            np.testing.assert_allclose(np.asarray(made[name], float), np.asarray(value, float), atol=1e-6, err_msg=name)


@pytest.mark.slow  # two env compiles: the arena numbers above already pin the model, for CI's 15 minutes
def test_the_default_steps_as_the_shipped_arena_does():
    a, b = mjflock.make(arenas.build()), mjflock.make("flocking")
    key = jax.random.PRNGKey(3)
    sa, sb = a.reset(key), b.reset(key)
    action = jax.numpy.full((3, 2), 0.3)
    for _ in range(3):
        (sa, oa), (sb, ob) = a.step(sa, action), b.step(sb, action)
    # The file's ray directions are written to 6 digits ("0.866025"), the generator's exactly: readings agree to
    # a rounding.
    np.testing.assert_allclose(np.asarray(oa.obs), np.asarray(ob.obs), atol=1e-5)


@pytest.mark.parametrize("agents,rays", [(1, 1), (16, 9)])
def test_its_numbers_set_the_flock_and_the_rays(agents, rays):
    arena = load_arena(arenas.build(agents=agents, rays=rays, start_radius=4.0, walls=False, round_obstacles=0,
                                    square_obstacles=2))
    assert (arena.num_agents, arena.num_rays) == (agents, rays)
    assert len(arena.static_geom) == 0 and len(arena.round_geom) == 0 and len(arena.square_geom) == 2
    assert arena.obs_size == 2 + 2 * (agents - 1) + rays + 2


def test_nonsense_numbers_get_one_sentence():
    with pytest.raises(ValueError, match="agents must be at least 1"):
        arenas.build(agents=0)


def test_the_command_writes_an_arena_and_keeps_an_existing_file(tmp_path, capsys):
    out = tmp_path / "big.xml"
    assert arenas.main(["--agents", "8", "--rays", "5", "--start-radius", "3", "--out", str(out)]) == 0
    assert load_arena(str(out)).num_agents == 8
    out.write_text("mine")
    assert arenas.main(["--agents", "8", "--out", str(out)]) == 2
    assert out.read_text() == "mine" and "exists" in capsys.readouterr().err
