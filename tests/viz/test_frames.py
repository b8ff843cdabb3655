"""Top-down pictures and animations drawn without OpenGL: files that open, with a frame per step."""

import sys

import numpy as np
import pytest
from PIL import Image

from mjflock import render
from viz import frames


def test_picture_has_a_panel_per_episode_and_shows_the_agents(env, rollout, tmp_path):
    path = frames.picture(env, rollout.traj, tmp_path / "episodes.png")
    with Image.open(path) as im:
        w, h = im.size
        pixels = np.asarray(im.convert("RGB"))
    assert w > 2.5 * h  # three panels side by side
    colors = {tuple(c) for c in pixels.reshape(-1, 3)}
    assert tuple(render.agent_colors(1)[0]) in colors  # the first agent's colour is drawn


def test_episode_frames_follow_the_trajectory(env, rollout):
    traj = rollout.traj
    got = frames.episode_frames(env, traj, episode=1, size=160)
    assert got.shape == (int(traj.length[1]) + 1, 160, 160, 3) and got.dtype == np.uint8
    np.testing.assert_array_equal(got[-1], frames.frame(env, traj, 1, size=160))
    assert not np.array_equal(got[0], got[-1]), "the agents move"
    with pytest.raises(ValueError, match=r"episode 1 has steps 0 to"):
        frames.frame(env, traj, 1, step=int(traj.length[1]) + 1)


def test_animation_has_a_frame_per_step(env, rollout, tmp_path):
    path = frames.animation(env, rollout.traj, tmp_path / "episode.gif", episode=0)
    with Image.open(path) as im:
        assert im.n_frames == int(rollout.traj.length[0]) + 1


def test_an_mp4_reads_back_its_frames(tmp_path):
    import imageio_ffmpeg

    dark, light = np.zeros((32, 48, 3), np.uint8), np.full((32, 48, 3), 200, np.uint8)
    path = frames.write_animation(np.stack([dark, light, dark, light, light]), tmp_path / "x.mp4", fps=5)
    reader = imageio_ffmpeg.read_frames(str(path))
    meta = next(reader)
    back = np.stack([np.frombuffer(f, np.uint8).reshape(32, 48, 3) for f in reader])
    assert meta["size"] == (48, 32) and meta["fps"] == 5 and len(back) == 5
    np.testing.assert_allclose(back.mean(axis=(1, 2, 3)), [0, 200, 0, 200, 200], atol=8)
    with pytest.raises(ValueError, match="multiple of 16 pixels"):
        frames.write_animation(np.zeros((2, 30, 30, 3), np.uint8), tmp_path / "odd.mp4")
    with pytest.raises(ValueError, match=r"\(T, H, W, 3\) uint8"):
        frames.write_animation(np.zeros((2, 32, 32, 3)), tmp_path / "floats.gif")
    with pytest.raises(ValueError, match=r"written as \.gif or \.mp4"):
        frames.write_animation(np.zeros((2, 32, 32, 3), np.uint8), tmp_path / "x.avi")


def test_without_imageio_ffmpeg_an_mp4_names_the_install(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # import fails as if it were not installed
    with pytest.raises(frames.VideoError, match=r"pip install 'mjflock\[video\]'.*or write a \.gif"):
        frames.write_animation(np.zeros((2, 32, 32, 3), np.uint8), tmp_path / "x.mp4")
    assert not (tmp_path / "x.mp4").exists()
