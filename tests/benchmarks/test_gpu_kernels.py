"""benchmarks/gpu_kernels.py without JAX's CUDA plugin (as in CI): one clear sentence, no traceback."""

import importlib.util
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = "benchmarks/gpu_kernels.py"
ROOT = Path(__file__).resolve().parents[2]
HAS_PLUGIN = importlib.util.find_spec("jax_plugins") is not None and importlib.util.find_spec("jax_plugins.xla_cuda12")


def run(*args):
    return subprocess.run([sys.executable, SCRIPT, *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


@pytest.mark.skipif(bool(HAS_PLUGIN), reason="JAX's CUDA plugin is installed: the script compiles, not refuses")
def test_without_the_cuda_plugin_it_says_what_to_install():
    p = run("--iterations", "2")
    assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr[-2000:]
    assert p.stderr.strip().splitlines()[-1] == (
        f"error: compiling {ROOT} failed: error: compiling for a GPU needs JAX's CUDA plugin (no GPU or CUDA "
        "install): in an environment of its own, pip install -e '.[gpu-compile]' (benchmarks/gpu_kernels.py says why).")


def test_nonsense_arguments_are_refused(tmp_path):
    p = run("--runs", "0")
    assert p.returncode == 1 and p.stderr.strip() == "error: --runs and --iterations must be at least 1."
    p = run("--baseline", str(tmp_path))
    assert p.returncode == 1 and p.stderr.strip().endswith(f"--baseline {tmp_path} is not a checkout (no training/ in it).")
