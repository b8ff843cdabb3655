"""training.core.outputs: an --out path is checked before a command writes anything."""

import pytest

from training.core.outputs import OutputError, output_path


def test_a_new_file_passes_and_a_missing_suffix_gets_the_default(tmp_path):
    assert output_path(tmp_path / "a.rrd", False, (".rrd",)) == tmp_path / "a.rrd"
    assert output_path(tmp_path / "fig", False, (".png", ".pdf"), default_suffix=".png") == tmp_path / "fig.png"
    assert output_path(tmp_path / "FIG.PDF", False, (".png", ".pdf")) == tmp_path / "FIG.PDF"


def test_an_existing_file_needs_overwrite_and_a_folder_or_another_kind_is_refused(tmp_path):
    old = tmp_path / "old.rrd"
    old.write_text("kept")
    with pytest.raises(OutputError, match=r"old.rrd already exists; pass --overwrite to replace it, or choose"):
        output_path(old, False, (".rrd",))
    assert output_path(old, True, (".rrd",)) == old and old.read_text() == "kept"  # checking writes nothing
    with pytest.raises(OutputError, match=r"is a folder; give a file name, e.g. .*out\.rrd"):
        output_path(tmp_path, True, (".rrd",))
    with pytest.raises(OutputError, match=r"x\.png: this command writes \.rrd files; give a name that ends in \.rrd"):
        output_path(tmp_path / "x.png", False, (".rrd",))
    with pytest.raises(OutputError, match=r"this command writes \.rrd files"):
        output_path(tmp_path / "x", False, (".rrd",))  # no default suffix: the name must say what it is
