"""benchmarks/program_hash.py: a learner option that changes the online loop changes its hash, and only its."""

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCRIPT = "benchmarks/program_hash.py"


def run(*args):
    return subprocess.run([sys.executable, SCRIPT, *args], cwd=ROOT, capture_output=True, text=True, timeout=600)


@pytest.mark.slow  # two processes that import JAX and lower the paper preset's chunks: about 50 s on the 2-core CPU
def test_the_hash_follows_the_program_and_nonsense_is_refused(tmp_path):
    # This tree beside itself with the warm-up on: only the online chunk differs (3 iterations: quick to lower).
    plain, warm = run("--iterations", "3"), run("--iterations", "3", "--learner", '{"learning_starts": 5}')
    assert plain.returncode == warm.returncode == 0, (plain.stderr + warm.stderr)[-2000:]
    (a,), (b,) = [[line.split(" | ")[1:3] for line in p.stdout.splitlines() if line.startswith("| this tree")]
                  for p in (plain, warm)]
    assert a[0] != b[0] and a[1] == b[1]
    assert run("--learner", '{"nope": 1}').stderr.strip() == (
        "error: --learner must be a JSON object of LearnerConfig fields (nope); see training/core/learner.py for them.")
    refused = run("--baseline", str(tmp_path)).stderr.strip()
    assert refused.endswith(f"--baseline {tmp_path} is not a checkout (no training/ in it).")
    assert run("--iterations", "0").returncode == 1
