"""Write episodes of the APF demonstrator, a demonstration dataset or a trained run: a rerun ``.rrd`` recording, a
``.png`` picture (one panel per episode), or a ``.gif`` or ``.mp4`` animation (the first episode), by ``--out``'s
suffix (an MP4 needs ``pip install 'mjflock[video]'``).

    python -m viz.replay --source apf --setting standard --episodes 3 --arena flocking --out x.rrd
    python -m viz.replay --source demos --path data/demos/flocking-standard-3000-s0-<sha>.npz --episodes 0 1 2
    python -m viz.replay --source run --path runs/<run_dir> [--seed 0]
    python -m viz.replay --source apf --episodes 2 --out episode.png      # or episode.gif, episode.mp4

and prints the command that opens a recording (``rerun x.rrd``). What each source shows:

* ``apf`` and ``run`` simulate fresh episodes (layouts drawn from ``--key``) with the APF setting or
  the trained policy of ``--seed`` (``training.policy.load_policy``): everything of
  :mod:`viz.record`, in the arena's frame.
* ``demos`` shows what the dataset holds, without simulating its dynamics again: agent positions,
  headings, rangefinder rays and readings, speeds and forces are read off the stored observations and
  actions; the stored rewards are the summed reward and the six reward terms are recomputed from the
  observations. The dataset does not store layouts, but it records the seed its episodes were drawn
  from (episode e starts from ``env.reset(split(PRNGKey(seed), E)[e])``), so each episode's obstacles
  and target are drawn again and checked against the stored start; ``--no-layouts`` skips that and
  shows the episodes relative to the target, without obstacles or walls.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Literal

import jax
import numpy as np
import tyro

import mjflock
from mjflock import compile_cache
from training.core.outputs import output_path
from viz import record


class ReplayError(ValueError):
    """Arguments that cannot make a replay."""


@dataclasses.dataclass(frozen=True)
class Args:
    source: Literal["apf", "demos", "run"] = "apf"
    """Where the episodes come from: the APF demonstrator, a demonstration file, or a training run folder."""
    episodes: tuple[int, ...] = ()
    """apf and run: one number, how many episodes to simulate (default 3); demos: the indices of the
    episodes to show (default 0 1 2)."""
    arena: str | None = None
    """Arena name or MJCF path (apf: default flocking; demos: default the one the file was made on)."""
    setting: str = "standard"
    """apf: the APF setting (a key of training.apf.PRESETS)."""
    path: Path | None = None
    """demos: the .npz file; run: the run folder."""
    seed: int = 0
    """run: which seed's trained policy to replay."""
    key: int = 0
    """apf and run: seed of the simulated episodes' layouts."""
    layouts: bool = True
    """demos: draw each episode's layout again from the dataset's seed and show it in the arena's frame."""
    out: Path = Path("replay.rrd")
    """The file to write: .rrd (a rerun recording), .png (a picture of every episode at its end), or .gif or .mp4 (the
    first episode, step by step; an MP4 needs pip install 'mjflock[video]')."""
    overwrite: bool = False
    """Replace --out if it exists (otherwise an existing file is refused)."""


def _count(args: Args) -> int:
    if not args.episodes:
        return 3
    if len(args.episodes) != 1 or args.episodes[0] < 1:
        raise ReplayError(f"--source {args.source} takes one positive number of episodes (--episodes 3), "
                          f"not {' '.join(map(str, args.episodes))}.")
    return args.episodes[0]


def _need_path(args: Args) -> Path:
    if args.path is None:
        what = "the demonstration .npz file" if args.source == "demos" else "the run folder"
        raise ReplayError(f"--source {args.source} needs --path: {what}.")
    return args.path


def replay_apf(args: Args) -> tuple[mjflock.FlockEnv, record.Trajectory]:
    """Simulate ``--episodes`` episodes of the APF setting."""
    from training import apf

    count, config = _count(args), apf.preset(args.setting).validate()
    env = mjflock.make(args.arena or "flocking")
    ray_angle = jax.numpy.asarray(env.arena.ray_angle, jax.numpy.float32)
    return env, record.rollout(env, lambda obs: apf.apf_action(config, obs, ray_angle), jax.random.PRNGKey(args.key),
                               count)


def replay_run(args: Args) -> tuple[mjflock.FlockEnv, record.Trajectory]:
    """Simulate ``--episodes`` episodes of the run's trained policy (seed ``--seed``)."""
    count, path = _count(args), _need_path(args)
    from training.policy import load_policy

    env, policy_fn = load_policy(path, seed=args.seed)
    return env, record.rollout(env, policy_fn, jax.random.PRNGKey(args.key), count)


def _file_arena(path: Path) -> str:
    """The arena a demonstration file was made on (its metadata's path if that file exists, else its name)."""
    from training.demos import DemoError, read_metadata

    try:
        metadata = read_metadata(path)
    except DemoError as e:
        raise ReplayError(str(e)) from None
    arena = metadata.get("arena") if isinstance(metadata, dict) else None
    if not isinstance(arena, dict) or "name" not in arena:
        raise ReplayError(f"cannot read the arena from {path}'s metadata (no arena name in it); pass --arena.")
    return arena["path"] if Path(arena.get("path", "")).is_file() else arena["name"]


def demos_trajectory(env: mjflock.FlockEnv, demos, episodes, layouts: bool = True) -> record.Trajectory:
    """The chosen episodes of a loaded dataset (``training.demos.Demos``) as a :class:`viz.record.Trajectory`.

    With ``layouts`` each episode's layout is drawn again from the dataset's seed and the stored start
    positions must match it; the episodes are then placed in the arena's frame with their obstacles.
    """
    traj = record.Trajectory.from_transitions(
        env, demos.obs, demos.action, demos.reward, demos.next_obs, demos.terminated, demos.episode_start,
        demos.episode_length, episodes=episodes, success=demos.episode_success)
    if not layouts:
        return traj
    meta = demos.metadata
    keys = jax.random.split(jax.random.PRNGKey(int(meta["seed"])), int(meta["num_episodes"]))[np.asarray(episodes)]
    first = jax.jit(jax.vmap(env.reset))(keys)
    target = np.asarray(first.layout.target)
    start = traj.pos[:, 0] + target[:, None]
    gap = float(np.abs(start - np.asarray(first.layout.start)).max())
    if gap > 1e-3:
        raise ReplayError(f"the dataset's start positions differ from the layouts drawn again from its seed by up to "
                          f"{gap:.3g}; replay it with --no-layouts (shown relative to the target).")
    obstacles = jax.tree.map(np.asarray, first.layout.obstacles)
    return dataclasses.replace(traj, pos=traj.pos + target[:, None, None], target=target, obstacles=obstacles,
                               frame="world")


def replay_demos(args: Args) -> tuple[mjflock.FlockEnv, record.Trajectory]:
    """The chosen episodes of a demonstration file (see :func:`demos_trajectory`)."""
    from training.demos import load_demos

    path = _need_path(args)
    if not path.is_file():
        raise ReplayError(f"no demonstration file at {path}; make one with python -m training.demos.")
    env = mjflock.make(args.arena or _file_arena(path))
    demos = load_demos(path, env)
    held = len(demos.episode_start)
    episodes = list(args.episodes) if args.episodes else list(range(min(3, held)))
    if any(not 0 <= e < held for e in episodes):
        raise ReplayError(f"--episodes {' '.join(map(str, episodes))}: {path} holds episodes 0 to {held - 1}; choose "
                          "among them.")
    return env, demos_trajectory(env, demos, episodes, args.layouts)


_APPLIES = {"apf": {"episodes", "arena", "setting", "key"}, "demos": {"episodes", "arena", "path", "layouts"},
            "run": {"episodes", "path", "seed", "key"}}
"""The options each ``--source`` reads (besides --out and --overwrite)."""


def main(args: Args) -> Path:
    """Write the replay that ``args`` asks for, print the command that opens it, and return its path."""
    default = Args()
    unused = [f.name for f in dataclasses.fields(Args) if f.name not in {"source", "out", "overwrite"}
              and f.name not in _APPLIES[args.source] and getattr(args, f.name) != getattr(default, f.name)]
    if unused:
        raise ReplayError(f"--{unused[0]} does not apply to --source {args.source} (it reads "
                          f"{', '.join('--' + a for a in sorted(_APPLIES[args.source]))}); leave it out.")
    args = dataclasses.replace(args, out=output_path(args.out, args.overwrite, (".rrd", ".png", ".gif", ".mp4")))
    suffix = args.out.suffix.lower()
    if suffix == ".mp4":
        from viz import frames

        frames.video_writer()  # before the episodes are simulated: a missing writer is said at once
    env, traj = {"apf": replay_apf, "demos": replay_demos, "run": replay_run}[args.source](args)
    if suffix == ".rrd":
        out = record.record_rollout(env, traj, args.out)
        print(f"wrote {out}; open it with:\n  rerun {out}")
        return out
    from viz import frames

    out = frames.picture(env, traj, args.out) if suffix == ".png" else frames.animation(env, traj, args.out)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    try:
        args = tyro.cli(Args, prog=f"python -m {__spec__.name}" if __spec__ else None)
        compile_cache.enable()  # mjflock/compile_cache.py: programs compiled once are loaded, not compiled again
        main(args)
    except (ReplayError, ValueError, FileNotFoundError, mjflock.ArenaError) as e:
        raise SystemExit(f"error: {e}") from None
