"""results/collect.py: a run's raw numbers go beside the seeds of its protocol, and nothing is lost on a refusal."""

import gzip
import json
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "results"))

import collect  # noqa: E402


def _run(tmp_path: Path, name: str, variant: str, seed: int, finished: bool = True, episodes: int = 100,
         success: float = 0.5) -> Path:
    """A run folder as training leaves it: config.json, metrics.jsonl and, finished, eval.json and results.md."""
    d = tmp_path / "runs" / name
    d.mkdir(parents=True)
    config = {"preset": "paper", "variants": [variant], "num_seeds": 1, "seed": seed, "run_dir": str(d),
              "protocol": {"episodes": episodes}, "learner": {}, "algo": variant, "arena_sha256": "abc"}
    (d / "config.json").write_text(json.dumps(config))
    rows = [{"kind": "train", "algo": variant, "seed": seed, "episodes": episodes // 2},
            {"kind": "eval", "algo": variant, "seed": seed, "episodes": episodes, "eval/success_rate": success,
             "point": "final"}]
    (d / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows[: 2 if finished else 1]))
    if finished:
        (d / "eval.json").write_text(json.dumps({"seed": seed}))
        (d / "results.md").write_text(f"seed {seed}\n")
    return d


def _rows(dest: Path) -> list[tuple]:
    return [(r["algo"], r["seed"], r["kind"], r.get("eval/success_rate"))
            for r in map(json.loads, gzip.decompress((dest / "metrics.jsonl.gz").read_bytes()).decode().splitlines())]


def test_seeds_pool_in_one_folder_and_a_run_collected_again_needs_replace(tmp_path):
    dest = tmp_path / "raw" / "paper_svl"
    s0, s1 = _run(tmp_path, "s0", "svl", 0), _run(tmp_path, "s1", "svl", 1, success=0.7)
    assert "2 rows beside 0" in collect.collect(s0, dest)
    assert sorted(p.name for p in dest.iterdir()) == ["config.json", "eval.json", "metrics.jsonl.gz", "results.md"]
    out = collect.collect(s1, dest)
    assert "as *_s1.*" in out and "2 rows beside 2" in out
    assert (dest / "config_s1.json").is_file() and (dest / "results_s1.md").read_text() == "seed 1\n"
    assert json.loads((dest / "config.json").read_text())["seed"] == 0  # the first run's files stay
    assert _rows(dest) == [("svl", 0, "train", None), ("svl", 0, "eval", 0.5),
                           ("svl", 1, "train", None), ("svl", 1, "eval", 0.7)]
    before = {p.name: p.read_bytes() for p in dest.iterdir()}
    with pytest.raises(collect.CollectError, match="already holds svl seed 1: pass --replace"):
        collect.collect(s1, dest)
    assert {p.name: p.read_bytes() for p in dest.iterdir()} == before  # refused: nothing written
    # The same seed again, changed (a resumed run's new end): its rows and files are swapped, the other seed's kept.
    (s1 / "metrics.jsonl").write_text(json.dumps({"kind": "eval", "algo": "svl", "seed": 1, "episodes": 100,
                                                  "eval/success_rate": 0.9, "point": "final"}) + "\n")
    collect.collect(s1, dest, replace=True)
    assert _rows(dest) == [("svl", 0, "train", None), ("svl", 0, "eval", 0.5), ("svl", 1, "eval", 0.9)]
    assert not list(dest.glob("*.tmp"))


def test_another_method_of_the_same_protocol_pools_under_its_own_names(tmp_path):
    dest = tmp_path / "raw" / "paper_x"
    collect.collect(_run(tmp_path, "a", "maddpg", 0), dest)
    out = collect.collect(_run(tmp_path, "b", "marlwd", 0), dest)
    assert "as *_marlwd_s0.*" in out and (dest / "eval_marlwd_s0.json").is_file()
    assert {(a, s) for a, s, _, _ in _rows(dest)} == {("maddpg", 0), ("marlwd", 0)}


def test_a_run_of_another_protocol_an_unfinished_run_and_a_broken_folder_are_refused(tmp_path):
    dest = tmp_path / "raw" / "paper_svl"
    collect.collect(_run(tmp_path, "s0", "svl", 0), dest)
    before = {p.name: p.read_bytes() for p in dest.iterdir()}
    with pytest.raises(collect.CollectError, match=r"another protocol .*\(protocol.episodes differ\).*of its own"):
        collect.collect(_run(tmp_path, "short", "svl", 1, episodes=50), dest)
    unfinished = _run(tmp_path, "s2", "svl", 2, finished=False)
    with pytest.raises(collect.CollectError, match="has not finished .*--part-way"):
        collect.collect(unfinished, dest)
    assert {p.name: p.read_bytes() for p in dest.iterdir()} == before
    assert "part-way, 50 episodes" in collect.collect(unfinished, dest, part_way=True)
    (dest / "config.json").write_text("{not json")
    with pytest.raises(collect.CollectError, match="is not valid JSON"):
        collect.collect(_run(tmp_path, "s3", "svl", 3), dest)
    with pytest.raises(collect.CollectError, match="has no config.json: pass a run folder"):
        collect.collect(tmp_path / "nowhere", dest)


def test_the_command_line_says_what_it_did_or_refuses_in_one_sentence(tmp_path):
    run = _run(tmp_path, "s0", "svl", 0)
    script = [sys.executable, str(ROOT / "results" / "collect.py")]
    ok = subprocess.run(script + [str(run), "paper_svl", "--raw-dir", str(tmp_path / "raw")], capture_output=True,
                        text=True, cwd=ROOT)
    assert ok.returncode == 0 and "python results/build.py" in ok.stdout
    again = subprocess.run(script + [str(run), "paper_svl", "--raw-dir", str(tmp_path / "raw")], capture_output=True,
                           text=True, cwd=ROOT)
    assert again.returncode == 1 and again.stderr.count("\n") == 1 and "--replace" in again.stderr
    bad = subprocess.run(script + [str(run), "../x"], capture_output=True, text=True, cwd=ROOT)
    assert bad.returncode == 2 and "must be one folder name" in bad.stderr


def test_replace_with_a_part_way_run_removes_that_runs_older_end_files_and_says_so(tmp_path):
    dest = tmp_path / "raw" / "paper_svl"
    collect.collect(_run(tmp_path, "s0", "svl", 0), dest)
    s1 = _run(tmp_path, "s1", "svl", 1)
    collect.collect(s1, dest)
    (s1 / "eval.json").unlink()
    (s1 / "results.md").unlink()  # as if seed 1 had been started again and is part-way now
    with pytest.raises(collect.CollectError, match="has not finished"):
        collect.collect(s1, dest, replace=True)
    out = collect.collect(s1, dest, replace=True, part_way=True)
    assert "removed its older eval_s1.json, results_s1.md" in out
    assert sorted(p.name for p in dest.iterdir()) == ["config.json", "config_s1.json", "eval.json",
                                                      "metrics.jsonl.gz", "results.md"]  # seed 0's end files stay


def test_rows_are_kept_compressed_a_folder_of_plain_rows_is_carried_over_and_a_broken_one_refused(tmp_path):
    dest = tmp_path / "raw" / "paper_svl"
    collect.collect(_run(tmp_path, "s0", "svl", 0), dest)
    packed = (dest / "metrics.jsonl.gz").read_bytes()
    collect.collect(tmp_path / "runs" / "s0", dest, replace=True)
    assert (dest / "metrics.jsonl.gz").read_bytes() == packed  # no time stamp inside: same rows, same bytes
    # A raw folder from before the rows were compressed: its plain rows are read, kept, and written packed.
    (dest / "metrics.jsonl").write_bytes(gzip.decompress(packed))
    (dest / "metrics.jsonl.gz").unlink()
    collect.collect(_run(tmp_path, "s1", "svl", 1), dest)
    assert not (dest / "metrics.jsonl").exists()
    assert [(a, s) for a, s, _, _ in _rows(dest)] == [("svl", 0), ("svl", 0), ("svl", 1), ("svl", 1)]
    before = {p.name: p.read_bytes() for p in dest.iterdir()}
    (dest / "metrics.jsonl").write_text("")  # both: which is the record would be a guess
    with pytest.raises(collect.CollectError, match="holds both metrics.jsonl and metrics.jsonl.gz"):
        collect.collect(_run(tmp_path, "s2", "svl", 2), dest)
    (dest / "metrics.jsonl").unlink()
    (dest / "metrics.jsonl.gz").write_bytes(packed[: len(packed) // 2])  # cut off mid-write by another tool
    with pytest.raises(collect.CollectError, match="is not a whole gzip file.*restore it from version control"):
        collect.collect(tmp_path / "runs" / "s2", dest)
    assert {p.name: p.read_bytes() for p in dest.iterdir()} | {"metrics.jsonl.gz": before["metrics.jsonl.gz"]} == before
