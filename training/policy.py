"""Trained actors from a run folder, as plain policy functions (for replay, evaluation, other tools)."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

import mjflock
from training.core import checkpoint
from training.core.learner import Learner
from training.core.runfolder import read_config
from training.core.runner import check_arena, config_from_json, run_arena


def load_policy(run_dir, seed: int = 0, variant: str | None = None):
    """``(env, policy_fn)`` for the run of ``seed`` (and ``variant``, default the folder's first) in a run folder.

    ``policy_fn(obs (..., n, obs_size)) -> action (..., n, 2)`` is the noise-free actor of the latest
    checkpoint, jitted (one compile per observation shape). Refuses a folder without config.json or
    checkpoint, a seed it does not hold, or an arena file changed since the run was trained.
    """
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.json); pass the folder training wrote.")
    record = read_config(run_dir)
    cfg = config_from_json(record, str(path))
    runs = [(v, cfg.seed + s) for v in cfg.variants for s in range(cfg.num_seeds)]
    variant = cfg.variants[0] if variant is None else variant
    if (variant, seed) not in runs:
        raise ValueError(f"{run_dir} holds runs {runs}, not variant {variant!r} with seed {seed}.")
    env = mjflock.make(run_arena(run_dir, record))
    check_arena(run_dir, env)
    learner = Learner(env, cfg.learner)
    from training.variants import stacked

    switches = stacked([v for v, _ in runs])
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(len(runs)))
    # Only the actors are read: the rest of a checkpoint is mostly replay buffers (120 MB per run at the
    # paper's size), and checkpoints of older formats whose actors mean what ours do are taken too.
    template = jax.eval_shape(jax.vmap(learner.init), keys, switches).nets.actor
    actors = checkpoint.load_part(run_dir / "checkpoints" / "state.npz", template, ".nets.actor",
                                  oldest=checkpoint.ACTORS_SINCE)
    actor = jax.tree.map(lambda x: x[runs.index((variant, seed))], actors)
    return env, jax.jit(learner.policy_fn(actor))
