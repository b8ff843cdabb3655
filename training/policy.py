"""Trained actors from a run folder, as plain policy functions (for replay, evaluation, other tools)."""

from __future__ import annotations

from pathlib import Path

import jax
import jax.numpy as jnp

import mjflock
from training.core import checkpoint
from training.core.config import config_from_json, program_runs, stacked_forms
from training.core.learner import Learner
from training.core.runfolder import check_arena, read_config, run_arena


def load_policy(run_dir, seed: int = 0, variant: str | None = None):
    """``(env, policy_fn)`` for the run of ``seed`` (and ``variant``, default the folder's first) in a run folder.

    ``variant`` is a run's label, as metrics.jsonl writes it: ``pwd``, or ``pwd[input_scaling=none]`` for a
    ``--sweep`` entry.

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
    runs = program_runs(cfg)
    labels = [(r.label, r.seed) for r in runs]
    variant = runs[0].label if variant is None else variant
    if (variant, seed) not in labels:
        raise ValueError(f"{run_dir} holds runs {labels}, not variant {variant!r} with seed {seed}.")
    env = mjflock.make(run_arena(run_dir, record))
    check_arena(run_dir, env)
    learner = Learner(env, cfg.learner)
    from training.variants import stacked

    switches = stacked([r.variant for r in runs])
    forms = stacked_forms(runs)
    keys = jax.vmap(jax.random.PRNGKey)(jnp.arange(len(runs)))
    # Only the actors are read: the rest of a checkpoint is mostly replay buffers (120 MB per run at the
    # paper's size), and checkpoints of older formats whose actors mean what ours do are taken too.
    template = jax.eval_shape(jax.vmap(learner.init), keys, switches, forms).nets.actor
    actors = checkpoint.load_part(run_dir / "checkpoints" / "state.npz", template, ".nets.actor",
                                  oldest=checkpoint.ACTORS_SINCE)
    index = labels.index((variant, seed))
    actor, form = jax.tree.map(lambda x: x[index], (actors, forms))
    return env, jax.jit(learner.policy_fn(actor, form))
