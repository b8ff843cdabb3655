"""The README's Python examples run as written (one subprocess, from the repository root), and the files the
documentation names exist."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parent.parent


DOCS = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
"""The pages a reader follows: the README and docs/."""


def _run_examples(pages, at_least: int):
    blocks = [b for page in pages for b in re.findall(r"```python\n(.*?)```", page.read_text(), flags=re.S)]
    assert len(blocks) >= at_least
    code = "\n".join(f"exec({b!r}, {{}})" for b in blocks)
    p = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert p.returncode == 0, p.stderr[-3000:]


def test_the_python_examples_of_the_readme_run():
    _run_examples(DOCS[:1], at_least=2)


@pytest.mark.slow(reason="the guides' examples compile a dozen env programs in a fresh process: about 90 s on a "
                         "2-core CPU; the README's run by default")
def test_the_python_examples_of_the_docs_run():
    _run_examples(DOCS[1:], at_least=4)


def test_the_commands_of_the_readme_and_docs_name_real_modules_and_options():
    """Every ``python -m`` module they name exists, and every ``--option`` they give a command is in its --help."""
    helps = {}
    for page in DOCS:
        text = page.read_text()
        for module, rest in re.findall(r"python3? -m ((?:training|viz|benchmarks)\.\w+)([^\n`]*)", text):
            assert (ROOT / (module.replace(".", "/") + ".py")).exists(), f"{page.name}: {module}"
            options = re.findall(r"(?<![\w-])(--[a-z][\w.-]*)", rest)
            if not options or not module.startswith(("training.", "viz.")):
                continue
            # A command of subcommands (training.export marl-eval ...): the options are the subcommand's.
            sub = re.match(r"\s+([a-z][\w-]*)(?=\s)", rest)
            command = (module, sub.group(1)) if sub and module in _SUBCOMMANDS else (module,)
            if command not in helps:
                out = subprocess.run([sys.executable, "-m", *command, "--help"], cwd=ROOT, capture_output=True,
                                     text=True, timeout=300)
                helps[command] = out.stdout + out.stderr
            for option in options:
                assert option in helps[command], f"{page.name}: {' '.join(command)} has no {option}"


_SUBCOMMANDS = {"training.export"}
"""The commands whose first argument is a subcommand, with options of its own."""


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


# What a work log leaves in a repository: which sitting ran what, issue numbers, documents outside it, a machine's
# paths. The repository speaks of mjflock alone; its history is git's, its measurements are tables.
# (Each word is written with one letter in brackets, so that this line is not itself what it looks for.)
WORK_LOG = re.compile(
    r"\bsess[i]ons?[ -]\d+|\bgpu_sess[i]on\w*|\bthis sess[i]on\b|\bsitt[i]ngs?\b"
    r"|(?<![\w&/])[#]\d+\b|(?-i:\bS[P]EC\b)|\.\./sh[a]red|/w[o]rk/|/r[o]ot/|/t[m]p/"
    r"|\bdevice t[o]ol\b|\bdevice mach[i]ne\b", re.IGNORECASE)
_TEXT = (".md", ".py", ".sh", ".toml", ".txt", ".cfg", ".json", ".yml", ".yaml", ".xml")


def work_log_lines(paths) -> list[str]:
    """``file:line: text`` of every line in ``paths`` that reads as a work log."""
    found = []
    for path in paths:
        for number, line in enumerate((ROOT / path).read_text(errors="replace").splitlines(), 1):
            if WORK_LOG.search(line):
                found.append(f"{path}:{number}: {line.strip()[:120]}")
    return found


def test_no_tracked_text_reads_as_a_work_log():
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    texts = [p for p in tracked if p.endswith(_TEXT) or p == ".ci/run"]
    assert len(texts) > 100
    found = work_log_lines(p for p in texts if p != "tests/test_docs.py")
    assert not found, found[:40]


def test_the_work_log_check_catches_what_it_should(tmp_path, monkeypatch):
    monkeypatch.setattr(sys.modules[__name__], "ROOT", tmp_path)
    (tmp_path / "a.md").write_text("measured in sess" "ion 24\nsee #" "6's target\nSP" "EC 3 says\nthe path /t" "mp/x\n"
                                   "fine: 3 # 4\na [link](#setup)\n")
    assert [line.split(":")[1] for line in work_log_lines(["a.md"])] == ["1", "2", "3", "4"]
