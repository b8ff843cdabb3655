"""JAX's persistent compilation cache, which mjflock's commands turn on by default.

A training program compiles for minutes on a small CPU, and a command run again, or resumed, compiles
the same programs again (``python -m training.pwd --preset smoke`` on the 2-core VM, shared with three
other processes: 970 s, then 327 s with its programs in the cache, the same results). With the cache,
JAX keeps each compiled program on disk under a key of its code, the compiler options, the jax
version and the device, and a later process with the same key loads it instead of compiling: the
same program, so the same numbers.

Where it goes:

- ``JAX_COMPILATION_CACHE_DIR`` set (JAX's own variable): JAX uses it; mjflock changes nothing.
- else ``MJFLOCK_COMPILE_CACHE`` a folder: that folder; ``off`` (or ``0``): no cache.
- else ``$XDG_CACHE_HOME/mjflock/jax`` (``~/.cache/mjflock/jax``). Delete it at any time to free the
  space; it grows by a few MB per configuration run.

Processes may share the folder (two runs at once, the test workers): JAX writes each entry once, and a
reader that meets an entry not yet whole fails to decompress it, warns "Error reading persistent
compilation cache entry" and compiles instead. An entry torn for good (a process killed while writing
it) gives that warning, and a compile, every time: delete the folder.

JAX trusts what it loads from the cache: do not point it at a folder others can write to.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

ENV = "MJFLOCK_COMPILE_CACHE"
OFF = {"off", "0", "no", "false", "none"}


def default_dir() -> Path:
    """``$XDG_CACHE_HOME/mjflock/jax``, ``~/.cache/mjflock/jax`` where XDG_CACHE_HOME is not set."""
    base = os.environ.get("XDG_CACHE_HOME") or str(Path.home() / ".cache")
    return Path(base).expanduser() / "mjflock" / "jax"


def enable(path: str | os.PathLike | None = None) -> Path | None:
    """Turn the persistent compilation cache on (module docstring); the folder it uses, or None when off.

    ``path`` overrides ``MJFLOCK_COMPILE_CACHE`` and the default (not ``JAX_COMPILATION_CACHE_DIR``). Call
    it before the process compiles what should be cached: it also resets JAX's record of whether the
    cache is in use, which JAX otherwise settles for good at the first compile.
    """
    import jax
    from jax.experimental.compilation_cache import compilation_cache

    chosen = os.environ.get("JAX_COMPILATION_CACHE_DIR")
    if chosen:
        return Path(chosen)
    value = str(path) if path is not None else os.environ.get(ENV, "").strip()
    if value.lower() in OFF:
        return None
    folder = Path(value).expanduser() if value else default_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        print(f"mjflock: compilation cache off: cannot create {folder} ({e.strerror}); set {ENV} to a folder "
              f"you can write to, or to off.", file=sys.stderr)
        return None
    if jax.config.jax_compilation_cache_dir != str(folder):
        compilation_cache.set_cache_dir(str(folder))
        compilation_cache.reset_cache()
    return folder
