"""The package as a user gets it: a wheel installed into a fresh virtual environment works from any folder, the
imports run one way (mjflock <- training.core <- methods and command lines; viz beside them), and CI runs the
README's test command."""

import ast
import os
import re
import subprocess
import sys
import venv
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


def test_ci_runs_the_readmes_test_command():
    readme = (ROOT / "README.md").read_text()
    commands = re.findall(r"```bash\n(python3 -m pip install[^\n]*pytest)\n```", readme)
    assert len(commands) == 1, commands
    lines = [line for line in (ROOT / ".ci" / "run").read_text().splitlines() if line and not line.startswith("#")]
    assert lines[-1] == commands[0]


def test_the_wheel_carries_the_arenas_and_runs_from_outside_the_checkout(tmp_path):
    """Build the wheel, install it alone into a fresh venv (its dependencies seen from this Python's), and from an
    empty folder: every shipped arena loads, an env builds, the arena guide is there, and the main command answers
    --help."""
    wheels = tmp_path / "wheels"
    build = subprocess.run([sys.executable, "-m", "pip", "wheel", "-q", "--no-deps", "-w", str(wheels), str(ROOT)],
                           capture_output=True, text=True, timeout=600)
    assert build.returncode == 0, build.stderr[-2000:]
    wheel = next(wheels.glob("mjflock-*.whl"))
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    install = subprocess.run([sys.executable, "-m", "pip", "--python", str(python), "install", "-q", "--no-deps",
                              str(wheel)], capture_output=True, text=True, timeout=600)
    assert install.returncode == 0, install.stderr[-2000:]
    outside = tmp_path / "elsewhere"
    outside.mkdir()
    # The test run's compile cache (tests/conftest.py): the arenas' layout checks are programs the other tests compiled.
    clean = {"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "JAX_PLATFORMS": "cpu",
             "MJFLOCK_COMPILE_CACHE": os.environ.get("MJFLOCK_COMPILE_CACHE", "off")}
    code = ("import mjflock, pathlib\n"
            "assert 'site-packages' in mjflock.__file__ and pathlib.Path(mjflock.__file__).is_relative_to("
            f"pathlib.Path({str(env_dir)!r})), mjflock.__file__\n"
            "names = sorted(mjflock.registered())\n"
            "assert {'flocking', 'dense', 'corridor', 'swarm6', 'wide_rays'} <= set(names), names\n"
            "for name in names:\n"
            "    mjflock.resolve_arena(name)\n"  # each loads and passes the arena contract
            "mjflock.make('flocking')\n"  # and an env builds from the wheel (one layout check to compile, not five)
            "assert (mjflock.ASSETS / 'README.md').is_file()\n"
            "print('ok', *names)\n")
    run = subprocess.run([str(python), "-c", code], cwd=outside, env=clean, capture_output=True, text=True, timeout=600)
    assert run.returncode == 0 and run.stdout.startswith("ok"), run.stderr[-3000:]
    helped = subprocess.run([str(python), "-m", "training.pwd", "--help"], cwd=outside, env=clean, capture_output=True,
                            text=True, timeout=600)
    assert helped.returncode == 0 and "--preset" in helped.stdout, helped.stderr[-3000:]


LAYERS = {"mjflock": 0, "training.core": 1, "training": 2, "viz": 3, "training.cli": 4,
          **{f"training.{m}": 5 for m in ("pwd", "maddpg", "svl", "marlwd", "compare")}}
"""What may import what: a module imports only modules of a lower layer, or of its own where no loop forms. The
environment library (``mjflock``) imports nothing of training; the shared core (``training.core``) only the library;
the methods' table, the demonstrator and the readers of run folders (``training``) the core; the viewers and plots
(``viz``) those; the command line (``training.cli``) runs a program and then the viewers; the methods' entry points
(``training.pwd``, ...) start the command line."""


def _layer(module: str) -> str | None:
    for prefix in sorted(LAYERS, key=len, reverse=True):
        if module == prefix or module.startswith(prefix + "."):
            return prefix
    return None


def _imports(path: Path, modules: set[str]) -> set[str]:
    """The project modules ``path`` imports anywhere (also inside functions): ``from a.b import c`` imports the
    module ``a.b.c`` where there is one, else ``a.b``."""
    out = set()
    for node in ast.walk(ast.parse(path.read_text())):
        if isinstance(node, ast.Import):
            out |= {a.name for a in node.names}
        elif isinstance(node, ast.ImportFrom) and node.module and node.level == 0:
            out |= {f"{node.module}.{a.name}" if f"{node.module}.{a.name}" in modules else node.module
                    for a in node.names}
    return {m for m in out if m in modules}


@pytest.fixture(scope="module")
def graph():
    modules = {}
    for top in ("mjflock", "training", "viz"):
        for path in (ROOT / top).rglob("*.py"):
            rel = path.relative_to(ROOT).with_suffix("")
            name = ".".join(rel.parts[:-1] if rel.name == "__init__" else rel.parts)
            modules[name] = path
    return {name: _imports(path, set(modules)) - {name} for name, path in modules.items()}


def test_imports_point_down_the_layers(graph):
    wrong = [f"{a} imports {b}" for a, bs in graph.items() for b in bs if LAYERS[_layer(b)] > LAYERS[_layer(a)]]
    assert not wrong, wrong
    assert not any(b.startswith(("training", "viz")) for b in set().union(*(graph[m] for m in graph
                                                                           if m.startswith("mjflock"))))


def test_no_import_cycle(graph):
    state: dict[str, int] = {}
    cycles = []

    def visit(node, stack):
        state[node] = 1
        for nxt in sorted(graph.get(node, ())):
            if state.get(nxt) == 1:
                cycles.append(stack[stack.index(nxt):] + [nxt])
            elif nxt not in state:
                visit(nxt, stack + [nxt])
        state[node] = 2

    for node in sorted(graph):
        if node not in state:
            visit(node, [node])
    assert not cycles, cycles
