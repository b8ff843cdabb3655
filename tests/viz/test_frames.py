"""Top-down pictures and animations drawn without OpenGL: files that open, with a frame per step."""

import numpy as np
from PIL import Image

from viz import frames


def test_picture_has_a_panel_per_episode_and_shows_the_agents(env, rollout, tmp_path):
    path = frames.picture(env, rollout.traj, tmp_path / "episodes.png")
    with Image.open(path) as im:
        w, h = im.size
        pixels = np.asarray(im.convert("RGB"))
    assert w > 2.5 * h  # three panels side by side
    colors = {tuple(c) for c in pixels.reshape(-1, 3)[:: 7]}
    assert (31, 119, 180) in colors  # the first agent's colour (viz.record.agent_colors) is drawn


def test_animation_has_a_frame_per_step(env, rollout, tmp_path):
    path = frames.animation(env, rollout.traj, tmp_path / "episode.gif", episode=0)
    with Image.open(path) as im:
        assert im.n_frames == int(rollout.traj.length[0]) + 1
