"""Demonstration datasets: episodes of the APF controller (``training/apf.py``) saved as ``.npz``.

Make one (a progress bar while it runs, a one-line summary at the end)::

    python -m training.demos --arena flocking --setting standard --episodes 3000 --seed 0

which writes ``data/demos/flocking-standard-3000-s0-<sha>.npz`` (relative to the working directory; ``<sha>``
is the first 8 hex digits of the arena file's sha256, so an edited arena gets a file of its own) and
refuses to replace an existing file unless ``--overwrite``. Training calls :func:`ensure_demos`
(load the file if it is there and fits, else make it) or :func:`load_demos`. The 3,000 episodes take
about 37 s of generation, compile included, and 53 s for the whole command, on the 2-core CPU while
it was shared and busy (2026-12-14; ``benchmarks/demos_throughput.md``); the file is 44 MiB.

File format (version 1): a plain ``.npz`` that ``numpy.load(path, allow_pickle=False)`` opens.
Transitions are stored episode after episode, each episode's steps in order; T is the number of
transitions, E of episodes, n of agents.

=================== ================== =================================================================
array               shape, dtype       meaning
=================== ================== =================================================================
``obs``             (T, n, obs), f32   every agent's observation before the step
``action``          (T, n, 2), f32     the action applied, in [-1, 1] (env convention)
``reward``          (T, n), f32        every agent's reward for the step
``next_obs``        (T, n, obs), f32   every agent's observation after the step
``terminated``      (T,), bool         success or collision at this step: do not bootstrap
``truncated``       (T,), bool         the step limit at this step, not terminated: bootstrap
``episode``         (T,), int32        index of the step's episode, 0 .. E-1
``episode_start``   (E,), int64        index of each episode's first transition
``episode_length``  (E,), int32        number of transitions of each episode
``episode_success`` (E,), bool         whether the episode ended in success
``metadata``        (), unicode        JSON: ``format_version``, ``arena`` (``name``, ``path``,
                                       ``sha256``), ``num_agents``, ``obs_size``, ``action_size``,
                                       ``params`` (env Params values), ``controller`` (``name`` "apf",
                                       ``setting``, ``gains``), ``seed``, ``num_episodes``,
                                       ``num_transitions``, ``success_rate``, ``mjflock_version``,
                                       ``created`` (UTC, ISO 8601)
=================== ================== =================================================================

Episode ``e`` starts from ``env.reset(jax.random.split(jax.random.PRNGKey(seed), E)[e])``.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import hashlib
import json
import os
import sys
import tempfile
import time
import zipfile
from pathlib import Path

import jax
import numpy as np
import tyro
from tqdm import tqdm

import mjflock
from mjflock import compile_cache
from training import apf
from training.core.config import check_env

FORMAT_VERSION = 1
DEMO_DIR = Path("data") / "demos"

_STEP_ARRAYS = {"obs": np.float32, "action": np.float32, "reward": np.float32, "next_obs": np.float32,
                "terminated": np.bool_, "truncated": np.bool_, "episode": np.int32}
_EPISODE_ARRAYS = {"episode_start": np.int64, "episode_length": np.int32, "episode_success": np.bool_}


class DemoError(ValueError):
    """A demonstration file that cannot be used: missing, unreadable, incomplete, or made for another env."""


@dataclasses.dataclass(frozen=True)
class Demos:
    """A demonstration dataset in memory: the file's arrays (see the module docstring) and its metadata."""

    obs: np.ndarray
    action: np.ndarray
    reward: np.ndarray
    next_obs: np.ndarray
    terminated: np.ndarray
    truncated: np.ndarray
    episode: np.ndarray
    episode_start: np.ndarray
    episode_length: np.ndarray
    episode_success: np.ndarray
    metadata: dict

    @property
    def num_transitions(self) -> int:
        return int(self.obs.shape[0])

    @property
    def num_episodes(self) -> int:
        return int(self.episode_start.shape[0])

    @property
    def success_rate(self) -> float:
        return float(np.mean(self.episode_success))

    def buffer(self):
        """The transitions as a full, read-only replay buffer (``training.core.buffer``) on the device."""
        from training.core import buffer as rb

        return rb.from_arrays(rb.Transition(*(jax.numpy.asarray(getattr(self, f)) for f in
                                              ("obs", "action", "reward", "next_obs", "terminated", "truncated"))))

    def arrays(self) -> dict[str, np.ndarray]:
        """Every array by its file name (metadata excluded)."""
        return {name: getattr(self, name) for name in (*_STEP_ARRAYS, *_EPISODE_ARRAYS)}


def default_path(arena: mjflock.Arena, setting: str, episodes: int, seed: int,
                 params: mjflock.Params | None = None) -> Path:
    """``data/demos/{arena}-{setting}-{episodes}-s{seed}-{sha}.npz``, relative to the working directory.

    ``sha``: the first 8 hex digits of the arena's sha256, so that an edited arena, or another file of the
    same name, gets demonstrations of its own instead of a refusal of the first one's. ``params`` other than
    the paper's (``--env.*``) add ``-t{hash}``, 8 hex digits of their values, for the same reason.
    """
    task = ""
    if params is not None and _params_dict(params) != _params_dict(mjflock.Params()):
        task = "-t" + hashlib.sha256(json.dumps(_params_dict(params), sort_keys=True).encode()).hexdigest()[:8]
    return DEMO_DIR / f"{arena.name}-{setting}-{episodes}-s{seed}-{arena.sha256[:8]}{task}.npz"


def _params_dict(params: mjflock.Params) -> dict[str, float | int]:
    out = {}
    for f in dataclasses.fields(params):
        v = np.asarray(getattr(params, f.name)).item()
        out[f.name] = v
    return out


def generate_demos(env: mjflock.FlockEnv, setting: str = "standard", episodes: int = 3000, seed: int = 0,
                   params: mjflock.Params | None = None, *, chunk_size: int = 500, verbose: bool = True) -> Demos:
    """Run ``episodes`` fresh APF episodes (setting from :data:`training.apf.PRESETS`) and collect them.

    With ``verbose`` a progress bar moves on stderr (one step per chunk of ``chunk_size`` episodes run
    in parallel) and a one-line summary is printed at the end.
    """
    config = apf.preset(setting)
    if int(episodes) < 1:
        raise ValueError(f"generate_demos: episodes must be at least 1 (got {episodes}).")
    params = env.default_params if params is None else params
    policy_fn, policy_params = apf.apf_policy(env, config)
    t0 = time.perf_counter()
    with tqdm(total=episodes, desc=f"APF '{setting}' demos", unit="ep", file=sys.stderr, disable=not verbose,
              dynamic_ncols=True) as bar:
        ep = apf.rollout_episodes(env, policy_fn, jax.random.PRNGKey(seed), episodes, params, trajectories=True,
                                  policy_params=policy_params, chunk_size=chunk_size, progress=bar.update)
    valid = ep["valid"]
    length = valid.sum(axis=1).astype(np.int32)
    start = np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int64)
    steps = {name: ep[name][valid].astype(dtype) for name, dtype in _STEP_ARRAYS.items() if name != "episode"}
    steps["episode"] = np.repeat(np.arange(episodes, dtype=np.int32), length)
    success = ep["success"].astype(bool)
    arena = env.arena
    metadata = {
        "format_version": FORMAT_VERSION,
        "arena": {"name": arena.name, "path": arena.path, "sha256": arena.sha256},
        "num_agents": env.num_agents, "obs_size": env.obs_size, "action_size": env.action_size,
        "params": _params_dict(params),
        "controller": {"name": "apf", "setting": setting, "gains": config.asdict()},
        "seed": int(seed), "num_episodes": int(episodes), "num_transitions": int(length.sum()),
        "success_rate": float(success.mean()), "mjflock_version": mjflock.__version__,
        "created": datetime.datetime.now(datetime.UTC).isoformat(timespec="seconds"),
    }
    demos = Demos(**steps, episode_start=start, episode_length=length, episode_success=success, metadata=metadata)
    if verbose:
        print(f"APF '{setting}' demos: {demos.num_episodes} episodes, {demos.num_transitions} transitions, "
              f"success rate {demos.success_rate:.3f}, {time.perf_counter() - t0:.1f} s")
    return demos


def save_demos(demos: Demos, path: str | os.PathLike, *, overwrite: bool = False) -> Path:
    """Write ``demos`` to ``path`` (a temp file renamed into place); an existing file needs ``overwrite``."""
    path = Path(path)
    if path.exists() and not overwrite:
        raise FileExistsError(f"demonstration file {path} already exists; pass --overwrite (overwrite=True) "
                              "to replace it or choose another --out.")
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "wb") as f:
            np.savez(f, **demos.arrays(), metadata=np.array(json.dumps(demos.metadata)))
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes it 0600: give it the mode a plain open() would
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


_MAKE = "make it with `python -m training.demos`"


@contextlib.contextmanager
def _archive(path: Path):
    """``np.load(path)`` of a demonstration file, opened: a missing file, one that is no .npz archive, or an
    archive with none of a demonstration file's members is refused, and an error while reading it (in the
    ``with`` body too) becomes one DemoError."""
    if not path.is_file():
        raise DemoError(f"no demonstration file at {path}; {_MAKE}.")
    if not zipfile.is_zipfile(path):  # numpy would blame pickled data for any file that is not an archive
        raise DemoError(f"{path} is not a demonstration file (not an .npz archive, or a truncated one); pass the path "
                        f"of one, or if it was one, delete it and {_MAKE} again.")
    try:
        with np.load(path, allow_pickle=False) as f:
            if {"obs", "metadata"}.isdisjoint(f.files):  # another kind of .npz
                raise DemoError(f"{path} is an .npz archive but not a demonstration file (no 'obs' or 'metadata' in "
                                "it; a training checkpoint, say); pass a file made by python -m training.demos.")
            yield f
    except DemoError:
        raise
    except (OSError, ValueError, TypeError, EOFError, zipfile.BadZipFile, KeyError) as e:
        raise DemoError(f"demonstration file {path} cannot be read as one ({type(e).__name__}: {e}): it is not a "
                        f"file of `python -m training.demos`, or it is truncated; if it is ours, delete it and {_MAKE} "
                        "again.") from None


def read_metadata(path: str | os.PathLike) -> dict:
    """A demonstration file's metadata (its arena, setting, counts) without its arrays; DemoError as :func:`load_demos`."""
    with _archive(Path(path)) as f:
        return json.loads(str(f["metadata"][()]))


def load_demos(path: str | os.PathLike, env: mjflock.FlockEnv, params: mjflock.Params | None = None) -> Demos:
    """Read a demonstration file and check that it fits ``env`` (and ``params``, default the env's).

    Raises :class:`DemoError` with one sentence when the file is missing, truncated or corrupt, lacks an
    array, has inconsistent shapes, or was made for another arena, agent count, observation size or Params.
    """
    path = Path(path)
    with _archive(path) as f:
        missing = [k for k in (*_STEP_ARRAYS, *_EPISODE_ARRAYS, "metadata") if k not in f.files]
        if missing:
            raise DemoError(f"demonstration file {path} lacks array '{missing[0]}'; it is incomplete: {_MAKE} again.")
        arrays = {k: f[k] for k in (*_STEP_ARRAYS, *_EPISODE_ARRAYS)}
        broken = [k for k, a in arrays.items() if not isinstance(a, np.ndarray)]
        if broken:
            raise ValueError(f"member '{broken[0]}' is not a numpy array")
        metadata = json.loads(str(f["metadata"][()]))

    def refuse(problem: str, fix: str = f"{_MAKE} for this env") -> DemoError:
        return DemoError(f"demonstration file {path} {problem}; {fix}.")

    if not isinstance(metadata, dict) or metadata.get("format_version") != FORMAT_VERSION:
        version = metadata.get("format_version") if isinstance(metadata, dict) else None
        raise refuse(f"has format version {version}, this mjflock reads version {FORMAT_VERSION}", _MAKE + " again")
    sha = metadata.get("arena", {}).get("sha256")
    if sha != env.arena.sha256:
        raise refuse(f"was made on another arena (sha256 {str(sha)[:12]}..., this env's arena "
                     f"'{env.arena.name}' has {env.arena.sha256[:12]}...)")
    n, obs_size = env.num_agents, env.obs_size
    expect = {"obs": (n, obs_size), "action": (n, env.action_size), "reward": (n,), "next_obs": (n, obs_size),
              "terminated": (), "truncated": (), "episode": ()}
    for name, tail in expect.items():
        a = arrays[name]
        if a.ndim != 1 + len(tail) or a.shape[1:] != tail:
            raise refuse(f"has '{name}' of shape {a.shape}, expected (T, {', '.join(map(str, tail))}) for "
                         f"{n} agents and observations of size {obs_size}".replace(", )", ")"))
        if a.dtype != _STEP_ARRAYS[name]:
            raise refuse(f"has '{name}' of dtype {a.dtype}, expected {np.dtype(_STEP_ARRAYS[name])}", _MAKE + " again")
    num_t = arrays["obs"].shape[0]
    if any(arrays[k].shape[0] != num_t for k in _STEP_ARRAYS):
        raise refuse("has per-step arrays of different lengths", _MAKE + " again")
    num_e = arrays["episode_start"].shape[0]
    if any(arrays[k].shape != (num_e,) or arrays[k].dtype != d for k, d in _EPISODE_ARRAYS.items()):
        raise refuse("has per-episode arrays of different lengths or dtypes", _MAKE + " again")
    length, start = arrays["episode_length"], arrays["episode_start"]
    if (num_e == 0 or np.any(length < 1) or int(length.sum()) != num_t
            or np.any(start != np.concatenate([[0], np.cumsum(length)[:-1]]))
            or np.any(arrays["episode"] != np.repeat(np.arange(num_e), length))):
        raise refuse("has episode indices that do not add up to its transitions", _MAKE + " again")
    if metadata.get("num_transitions") != num_t or metadata.get("num_episodes") != num_e:
        raise refuse("has metadata counts that disagree with its arrays", _MAKE + " again")
    floats = [k for k in ("obs", "action", "reward", "next_obs") if not np.all(np.isfinite(arrays[k]))]
    if floats:
        raise refuse(f"has values in '{floats[0]}' that are not finite (NaN or infinity): it is corrupt",
                     _MAKE + " again")
    want = _params_dict(env.default_params if params is None else params)
    got = metadata.get("params", {})
    for name, value in want.items():
        if name not in got or not np.isclose(got[name], value, rtol=1e-6, atol=0):
            raise refuse(f"was made with Params.{name} = {got.get(name)}, this env uses {value}")
    return Demos(**arrays, metadata=metadata)


def demo_buffer(env: mjflock.FlockEnv, protocol):
    """The demonstration buffer a training program with ``protocol`` (``training.core.config.Protocol``) learns from:
    :func:`ensure_demos` of its setting, episodes, seed and path."""
    p = protocol
    return ensure_demos(env, setting=p.demo_setting, episodes=p.demo_episodes, seed=p.demo_seed,
                        path=p.demo_path).buffer()


def ensure_demos(env: mjflock.FlockEnv, setting: str = "standard", episodes: int = 3000, seed: int = 0,
                 path: str | os.PathLike | None = None, params: mjflock.Params | None = None) -> Demos:
    """Load the demonstrations at ``path`` if they are there and fit, else make and save them.

    ``path`` defaults to :func:`default_path`. A file that is there but was made for another env or
    with another setting, number of episodes or seed is refused (:class:`DemoError`), never replaced.
    """
    params = env.default_params if params is None else params
    path = Path(path) if path is not None else default_path(env.arena, setting, episodes, seed, params)
    if path.exists():
        demos = load_demos(path, env, params)
        m = demos.metadata
        asked = {"setting": setting, "num_episodes": int(episodes), "seed": int(seed)}
        found = {"setting": m["controller"].get("setting"), "num_episodes": m["num_episodes"], "seed": m["seed"]}
        if asked != found:
            raise DemoError(f"demonstration file {path} holds {found}, not the requested {asked}; pass another "
                            "path or delete the file to make it anew.")
        return demos
    demos = generate_demos(env, setting, episodes, seed, params)
    save_demos(demos, path)
    return demos


@dataclasses.dataclass(frozen=True)
class Args:
    """Make a demonstration dataset with the APF controller."""

    arena: str = "flocking"
    """Arena: a registered or shipped name, or a path to an MJCF file."""
    setting: str = "standard"
    """APF setting, a key of training.apf.PRESETS: 'standard' (paper: success 0.803) or 'worse' (0.724)."""
    episodes: int = 3000
    """Number of episodes to record."""
    seed: int = 0
    """Seed of the episodes' layouts (episode e resets from split(PRNGKey(seed), episodes)[e])."""
    out: str | None = None
    """Output .npz; default data/demos/{arena}-{setting}-{episodes}-s{seed}-{sha}.npz (sha: the arena file's, 8 digits)."""
    overwrite: bool = False
    """Replace an existing output file."""
    chunk_size: int = 500
    """Episodes run in parallel at a time (the progress bar moves once per chunk)."""
    env: mjflock.Params = mjflock.Params()
    """The task (``--env.*``, as the training commands take it): demonstrations for a run with other task
    numbers must be made with the same ones."""


def main(args: Args) -> Path:
    """Generate and save the dataset ``args`` describes; returns its path."""
    apf.preset(args.setting)
    env = mjflock.make(args.arena, check_env(args.env))
    out = Path(args.out) if args.out else default_path(env.arena, args.setting, args.episodes, args.seed, args.env)
    if out.exists() and not args.overwrite:
        raise FileExistsError(f"demonstration file {out} already exists; pass --overwrite to replace it or "
                              "choose another --out.")
    demos = generate_demos(env, args.setting, args.episodes, args.seed, chunk_size=args.chunk_size)
    save_demos(demos, out, overwrite=args.overwrite)
    print(f"wrote {out}")
    return out


if __name__ == "__main__":
    try:
        args = tyro.cli(Args, prog=f"python -m {__spec__.name}" if __spec__ else None)
        compile_cache.enable()  # mjflock/compile_cache.py: programs compiled once are loaded, not compiled again
        main(args)
    except (FileExistsError, ValueError) as e:
        sys.exit(f"error: {e}")
