"""The README's Python examples run as written (one subprocess, from the repository root)."""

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
