"""mjflock/compile_cache.py: a program compiled by one process is loaded by the next, a torn entry is compiled
again with a warning, and the switches work."""

import os
import subprocess
import sys
from pathlib import Path

from mjflock import compile_cache

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = """
import jax, jax.numpy as jnp
from mjflock import compile_cache
hits = []
jax.monitoring.register_event_listener(lambda name, **kw: hits.append(name) if name.endswith("cache_hits") else None)
print(compile_cache.enable())
f = jax.jit(lambda x: jnp.tanh(jnp.sin(x) @ x.T).sum())
print(float(f(jnp.arange(64.0).reshape(8, 8) / 64)), len(hits))
"""


def _process(env: dict) -> tuple[list[str], str]:
    """The script's printed fields (cache folder, number, cache hits) and its stderr."""
    base = {k: v for k, v in os.environ.items() if k not in {"JAX_COMPILATION_CACHE_DIR", compile_cache.ENV}}
    out = subprocess.run([sys.executable, "-c", SCRIPT], cwd=ROOT, capture_output=True, text=True, timeout=300,
                         env={**base, "JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS": "0", **env})
    assert out.returncode == 0, out.stderr
    return out.stdout.split(), out.stderr


def test_a_second_process_loads_what_the_first_compiled_with_the_same_result(tmp_path):
    folder = tmp_path / "cache"
    first, _ = _process({compile_cache.ENV: str(folder)})
    assert first[0] == str(folder) and first[2] == "0"  # nothing to load yet: compiled, and written
    assert any(p.name.startswith("jit_") for p in folder.iterdir())
    second, _ = _process({compile_cache.ENV: str(folder)})
    assert second[1] == first[1] and int(second[2]) >= 1  # loaded, not compiled: the same number
    for entry in folder.glob("jit_*"):  # as a process killed while writing them would leave them
        entry.write_bytes(entry.read_bytes()[: entry.stat().st_size // 2])
    torn, err = _process({compile_cache.ENV: str(folder)})
    assert torn[1] == first[1] and torn[2] == "0"  # compiled again, the same number, and said so
    assert "Error reading persistent compilation cache entry" in err
    default, _ = _process({"XDG_CACHE_HOME": str(tmp_path / "xdg")})
    assert default[0] == str(tmp_path / "xdg" / "mjflock" / "jax") and default[2] == "0"


def test_jax_own_variable_wins_and_an_unusable_folder_is_named_with_the_fix(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("JAX_COMPILATION_CACHE_DIR", str(tmp_path / "jax"))
    assert compile_cache.enable(tmp_path / "mine") == tmp_path / "jax"
    assert not (tmp_path / "mine").exists()
    monkeypatch.delenv("JAX_COMPILATION_CACHE_DIR")
    (tmp_path / "file").write_text("")
    monkeypatch.setenv(compile_cache.ENV, str(tmp_path / "file" / "cache"))
    assert compile_cache.enable() is None
    err = capsys.readouterr().err
    assert f"cannot create {tmp_path / 'file' / 'cache'}" in err and f"set {compile_cache.ENV} to a folder" in err
    monkeypatch.setenv(compile_cache.ENV, "OFF")
    assert compile_cache.enable() is None and capsys.readouterr().err == ""
