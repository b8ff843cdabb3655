"""Checkpoints: a pytree saved as one ``.npz`` (leaf paths as names) plus a JSON sidecar of host state.

Writes go to a temporary file renamed into place, so a run killed mid-write keeps its previous
checkpoint. Loading checks every leaf's name, shape and dtype against a template of the state.
"""

from __future__ import annotations

import json
import os
import zipfile
from pathlib import Path

import jax
import numpy as np

FORMAT = 4
"""Bumped whenever a saved state would mean something else to this code, or train on differently."""
CHANGES = {
    2: "actors see the other agents' positions in agent diameters instead of half-maps (d0584e9)",
    3: "MARLwD's demonstration samples join the TD minibatch instead of a TD loss of their own weight",
    4: "the replay buffer keeps each transition as one row of numbers instead of an array per field",
}
"""What changed at each format: why an older checkpoint is refused."""


class CheckpointError(ValueError):
    """A checkpoint that cannot be used for this run."""


def _named_leaves(tree):
    flat, _ = jax.tree_util.tree_flatten_with_path(tree)
    return [(jax.tree_util.keystr(path), leaf) for path, leaf in flat]


def save(path: str | os.PathLike, tree, meta: dict) -> None:
    """Save ``tree`` (arrays) and ``meta`` (JSON-able host state) atomically at ``path``."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    arrays = {f"a{i}": np.asarray(leaf) for i, (_, leaf) in enumerate(_named_leaves(tree))}
    names = [name for name, _ in _named_leaves(tree)]
    header = json.dumps({"format": FORMAT, "names": names, "meta": meta})
    tmp = path.with_name(path.name + ".tmp")
    with open(tmp, "wb") as f:
        np.savez(f, __header__=np.array(header), **arrays)
        f.flush()
        os.fsync(f.fileno())
    os.replace(tmp, path)


def load(path: str | os.PathLike, template) -> tuple[object, dict]:
    """Load a checkpoint into the structure of ``template``; returns (tree, meta)."""
    path = Path(path)
    if not path.exists():
        raise CheckpointError(f"no checkpoint at {path}: start the run without --resume.")
    try:
        with np.load(path, allow_pickle=False) as z:
            header = json.loads(str(z["__header__"]))
            arrays = [z[f"a{i}"] for i in range(len(header["names"]))]
    except (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError, json.JSONDecodeError) as e:
        raise CheckpointError(
            f"checkpoint {path} is corrupt or truncated ({type(e).__name__}); delete it to restart the run "
            "from scratch, or restore a copy."
        ) from None
    found = header.get("format")
    if found != FORMAT:
        since = "; ".join(why for f, why in CHANGES.items() if not isinstance(found, int) or f > found)
        raise CheckpointError(
            f"checkpoint {path} has format {found}, this mjflock reads {FORMAT} (since then: {since}); "
            "train the run again, or use the mjflock version that wrote it."
        )
    names = [name for name, _ in _named_leaves(template)]
    if header["names"] != names:
        raise CheckpointError(
            f"checkpoint {path} holds a different state layout than this run's config; resume with the "
            "config it was written with (the run folder's config.json)."
        )
    leaves, treedef = jax.tree_util.tree_flatten(template)
    for name, arr, leaf in zip(names, arrays, leaves, strict=True):
        if arr.shape != tuple(leaf.shape) or arr.dtype != leaf.dtype:
            raise CheckpointError(
                f"checkpoint {path}: {name} has shape {arr.shape} {arr.dtype}, the run expects "
                f"{tuple(leaf.shape)} {leaf.dtype}; resume with the config it was written with."
            )
    return jax.tree_util.tree_unflatten(treedef, [jax.numpy.asarray(a) for a in arrays]), header["meta"]
