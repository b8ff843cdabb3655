"""The README's Python examples run as written (one subprocess, from the repository root), and the files the
documentation names exist."""

import re
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def test_readme_python_examples_run():
    text = (ROOT / "README.md").read_text()
    blocks = re.findall(r"```python\n(.*?)```", text, flags=re.S)
    assert len(blocks) >= 3
    code = "\n".join(f"exec({b!r}, {{}})" for b in blocks)
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]


def test_readme_commands_name_real_modules():
    text = (ROOT / "README.md").read_text()
    for module in set(re.findall(r"python3 -m ((?:training|viz|benchmarks)\.\w+)", text)):
        assert (ROOT / (module.replace(".", "/") + ".py")).exists(), module


# A repository path as the docs write it: a top-level folder, then path characters, ending in a word character.
_PATH = re.compile(r"(?<![\w./-])((?:mjflock|training|benchmarks|assets|tests|viz|results|\.ci)/[\w./-]*\w)")
_MADE_BY_RUNS = ("results/runs",)  # git-ignored folders that commands make


def test_every_repository_path_the_docs_and_docstrings_name_exists():
    """Each path in a tracked Markdown, Python or shell file names a file or folder of the checkout (or, as
    an ``--out`` stem, the stem of existing files), so that no help text or README sends a reader nowhere."""
    tracked = subprocess.run(["git", "ls-files", "*.md", "*.py", "*.sh", "*.toml"], cwd=ROOT, capture_output=True,
                             text=True, check=True).stdout.split()
    assert len(tracked) > 50
    missing = []
    for name in tracked:
        text = (ROOT / name).read_text()
        for m in _PATH.finditer(text):
            path = m.group(1)
            if text[m.end():m.end() + 1] in ("<", "*", "{") or path.startswith(_MADE_BY_RUNS):
                continue  # a pattern (``raw/<program>/``, ``*.tgz``) or a folder made by running
            if not ((ROOT / path).exists() or any((ROOT / path).parent.glob((ROOT / path).name + ".*"))):
                missing.append(f"{name}: {path}")
    assert not missing, missing
