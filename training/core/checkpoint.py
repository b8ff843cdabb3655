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

FORMAT = 5
"""Bumped whenever a saved state would mean something else to this code, or train on differently."""
CHANGES = {
    2: "actors see the other agents' positions in agent diameters instead of half-maps (d0584e9)",
    3: "MARLwD's demonstration samples join the TD minibatch instead of a TD loss of their own weight",
    4: "the replay buffer keeps each transition as one row of numbers instead of an array per field",
    5: "each run carries its form (input scaling, action head, exploration noise) and its noise process's state",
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


ACTORS_SINCE = 2
"""The oldest format whose trained actors act as this code's do: formats 3 to 5 changed how runs train and
store their state, not what a saved actor means (every actor before format 5 had the Cartesian head and the
fixed input scaling that config.json files of that time imply; :func:`load_part` reads actors back to it)."""


_BROKEN = (zipfile.BadZipFile, KeyError, ValueError, OSError, EOFError, json.JSONDecodeError)
"""What reading a damaged archive raises."""


def _corrupt(path: Path, e: Exception) -> CheckpointError:
    return CheckpointError(f"checkpoint {path} is corrupt or truncated ({type(e).__name__}); delete it to restart "
                           "the run from scratch, or restore a copy.")


def _open(path: Path, oldest: int) -> tuple[dict, object]:
    """The checkpoint's header and its open archive (a context manager), or one clear CheckpointError."""
    if not path.exists():
        raise CheckpointError(f"no checkpoint at {path}: the run has not written one yet.")
    try:
        z = np.load(path, allow_pickle=False)
    except _BROKEN as e:
        raise _corrupt(path, e) from None
    try:
        header = json.loads(str(z["__header__"]))
        names = header["names"]
    except _BROKEN as e:
        z.close()
        raise _corrupt(path, e) from None
    found = header.get("format")
    if not isinstance(found, int) or not oldest <= found <= FORMAT:
        z.close()
        since = "; ".join(why for f, why in CHANGES.items() if not isinstance(found, int) or f > found)
        reads = FORMAT if oldest == FORMAT else f"{oldest} to {FORMAT}"
        raise CheckpointError(
            f"checkpoint {path} has format {found}, this mjflock reads {reads} (since then: {since}); "
            "train the run again, or use the mjflock version that wrote it."
        )
    if not isinstance(names, list):
        z.close()
        raise CheckpointError(f"checkpoint {path} is corrupt (its header lists no leaves); delete it or restore a copy.")
    return header, z


def _read(path: Path, z, names: list[str], wanted: list[str], leaves) -> list:
    """The saved arrays named ``wanted``, checked against the template's ``leaves``."""
    position = {name: i for i, name in enumerate(names)}
    out = []
    for name, leaf in zip(wanted, leaves, strict=True):
        try:
            arr = z[f"a{position[name]}"]
        except _BROKEN as e:
            raise _corrupt(path, e) from None
        if arr.shape != tuple(leaf.shape) or arr.dtype != leaf.dtype:
            raise CheckpointError(
                f"checkpoint {path}: {name} has shape {arr.shape} {arr.dtype}, the run expects "
                f"{tuple(leaf.shape)} {leaf.dtype}; resume with the config it was written with."
            )
        out.append(jax.numpy.asarray(arr))
    return out


def load(path: str | os.PathLike, template) -> tuple[object, dict]:
    """Load a checkpoint into the structure of ``template``; returns (tree, meta)."""
    path = Path(path)
    header, z = _open(path, FORMAT)
    with z:
        names = [name for name, _ in _named_leaves(template)]
        if header["names"] != names:
            raise CheckpointError(
                f"checkpoint {path} holds a different state layout than this run's config; resume with the "
                "config it was written with (the run folder's config.json)."
            )
        leaves, treedef = jax.tree_util.tree_flatten(template)
        return jax.tree_util.tree_unflatten(treedef, _read(path, z, names, names, leaves)), header["meta"]


def load_part(path: str | os.PathLike, template, prefix: str, oldest: int = FORMAT):
    """Only the saved subtree at ``prefix`` (a leaf-name prefix such as ``.nets.actor``), shaped like ``template``.

    Reads nothing else (a run's replay buffers are most of its checkpoint), and takes checkpoints of
    formats ``oldest`` to :data:`FORMAT`: :data:`ACTORS_SINCE` for actors.
    """
    path = Path(path)
    header, z = _open(path, oldest)
    with z:
        wanted = [prefix + name for name, _ in _named_leaves(template)]
        missing = [name for name in wanted if name not in header["names"]]
        if missing:
            raise CheckpointError(f"checkpoint {path} has no {missing[0]}: it was not written by this kind of run.")
        leaves, treedef = jax.tree_util.tree_flatten(template)
        return jax.tree_util.tree_unflatten(treedef, _read(path, z, header["names"], wanted, leaves))
