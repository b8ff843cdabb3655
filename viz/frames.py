"""Top-down pictures and animations of episodes, drawn with matplotlib: no OpenGL context or display is needed.

    picture(env, trajectory, "episode.png")        # one panel per episode: trails, final rays, obstacles, target
    animation(env, trajectory, "episode.gif")      # the first episode, step by step (Pillow writes the GIF)

A :class:`viz.record.Trajectory` in the arena's frame (``frame="world"``: from a rollout) is drawn with its map, walls
and obstacles; one relative to the target (a demonstration dataset without layouts) with agents and rays alone.
``python -m viz.replay ... --out episode.png`` (or ``.gif``) makes either from the command line.
"""

from __future__ import annotations

import os
from pathlib import Path

import matplotlib

matplotlib.use("Agg")  # headless: nothing here opens a window

import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from matplotlib import animation as mpl_animation  # noqa: E402
from matplotlib.patches import Circle, Polygon, Rectangle  # noqa: E402

from mjflock.env import FlockEnv  # noqa: E402
from viz.record import Trajectory, agent_colors  # noqa: E402

_OBSTACLE = "#73737a"
_WALL = "#4d4d52"
_TARGET = "#d92626"


def _box(pos, half, yaw, color) -> Polygon:
    c, s = np.cos(yaw), np.sin(yaw)
    corners = np.array([[-1, -1], [1, -1], [1, 1], [-1, 1]]) * half
    return Polygon(corners @ np.array([[c, s], [-s, c]]) + pos, closed=True, color=color)


def _shapes(ax, circles, boxes, color, limit):
    for p, r in zip(*circles, strict=True):
        if r > 0 and np.all(np.abs(p) < limit + r):  # parked shapes of an obstacle pool lie far outside
            ax.add_patch(Circle(p, r, color=color))
    for p, h, y in zip(*boxes, strict=True):
        if np.all(h > 0) and np.all(np.abs(p) < limit + h.max()):
            ax.add_patch(_box(p, h, y, color))


def draw(ax, env: FlockEnv, traj: Trajectory, episode: int = 0, step: int | None = None, trail: bool = True) -> None:
    """Episode ``episode`` at ``step`` (default its last) on ``ax``: shapes, the target and its arrival circle, each
    agent with its path so far and its rangefinder rays (red where they read less than their range)."""
    a = env.arena
    t = int(traj.length[episode]) if step is None else int(step)
    half = a.map_size / 2
    world = traj.frame == "world"
    if world:
        ax.add_patch(Rectangle((-half, -half), a.map_size, a.map_size, fill=False, lw=1, color="k"))
        _shapes(ax, (a.static_round_pos, a.static_round_radius), (a.static_square_pos, a.static_square_half,
                                                                   a.static_square_yaw), _WALL, half)
        if traj.obstacles is not None:
            ob = traj.obstacles
            _shapes(ax, (ob.circle_pos[episode], ob.circle_radius[episode]),
                    (ob.box_pos[episode], ob.box_half[episode], ob.box_yaw[episode]), _OBSTACLE, half)
    target = traj.target[episode]
    ax.add_patch(Circle(target, float(env.default_params.d_arrive), fill=False, ls="--", color=_TARGET))
    ax.add_patch(Circle(target, 0.2, color=_TARGET))
    colors = agent_colors(traj.num_agents) / 255.0
    pos, heading, readings = traj.pos[episode], traj.heading[episode], traj.readings[episode]
    for i in range(traj.num_agents):
        if trail:
            ax.plot(pos[:t + 1, i, 0], pos[:t + 1, i, 1], color=colors[i], lw=1)
        c, s = np.cos(heading[t, i]), np.sin(heading[t, i])
        for k, angle in enumerate(a.ray_angle):
            origin = pos[t, i] + np.array([c * a.ray_offset[k, 0] - s * a.ray_offset[k, 1],
                                           s * a.ray_offset[k, 0] + c * a.ray_offset[k, 1]])
            d = float(readings[t, i, k])
            end = origin + d * np.array([np.cos(heading[t, i] + angle), np.sin(heading[t, i] + angle)])
            near = d < a.ray_range - 1e-6
            ax.plot(*zip(origin, end, strict=True), color="#e62828" if near else "#a0a0a0", lw=0.6,
                    alpha=0.9 if near else 0.5)
        ax.add_patch(Circle(pos[t, i], float(a.agent_radius[i]), color=colors[i], zorder=3))
    if world:
        ax.set_xlim(-half - 1, half + 1)
        ax.set_ylim(-half - 1, half + 1)
    else:
        lo, hi = pos[: t + 1].reshape(-1, 2).min(0) - 4, pos[: t + 1].reshape(-1, 2).max(0) + 4
        lo, hi = np.minimum(lo, target - 4), np.maximum(hi, target + 4)
        ax.set_xlim(lo[0], hi[0])
        ax.set_ylim(lo[1], hi[1])
    ax.set_aspect("equal")
    ax.set_xticks([])
    ax.set_yticks([])
    outcome = "success" if traj.success[episode] else "collision" if traj.collision[episode] else "time limit"
    ax.set_title(f"episode {episode}: step {t} of {int(traj.length[episode])}, {outcome}", fontsize=9)


def picture(env: FlockEnv, traj: Trajectory, path: str | os.PathLike, episodes=None, dpi: int = 110) -> Path:
    """A PNG with one panel per episode (all of ``traj``'s, or ``episodes``), each at its last step."""
    episodes = list(range(traj.num_episodes)) if episodes is None else list(episodes)
    fig, axes = plt.subplots(1, len(episodes), figsize=(4.2 * len(episodes), 4.4), squeeze=False)
    for ax, e in zip(axes[0], episodes, strict=True):
        draw(ax, env, traj, e)
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=dpi)
    plt.close(fig)
    return path


def animation(env: FlockEnv, traj: Trajectory, path: str | os.PathLike, episode: int = 0, fps: int = 10,
              dpi: int = 80) -> Path:
    """A GIF of one episode, a frame per step from the reset to its end."""
    fig, ax = plt.subplots(figsize=(5, 5))

    def frame(t):
        ax.clear()
        draw(ax, env, traj, episode, step=t)

    anim = mpl_animation.FuncAnimation(fig, frame, frames=int(traj.length[episode]) + 1)
    path = Path(path)
    anim.save(path, writer=mpl_animation.PillowWriter(fps=fps), dpi=dpi)
    plt.close(fig)
    return path
