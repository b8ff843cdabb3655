"""mjflock: a MuJoCo/MJX benchmark for multi-agent flocking control.

>>> import jax, mjflock
>>> env = mjflock.make("flocking")
>>> state = env.reset(jax.random.PRNGKey(0))
>>> state, out = env.step(state, jax.numpy.zeros((env.num_agents, 2)))
"""

from __future__ import annotations

import contextlib
import io
import os
import re
import sys
from collections.abc import Callable, Sequence


def _import_mjx_quietly() -> None:
    """Import ``mujoco.mjx`` without the two "Failed to import warp: No module named 'warp'" lines it prints.

    MJX prints them on stdout whenever its optional warp-lang backend is not installed; mjflock runs
    MJX's JAX implementation, which needs no warp, so they only cluttered every command's
    output. Any other line the import prints (a broken warp install, say) is passed on.
    """
    if "mujoco.mjx" in sys.modules:
        return
    captured = io.StringIO()
    try:
        with contextlib.redirect_stdout(captured):
            import mujoco.mjx  # noqa: F401
    finally:
        sys.stdout.write("".join(line for line in captured.getvalue().splitlines(True)
                                 if not re.fullmatch(r"Failed to import (mujoco_)?warp: No module named 'warp'\n?", line)))


_import_mjx_quietly()

from mjflock.arena import ASSETS, Arena, ArenaError, load_arena  # noqa: E402
from mjflock.env import FlockEnv, Params, State, Step  # noqa: E402

__version__ = "0.1.0"
__all__ = ["ASSETS", "Arena", "ArenaError", "FlockEnv", "Params", "State", "Step", "load_arena", "make",
           "register", "registered", "__version__"]

_REGISTRY: dict[str, str | os.PathLike | Callable[[], str]] = {}


def register(name: str, path_or_builder: str | os.PathLike | Callable[[], str], *, overwrite: bool = False) -> None:
    """Name an arena once and use the name everywhere (``make(name)``, every CLI's ``--arena``).

    ``path_or_builder`` is a path to an MJCF file, or a function returning MJCF text (or a path).
    """
    if not name or not isinstance(name, str):
        raise ValueError("register: the arena name must be a non-empty string.")
    if name in _REGISTRY and not overwrite:
        raise ValueError(f"register: an arena named '{name}' is already registered; pass overwrite=True to replace it.")
    if (ASSETS / f"{name}.xml").exists() and not overwrite:
        raise ValueError(f"register: '{name}' is a shipped arena (assets/{name}.xml); choose another name, or pass "
                         "overwrite=True to hide it.")
    if not callable(path_or_builder) and not os.path.exists(path_or_builder):
        raise ArenaError(f"register: no MJCF file at '{path_or_builder}'.")
    _REGISTRY[name] = path_or_builder


def registered() -> dict[str, str]:
    """Every arena name that ``make`` accepts: the ones shipped in ``assets/`` and the registered ones."""
    names = {p.stem: str(p) for p in sorted(ASSETS.glob("*.xml"))}
    for name, src in _REGISTRY.items():
        names[name] = f"<builder {getattr(src, '__name__', src)}>" if callable(src) else str(src)
    return names


def resolve_arena(arena: str | os.PathLike | Arena) -> Arena:
    """An :class:`Arena` from a registered name, a shipped name, a path, MJCF text, or an Arena."""
    if isinstance(arena, Arena):
        return arena
    src = _REGISTRY.get(str(arena), arena)
    if callable(src):
        src = src()
    return load_arena(src)


def arena_members(arena) -> list | None:
    """The members of an arena set as ``make`` reads it (a list or tuple of arenas, or a string of names and paths
    joined by commas), or None for one arena."""
    if isinstance(arena, (list, tuple)):
        return list(arena)
    if isinstance(arena, str) and "," in arena and not arena.lstrip().startswith("<") and not os.path.exists(arena):
        return [part.strip() for part in arena.split(",")]
    return None


def make(arena: str | os.PathLike | Arena | Sequence = "flocking", params: Params | None = None) -> FlockEnv:
    """Build the environment for an arena: ``"flocking"`` (the paper's), another name, or a path; or for a set of
    arenas whose episodes each play one of them (a list, or names and paths joined by commas:
    :class:`mjflock.arena_set.ArenaSetEnv`)."""
    members = arena_members(arena)
    if members is not None:
        from mjflock.arena_set import ArenaSetEnv

        if any(not str(m) for m in members):
            raise ArenaError(f"make: an empty name in the arena set {arena!r}; join names and paths by single commas.")
        return ArenaSetEnv([resolve_arena(m) for m in members], params)
    return FlockEnv(resolve_arena(arena), params)
