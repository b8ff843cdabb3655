"""The compiled programs a training run is made of, and the XLA options they are compiled with."""

from __future__ import annotations

import functools
from collections.abc import Callable
from typing import NamedTuple

import jax

from training.core import interact
from training.core.learner import Learner


class ChunkPrograms(NamedTuple):
    """A program's jitted functions, each vmapped over the runs (the leading axis of every TrainState leaf).

    The chunks donate their TrainState (the replay buffers are updated in place); ``steps``,
    ``iterations`` and ``num_episodes`` are static (one compile per value).
    """

    init: Callable  # (keys, switches, forms) -> TrainState
    pretrain: Callable  # (ts, demos, steps) -> (ts, metrics)
    online: Callable  # (ts, demos or None, iterations, total_episodes) -> (ts, metrics)
    evaluate: Callable  # (ts, key, num_episodes, total_episodes) -> results


def chunk_programs(learner: Learner, scheduling: str | None = None, sharding=None,
                   dot_merger: bool = True) -> ChunkPrograms:
    """What training runs, jitted once for the loop and the benchmarks alike.

    ``scheduling``, ``dot_merger``: :class:`training.core.config.XlaConfig`'s; ``sharding``: where ``init`` puts
    the runs.
    """
    opts = compiler_options(scheduling, dot_merger)
    online = functools.partial(interact.online_chunk, learner)
    evaluate = functools.partial(interact.evaluate, learner)
    return ChunkPrograms(
        init=jax.jit(jax.vmap(learner.init), out_shardings=sharding),
        pretrain=jax.jit(jax.vmap(learner.pretrain_chunk, in_axes=(0, None, None)), static_argnums=2,
                         donate_argnums=0, compiler_options=opts),
        online=jax.jit(jax.vmap(online, in_axes=(0, None, None, None)), static_argnums=2,
                       donate_argnums=0, compiler_options=opts),
        evaluate=jax.jit(jax.vmap(evaluate, in_axes=(0, None, None, None)), static_argnums=2,
                         compiler_options=opts),
    )


def compiler_options(scheduling: str | None, dot_merger: bool = True) -> dict | None:
    """``jax.jit``'s compiler options for ``XlaConfig.scheduling`` (None or 'default': XLA's own) and
    ``XlaConfig.dot_merger`` (None: XLA's defaults for both)."""
    opts = {} if scheduling in (None, "default") else {"xla_gpu_command_buffer_scheduling_mode": scheduling}
    if not dot_merger:
        opts["xla_gpu_dot_merger_threshold_mb"] = 0  # XLA merges dots up to this many MB: none
    return opts or None
