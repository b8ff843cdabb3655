"""Session-wide fixtures: JAX compiles slowly on the CI's CPU, so compiled functions are shared.

Within a process the session fixtures share them; across the xdist workers (and the ``python -m``
commands tests start) JAX's persistent compilation cache does, in one folder per test run, made by the
first process and removed at its end (``mjflock/compile_cache.py``). A program one worker compiled is
loaded by the other: the same executable, so the same numbers. ``JAX_COMPILATION_CACHE_DIR`` or
``MJFLOCK_COMPILE_CACHE`` set beforehand (a folder, or ``off``) is used as it is.
"""

import json
import os
import shutil
import tempfile
from pathlib import Path

import jax
import pytest

import mjflock
from mjflock import compile_cache

PREFIX = "mjflock-test-jax-cache-"
"""The name of the test run's folder (made by its first process) holding the cache and each process's SAVED."""

SAVED = {"programs": 0, "seconds": 0.0}
"""This process's cache hits: how many programs it loaded instead of compiling, and the compile time JAX
recorded for them (less the load)."""


def _count(event: str, seconds: float, **_) -> None:
    if event == "/jax/compilation_cache/compile_time_saved_sec":
        SAVED["programs"] += 1
        SAVED["seconds"] += seconds


def pytest_configure(config):
    if not os.environ.get("JAX_COMPILATION_CACHE_DIR") and compile_cache.ENV not in os.environ:
        # The first process (xdist's controller, or the only one): its workers and subprocesses inherit this.
        root = Path(tempfile.mkdtemp(prefix=PREFIX))
        os.environ[compile_cache.ENV] = str(root / "jax")
        config._mjflock_compile_cache = root
    compile_cache.enable()
    jax.monitoring.register_event_duration_secs_listener(_count)


def _stats_dir() -> Path | None:
    """The test run's folder beside the cache, where each process leaves its SAVED (none: the user's cache)."""
    root = Path(os.environ.get(compile_cache.ENV, "")).parent
    return root if root.name.startswith(PREFIX) else None


def pytest_sessionfinish(session):
    if (root := _stats_dir()) is not None and root.is_dir():
        (root / f"saved-{os.getpid()}.json").write_text(json.dumps(SAVED))


def pytest_terminal_summary(terminalreporter, config):
    root = getattr(config, "_mjflock_compile_cache", None)
    if root is None:
        return
    stats = [json.loads(f.read_text()) for f in root.glob("saved-*.json")]
    n, secs = sum(s["programs"] for s in stats), sum(s["seconds"] for s in stats)
    terminalreporter.write_line(f"JAX compilation cache (tests/conftest.py): {n} programs loaded instead of compiled "
                                f"in the test processes, {secs:.0f} s of compiling saved")


def pytest_unconfigure(config):
    root = getattr(config, "_mjflock_compile_cache", None)
    if root is not None:
        shutil.rmtree(root, ignore_errors=True)
        os.environ.pop(compile_cache.ENV, None)


@pytest.fixture(scope="session")
def env():
    return mjflock.make("flocking")


@pytest.fixture(scope="session")
def jit_reset(env):
    return env.reset  # FlockEnv's entry points come jitted


@pytest.fixture(scope="session")
def jit_step(env):
    return env.step
