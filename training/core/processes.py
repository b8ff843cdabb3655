"""A program over several processes (``--shard --distributed``): starting them, what they agree on, who writes.

Every process runs the same loop over one global mesh, so every step that spans processes (a chunk, a gather) must
be taken by all of them, in the same order: the host decisions that could differ between them (a checkpoint due
by the clock, a signal, a deadline) are agreed first (:func:`agree`). Arrays of the runs' state span the processes;
:func:`host` gathers them to numpy on every process. Process 0 alone writes the run folder (:func:`writes`); the
others read it (a resumed checkpoint, the demonstrations), so on several hosts it must be a shared folder.
"""

from __future__ import annotations

import jax
import numpy as np
from jax.experimental import multihost_utils


def initialize(coordinator_address: str | None, num_processes: int | None, process_id: int | None) -> None:
    """``jax.distributed.initialize`` once, before any computation; a failure gets one sentence with the fix.

    With every argument None JAX finds them where a cluster manager sets them (SLURM, Open MPI, Kubernetes);
    on a plain machine give all three.
    """
    if jax.distributed.is_initialized():
        return
    try:
        jax.distributed.initialize(coordinator_address, num_processes, process_id)
    except (RuntimeError, ValueError) as e:
        first = str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__
        raise ValueError(f"--distributed: jax.distributed.initialize failed ({first}); outside a cluster manager "
                         "(SLURM, Open MPI, Kubernetes) give every process --coordinator-address host:port "
                         "--num-processes N --process-id i, and start them before any of them computes.") from None


def writes() -> bool:
    """Whether this process writes the run folder, the progress bars and the tables: process 0 (or the only one)."""
    return jax.process_index() == 0


def _spans_processes(x) -> bool:
    return isinstance(x, jax.Array) and not x.is_fully_addressable


def host(tree):
    """``tree`` as numpy arrays on this process: ``jax.device_get``, or a gather where an array spans processes
    (every process must then call it at the same point)."""
    leaves, treedef = jax.tree.flatten(tree)
    spans = [i for i, x in enumerate(leaves) if _spans_processes(x)]
    out = jax.device_get([x if i not in spans else None for i, x in enumerate(leaves)])
    if spans:  # one gather for them all; a local leaf would be stacked with the other processes' copies
        gathered = multihost_utils.process_allgather([leaves[i] for i in spans], tiled=True)
        for i, x in zip(spans, gathered, strict=True):
            out[i] = np.asarray(x)
    return jax.tree.unflatten(treedef, out)


def agree(flag: bool) -> bool:
    """Whether ``flag`` holds on any process (every process must call it at the same point); one process: ``flag``."""
    if jax.process_count() == 1:
        return bool(flag)
    return bool(np.any(multihost_utils.process_allgather(np.array([bool(flag)]))))


def barrier(name: str) -> None:
    """Wait until every process has come here (one process: return)."""
    if jax.process_count() > 1:
        multihost_utils.sync_global_devices(name)
