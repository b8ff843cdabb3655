"""The generalisation study's arenas: written once, named in sets by their files, and of the paper's flock."""

import mjflock
from benchmarks import generalisation


def test_generated_arenas_are_written_once_and_replace_their_names_in_a_set(tmp_path):
    files = generalisation.arena_files(tmp_path)
    assert set(files) == set(generalisation.GENERATED)
    stamp = {name: (tmp_path / f"{name}.xml").stat().st_mtime_ns for name in files}
    assert generalisation.arena_files(tmp_path) == files  # the same files, not written again
    assert stamp == {name: (tmp_path / f"{name}.xml").stat().st_mtime_ns for name in files}
    assert generalisation.resolve("flocking,open", files) == f"flocking,{files['open']}"
    assert generalisation.resolve("dense", files) == "dense"
    for path in files.values():  # one policy plays them all: the paper's flock and rays
        arena = mjflock.load_arena(path)
        assert (arena.num_agents, arena.num_rays) == (3, 7)
