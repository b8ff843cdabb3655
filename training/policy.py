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


class Policies:
    """Every run's noise-free actors of a run folder's latest checkpoint (:func:`load_policies`).

    ``act(params, obs)`` with ``params = policies.params(i)`` is run ``i``'s policy: one compiled function serves
    every run (the weights are an argument, not constants)."""

    def __init__(self, run_dir: Path, env, learner, labels, actors, forms):
        self.run_dir, self.env, self.learner, self.labels = run_dir, env, learner, labels
        self._actors, self._forms = actors, forms

    def params(self, index: int):
        return jax.tree.map(lambda x: x[index], (self._actors, self._forms))

    def act(self, params, obs):
        actor, form = params
        return self.learner.act(actor, obs, form)


def load_policies(run_dir) -> Policies:
    """The actors of every run of a run folder (see :class:`Policies`); ``labels`` are ``(variant label, seed)``.

    Refuses a folder without config.json or checkpoint, or an arena file changed since the run was trained."""
    run_dir = Path(run_dir)
    path = run_dir / "config.json"
    if not path.exists():
        raise FileNotFoundError(f"{run_dir} is not a run folder (no config.json); pass the folder training wrote.")
    record = read_config(run_dir)
    cfg = config_from_json(record, str(path))
    runs = program_runs(cfg)
    env = mjflock.make(run_arena(run_dir, record), cfg.env)  # the task it was trained on (--env.*)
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
    return Policies(run_dir, env, learner, [(r.label, r.seed) for r in runs], actors, forms)


def load_policy(run_dir, seed: int = 0, variant: str | None = None):
    """``(env, policy_fn)`` for the run of ``seed`` (and ``variant``, default the folder's first) in a run folder.

    ``variant`` is a run's label, as metrics.jsonl writes it: ``pwd``, or ``pwd[input_scaling=none]`` for a
    ``--sweep`` entry.

    ``policy_fn(obs (..., n, obs_size)) -> action (..., n, 2)`` is the noise-free actor of the latest
    checkpoint, jitted (one compile per observation shape). Refuses a folder without config.json or
    checkpoint, a seed it does not hold, or an arena file changed since the run was trained.
    """
    policies = load_policies(run_dir)
    variant = policies.labels[0][0] if variant is None else variant
    if (variant, seed) not in policies.labels:
        raise ValueError(f"{run_dir} holds runs {policies.labels}, not variant {variant!r} with seed {seed}.")
    params = policies.params(policies.labels.index((variant, seed)))
    return policies.env, jax.jit(lambda obs: policies.act(params, obs))
