"""Frames without OpenGL: each shape lands where the state puts it, in its colour, and trails follow the agents."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mjflock import render


def _pixel(env, xy, size=480):
    """(row, column) of the pixel holding world point ``xy`` in a frame of the arena's frame."""
    lo, hi = render.world_view(env.arena)
    scale = size / (hi - lo)
    return int((hi - xy[1]) * scale), int((xy[0] - lo) * scale)


def _shows(frame, pixel, color):
    """The pixel is mostly ``color`` (an edge or a thin line blends with what lies under it)."""
    return int(np.abs(frame[pixel].astype(int) - np.asarray(color, int)).max()) < 90


def test_canvas_shapes_cover_their_inside_only():
    c = render.Canvas(100, 0.0, 10.0)  # 10 pixels per unit, y up
    c.disk((2, 8), 1.0, (255, 0, 0))
    c.box((7, 3), (2.0, 0.5), np.pi / 6, (0, 0, 255))  # 4 by 1, its long side turned 30 degrees anticlockwise
    c.segment((1, 1), (4, 1), 0.4, (0, 255, 0))
    img = c.rgb()
    at = lambda x, y: tuple(img[int((10 - y) * 10), int(x * 10)])  # noqa: E731
    assert at(2, 8) == (255, 0, 0) and at(3.2, 8) == (255, 255, 255)
    along, mirrored = np.array([7, 3]) + 1.7 * np.array([np.cos(np.pi / 6), np.sin(np.pi / 6)]), \
        np.array([7, 3]) + 1.7 * np.array([np.cos(np.pi / 6), -np.sin(np.pi / 6)])
    assert at(*along) == (0, 0, 255), "on the long axis, turned anticlockwise"
    assert at(*mirrored) == (255, 255, 255) and at(8.7, 3) == (255, 255, 255), "turned the other way, or not at all"
    assert at(2.5, 1) == (0, 255, 0) and at(4.5, 1) == (255, 255, 255)
    edge = img[20, 29]  # the disk's edge pixel, 0.95 units from its centre: partly covered
    assert 0 < edge[1] < 255, "edges are antialiased"
    with pytest.raises(ValueError, match="at least 16 pixels"):
        render.Canvas(8, 0, 1)


def test_a_state_is_drawn_where_it_is(env, jit_reset):
    state = jit_reset(jax.random.PRNGKey(4))
    frame = render.render_state(env, state)
    assert frame.shape == (480, 480, 3) and frame.dtype == np.uint8
    pos = render.positions(env, state.qpos)
    np.testing.assert_allclose(pos, env.positions(state), atol=1e-5)
    for i, color in enumerate(render.agent_colors(env.num_agents)):
        assert tuple(frame[_pixel(env, pos[i])]) == tuple(color), f"agent {i}"
    assert tuple(frame[_pixel(env, np.asarray(state.layout.target))]) == render.TARGET
    ob = state.layout.obstacles
    inside = [np.asarray(p) for p, r in zip(ob.circle_pos, ob.circle_radius, strict=True) if r > 0.5]
    assert inside and all(tuple(frame[_pixel(env, p)]) == render.OBSTACLE for p in inside)
    assert tuple(frame[_pixel(env, (0.0, -18.5))]) == render.WALL, "the flocking arena's south wall"
    with pytest.raises(ValueError, match="one env's state; this one has a batch axis"):
        render.render_state(env, jax.tree.map(lambda x: jnp.stack([x, x]), state))


def test_states_along_time_draw_the_paths_since_the_reset(env, jit_reset, jit_step):
    state = jit_reset(jax.random.PRNGKey(4))
    push = jnp.tile(jnp.array([1.0, -0.5]), (env.num_agents, 1))  # full force south
    states = [state]
    for _ in range(4):
        state, _ = jit_step(state, push)
        states.append(state)
    stacked = jax.tree.map(lambda *x: jnp.stack(x), *states)
    frames = render.render_states(env, stacked, size=240)
    assert frames.shape == (5, 240, 240, 3)
    start = render.positions(env, states[0].qpos)
    # Halfway between the start and the position two steps on: the path, in the agent's colour, only once walked.
    mid = (start + render.positions(env, states[2].qpos)) / 2
    colors = render.agent_colors(env.num_agents)
    walked = [_shows(frames[-1], _pixel(env, mid[i], 240), colors[i]) for i in range(env.num_agents)]
    assert sum(walked) >= 2, walked  # one may be hidden under another's path or a ray
    assert not any(_shows(frames[0], _pixel(env, mid[i], 240), colors[i]) for i in range(env.num_agents))
    with pytest.raises(ValueError, match="stacked along one time axis"):
        render.render_states(env, state)
