"""The files a command writes at a path the user gives (``--out``): checked before any work is done.

An existing file is replaced only with ``--overwrite``, a folder never, and the name must say what the
file is (its suffix), so that a replay, a figure or an export never quietly takes the place of another
file and the command says where it wrote.
"""

from __future__ import annotations

from pathlib import Path


class OutputError(ValueError):
    """An ``--out`` path a command may not write."""


def output_path(path: Path, overwrite: bool, suffixes: tuple[str, ...], default_suffix: str | None = None) -> Path:
    """``path`` checked for writing (with ``default_suffix`` appended when it has none); raises :class:`OutputError`.

    ``suffixes``: the file kinds the command writes (``(".rrd",)``), lower case with the dot.
    """
    path = Path(path)
    if not path.suffix and default_suffix is not None:
        path = path.with_suffix(default_suffix)
    if path.is_dir():
        raise OutputError(f"--out {path} is a folder; give a file name, e.g. {path / ('out' + suffixes[0])}.")
    if path.suffix.lower() not in suffixes:
        raise OutputError(f"--out {path}: this command writes {', '.join(suffixes)} files; give a name that ends "
                          f"in {suffixes[0]}.")
    if path.exists() and not overwrite:
        raise OutputError(f"{path} already exists; pass --overwrite to replace it, or choose another --out.")
    return path
