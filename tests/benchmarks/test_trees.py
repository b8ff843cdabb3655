"""benchmarks/trees.py: a script run against another checkout imports that checkout's code first, keeps the
import path already set, and a failure is one sentence naming what failed and why."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "benchmarks"))
import trees  # noqa: E402


def test_the_checkout_comes_first_and_the_old_path_is_kept(tmp_path, monkeypatch):
    tree, other = tmp_path / "old", tmp_path / "site"
    (tree / "training").mkdir(parents=True)
    other.mkdir()
    (tree / "probe.py").write_text("WHERE = 'old'\n")
    (other / "probe.py").write_text("WHERE = 'site'\n")  # shadowed by the checkout's
    (other / "wheel.py").write_text("WHERE = 'wheel'\n")  # only here: mujoco installed from wheels, say
    monkeypatch.setenv("PYTHONPATH", str(other))
    out = trees.run(trees.checkout(tree), ["-c", "import os, probe, wheel; print(probe.WHERE, wheel.WHERE, os.getcwd(), "
                                           "os.environ['EXTRA'])"], "probing", env={"EXTRA": "yes"})
    assert out.split() == ["old", "wheel", str(tree), "yes"]


def test_failures_say_what_failed(tmp_path):
    with pytest.raises(SystemExit, match=r"^error: --baseline \S+ is not a checkout \(no training/ in it\)\.$"):
        trees.checkout(tmp_path)
    (tmp_path / "training").mkdir()
    with pytest.raises(SystemExit, match=r"^error: probing failed: the last line$"):
        trees.run(tmp_path, ["-c", "import sys; print('first', file=sys.stderr); sys.exit('the last line')"], "probing")
    with pytest.raises(SystemExit, match=r"^error: probing failed: exit status 3$"):
        trees.run(tmp_path, ["-c", "raise SystemExit(3)"], "probing")
