"""Top-down frames of episodes as arrays, pictures and animations: drawn by :mod:`mjflock.render` (numpy, no OpenGL
context or display).

    frames = episode_frames(env, trajectory, episode=0)   # (T+1, H, W, 3) uint8: a frame per state, with trails
    picture(env, trajectory, "episode.png")              # one panel per episode at its last step, titled
    animation(env, trajectory, "episode.gif")            # one episode, step by step; ".mp4" writes a video

A :class:`viz.record.Trajectory` in the arena's frame (``frame="world"``: from a rollout) is drawn with its map, walls
and obstacles; one relative to the target (a demonstration dataset without layouts) with agents and rays alone.
GIFs and PNGs are written by Pillow; MP4 by the ffmpeg that the ``imageio-ffmpeg`` wheel carries
(``pip install 'mjflock[video]'``). ``python -m viz.replay ... --out episode.png`` (``.gif``, ``.mp4``) makes any.
"""

from __future__ import annotations

import os
import warnings
from pathlib import Path

import jax
import numpy as np
from PIL import Image, ImageDraw, ImageFont

from mjflock import render
from mjflock.env import FlockEnv
from viz.record import Trajectory

ANIMATIONS = (".gif", ".mp4")
"""The suffixes :func:`animation` writes."""


class VideoError(ValueError):
    """An animation that cannot be written with what is installed, with the install that fixes it."""


def video_writer():
    """``imageio_ffmpeg`` (whose wheel carries an ffmpeg binary), or a :class:`VideoError` naming the install."""
    try:
        import imageio_ffmpeg
    except ImportError:
        raise VideoError("an MP4 needs ffmpeg, which the imageio-ffmpeg wheel carries: pip install 'mjflock[video]' "
                         "(or pip install imageio-ffmpeg); or write a .gif, which needs nothing more.") from None
    return imageio_ffmpeg


def _view(env: FlockEnv, traj: Trajectory, episode: int):
    """The square every frame of an episode shows: the map, or (relative frames) one around the whole episode."""
    if traj.frame == "world":
        return render.world_view(env.arena)
    pos = traj.pos[episode, : int(traj.length[episode]) + 1].reshape(-1, 2)
    target = traj.target[episode]
    lo, hi = np.minimum(pos.min(0), target) - 4, np.maximum(pos.max(0), target) + 4
    return lo, lo + float(np.max(hi - lo))


def frame(env: FlockEnv, traj: Trajectory, episode: int = 0, step: int | None = None, size: int = 480) -> np.ndarray:
    """Episode ``episode`` at ``step`` (default its last), (size, size, 3) uint8, with each agent's path so far."""
    t = int(traj.length[episode]) if step is None else int(step)
    if not 0 <= t <= int(traj.length[episode]):
        raise ValueError(f"frame: episode {episode} has steps 0 to {int(traj.length[episode])}, not {t}.")
    obstacles = None if traj.obstacles is None else jax.tree.map(lambda x: np.asarray(x)[episode], traj.obstacles)
    return render.draw(env.arena, float(env.default_params.d_arrive), traj.target[episode], traj.pos[episode, t],
                       traj.heading[episode, t], traj.readings[episode, t], obstacles, traj.pos[episode, : t + 1],
                       world=traj.frame == "world", view=_view(env, traj, episode), size=size)


def episode_frames(env: FlockEnv, traj: Trajectory, episode: int = 0, size: int = 480) -> np.ndarray:
    """Every state of one episode, from its reset to its end: (length + 1, size, size, 3) uint8."""
    return np.stack([frame(env, traj, episode, t, size) for t in range(int(traj.length[episode]) + 1)])


def outcome(traj: Trajectory, episode: int) -> str:
    """``success``, ``collision`` or ``time limit``."""
    return "success" if traj.success[episode] else "collision" if traj.collision[episode] else "time limit"


def picture(env: FlockEnv, traj: Trajectory, path: str | os.PathLike, episodes=None, size: int = 440) -> Path:
    """A PNG with one panel per episode (all of ``traj``'s, or ``episodes``), each at its last step under a title."""
    episodes = list(range(traj.num_episodes)) if episodes is None else list(episodes)
    title, gap = 28, 8
    sheet = Image.new("RGB", (len(episodes) * (size + gap) + gap, size + title + gap), render.BACKGROUND)
    draw = ImageDraw.Draw(sheet)
    font = ImageFont.load_default(size=15)
    for k, e in enumerate(episodes):
        x = gap + k * (size + gap)
        sheet.paste(Image.fromarray(frame(env, traj, e, size=size)), (x, title))
        text = f"episode {e}: {int(traj.length[e])} steps, {outcome(traj, e)}"
        width = draw.textlength(text, font=font)
        draw.text((x + (size - width) / 2, 6), text, fill=(0, 0, 0), font=font)
    path = Path(path)
    sheet.save(path, optimize=True)
    return path


def write_animation(frames: np.ndarray, path: str | os.PathLike, fps: int = 10) -> Path:
    """Frames (T, H, W, 3) uint8 as a GIF (Pillow) or an MP4 (H.264, by the ffmpeg of ``imageio-ffmpeg``)."""
    path = Path(path)
    suffix = path.suffix.lower()
    if suffix not in ANIMATIONS:
        raise ValueError(f"an animation is written as {' or '.join(ANIMATIONS)}, not {path.name!r}.")
    frames = np.asarray(frames)
    if frames.ndim != 4 or frames.shape[-1] != 3 or frames.dtype != np.uint8 or len(frames) == 0:
        raise ValueError(f"frames must be a (T, H, W, 3) uint8 array with T >= 1, got {frames.shape} {frames.dtype}.")
    if suffix == ".gif":
        images = [Image.fromarray(f).quantize(colors=64, method=Image.Quantize.MEDIANCUT) for f in frames]
        images[0].save(path, save_all=True, append_images=images[1:], duration=round(1000 / fps), loop=0,
                       optimize=True)
        return path
    imageio_ffmpeg = video_writer()
    _, h, w, _ = frames.shape
    if h % 16 or w % 16:
        raise ValueError(f"an MP4's frames must be a multiple of 16 pixels on each side (H.264 blocks), not {w}x{h}.")
    writer = imageio_ffmpeg.write_frames(str(path), (w, h), fps=fps, codec="libx264", macro_block_size=16)
    with warnings.catch_warnings():
        # JAX warns at every fork of its process; this one starts ffmpeg at once (fork then exec), and the child
        # runs no Python, so none of JAX's threads is needed in it.
        warnings.filterwarnings("ignore", message=r"os\.fork\(\) was called", category=RuntimeWarning)
        writer.send(None)
    for f in frames:
        writer.send(np.ascontiguousarray(f))
    writer.close()
    return path


def animation(env: FlockEnv, traj: Trajectory, path: str | os.PathLike, episode: int = 0, fps: int = 10,
              size: int = 480) -> Path:
    """One episode, a frame per step from the reset to its end, as a GIF or an MP4 (by ``path``'s suffix)."""
    return write_animation(episode_frames(env, traj, episode, size), path, fps)
