"""The compiled programs a training run is made of, and the XLA options they are compiled with."""

from __future__ import annotations

import functools
import threading
from collections.abc import Callable, Sequence
from typing import Any, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from training.core import interact
from training.core.learner import Learner


class ChunkPrograms(NamedTuple):
    """A program's jitted functions, each vmapped over the runs (the leading axis of every TrainState leaf).

    The chunks donate their TrainState (the replay buffers are updated in place); ``steps``,
    ``iterations`` and ``num_episodes`` are static (one compile per value).
    """

    init: Callable  # (keys, switches, forms) -> TrainState
    pretrain: Callable  # (ts, demos, steps, runs=None) -> (ts, metrics); runs: the indices that pretrain
    online: Callable  # (ts, demos or None, iterations, total_episodes) -> (ts, metrics)
    evaluate: Callable  # (ts, key, num_episodes, total_episodes) -> results
    ahead: dict  # the programs compiled ahead (:func:`ahead`), by name and call: runs of one program share them


def chunk_programs(learner: Learner, scheduling: str | None = None, sharding=None,
                   dot_merger: bool = True) -> ChunkPrograms:
    """What training runs, jitted once for the loop and the benchmarks alike.

    ``scheduling``, ``dot_merger``: :class:`training.core.config.XlaConfig`'s; ``sharding``: where ``init`` puts
    the runs.
    """
    opts = compiler_options(scheduling, dot_merger)
    once = RUN_ONCE if jax.default_backend() == "cpu" else None
    online = functools.partial(interact.online_chunk, learner)
    evaluate = functools.partial(interact.evaluate, learner)
    return ChunkPrograms(
        init=jax.jit(jax.vmap(learner.init), out_shardings=sharding, compiler_options=once),
        pretrain=jax.jit(functools.partial(pretrain_runs, learner), static_argnums=(2, 3), donate_argnums=0,
                         compiler_options=opts),
        online=jax.jit(jax.vmap(online, in_axes=(0, None, None, None)), static_argnums=2,
                       donate_argnums=0, compiler_options=opts),
        evaluate=jax.jit(jax.vmap(evaluate, in_axes=(0, None, None, None)), static_argnums=2,
                         compiler_options=opts),
        ahead={},
    )


RUN_ONCE = {"xla_backend_optimization_level": 0}
"""The CPU's XLA options for ``init``, which runs once per program: without LLVM's optimisations its compile (the
first layouts' draw and rangefinder readings, for every run) takes a third of the time (27 s -> 6 s for the seven
methods of the smoke preset on a 2-core CPU), and what it computes differs from the optimised program's in the last
bits only."""


def pretrain_runs(learner: Learner, ts, demos, steps: int, runs: tuple[int, ...] | None = None):
    """``learner.pretrain_chunk`` for the runs at the (static) indices ``runs`` only, every run where None.

    A program that trains MADDPG beside PwD-MARL would otherwise compute every pretraining update for its MADDPG
    runs too and drop it (``Switches.pretrain`` selects, it does not skip). The runs that do not pretrain keep
    their state untouched, their random key included, as in a program of their method alone; their metrics are
    zeros (the loop writes no pretraining row for them). The leaves the chunk does not change (the replay
    buffers, the envs) are gathered for the vmap's shapes and never read: XLA drops those gathers.
    """
    chunk = jax.vmap(learner.pretrain_chunk, in_axes=(0, None, None))
    if runs is None:
        return chunk(ts, demos, steps)
    idx = np.asarray(runs)
    n = ts.key.shape[0]
    part, metrics = chunk(jax.tree.map(lambda x: x[idx], ts), demos, steps)
    put = lambda full, new: full.at[idx].set(new)  # noqa: E731
    ts = ts.replace(key=put(ts.key, part.key), nets=jax.tree.map(put, ts.nets, part.nets),
                    pretrain_steps=put(ts.pretrain_steps, part.pretrain_steps))
    return ts, jax.tree.map(lambda m: put(jnp.zeros((n, *m.shape[1:]), m.dtype), m), metrics)


def compiler_options(scheduling: str | None, dot_merger: bool = True) -> dict | None:
    """``jax.jit``'s compiler options for ``XlaConfig.scheduling`` (None or 'default': XLA's own) and
    ``XlaConfig.dot_merger`` (None: XLA's defaults for both)."""
    opts = {} if scheduling in (None, "default") else {"xla_gpu_command_buffer_scheduling_mode": scheduling}
    if not dot_merger:
        opts["xla_gpu_dot_merger_threshold_mb"] = 0  # XLA merges dots up to this many MB: none
    return opts or None


def _spec(x):
    """What a compile needs of an argument leaf: an array's shape, dtype, weak type and placement; a Python
    scalar as it is (JAX abstracts it as a call would)."""
    if isinstance(x, jax.Array):
        return jax.ShapeDtypeStruct(x.shape, x.dtype, sharding=x.sharding, weak_type=x.weak_type)
    return x


def _signature(x):
    if isinstance(x, jax.Array):
        return ("array", x.shape, x.dtype, x.weak_type, x.sharding)
    return (type(x),)


def call_key(args: Sequence[Any], static_argnums: Sequence[int]) -> tuple:
    """What decides which executable a jitted function runs for ``args``: the static values, the tree of the
    others and their leaves' shapes, dtypes, weak types and placement (a Python scalar: its type)."""
    dynamic = [a for i, a in enumerate(args) if i not in static_argnums]
    leaves, tree = jax.tree.flatten(dynamic)
    return tuple(args[i] for i in static_argnums), tree, tuple(_signature(x) for x in leaves)


class Ahead:
    """``jitted`` compiled in a background thread for the arguments of a call to come, while the caller works on.

    The loop starts its online and evaluation programs compiling when pretraining starts: on a GPU the compile
    uses host cores the device's work leaves idle, on a CPU the cores pretraining leaves idle (its small matrix
    products keep a 2-core CPU at about 1.3 cores). ``args`` are the call's arguments (arrays are read for their
    shapes, dtypes and placement only, before this returns, so the caller may donate them); ``static_argnums``
    the jitted function's. A call whose arguments match them (the same static values, arrays of the same shapes,
    dtypes, weak types and placement) runs that executable: the program ``jitted`` would compile for it, so the
    same numbers. Any other call, or every call if the background compile failed, goes to ``jitted`` itself,
    which compiles (and raises) as it always did. ``hits`` counts the calls the executable ran.
    """

    def __init__(self, jitted: Callable, args: Sequence[Any], static_argnums: Sequence[int] = ()):
        self.jitted, self.static = jitted, tuple(static_argnums)
        self.key = call_key(args, self.static)
        specs = [a if i in self.static else jax.tree.map(_spec, a) for i, a in enumerate(args)]
        self._compiled, self.error, self.hits = None, None, 0
        self._thread = threading.Thread(target=self._compile, args=(specs,), name="mjflock-compile", daemon=True)
        self._thread.start()

    def _compile(self, specs):
        try:
            self._compiled = self.jitted.lower(*specs).compile()
        except Exception as e:  # noqa: BLE001 -- the call goes to ``jitted``, which raises it where it belongs
            self.error = e

    def wait(self) -> None:
        self._thread.join()

    def __call__(self, *args):
        self.wait()
        if self._compiled is not None and call_key(args, self.static) == self.key:
            self.hits += 1
            return self._compiled(*(a for i, a in enumerate(args) if i not in self.static))
        return self.jitted(*args)


def ahead(programs: ChunkPrograms, name: str, args: Sequence[Any], static_argnums: Sequence[int]) -> Ahead:
    """``programs.<name>`` compiling ahead for ``args`` (:class:`Ahead`), once per program and call: a second run
    of the same program (``Program.with_changes``) finds it compiled."""
    jitted = getattr(programs, name)
    key = (name, jitted, call_key(args, tuple(static_argnums)))  # the function too: ``_replace`` may swap it
    if key not in programs.ahead:
        programs.ahead[key] = Ahead(jitted, args, static_argnums)
    return programs.ahead[key]
