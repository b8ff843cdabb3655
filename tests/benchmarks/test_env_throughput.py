"""The env-throughput table's side-by-side rows: ratios from the numbers it measured, and a clear refusal when the
peer simulator is missing."""

import sys

import pytest

from benchmarks import env_throughput, peers


def _point(envs, rate, pooled=None):
    p = dict(envs=envs, steps=8, reps=2, compile_s=1.0, best_s=1.0, median_s=1.0, steps_per_s=rate,
             steps_per_s_median=rate, us_per_batched_step=1.0, ratio_c=1.0)
    if pooled is not None:
        p["pooled"] = dict(p, steps_per_s=pooled)
    return p


def _result(points, peer_rates):
    peer = dict(name="vmas", scenario="flocking", agents=3, obstacles=10, torch_device="cuda",
                versions=dict(vmas="1.5.2", torch="2.11"),
                points=[dict(envs=e, steps=8, reps=2, make_s=0.1, best_s=1.0, median_s=1.0, steps_per_s=r,
                             steps_per_s_median=r, us_per_batched_step=1.0) for e, r in peer_rates])
    return dict(points=points, peer=peer)


def test_peer_rows_divide_each_batch_by_the_peer_and_the_best_by_the_peers_best():
    r = _result([_point(1024, 4e6, pooled=5e6), _point(32768, 3e7, pooled=4e7)], [(1024, 1e5), (32768, 2e6)])
    text = "\n".join(env_throughput.peer_markdown(r))
    assert "| 1,024 | 100,000 | 1 | 40.0x | 50.0x |" in text
    assert "| 32,768 | 2,000,000 | 1 | 15.0x | 20.0x |" in text
    # mjflock's best (4e7, step_pooled at 32,768) over VMAS's best (2e6): not a per-batch ratio
    assert "**20.0x**" in text


def test_without_pooled_rows_the_best_is_the_auto_reset_step():
    r = _result([_point(1024, 4e6), _point(32768, 3e7)], [(1024, 1e5), (32768, 2e6)])
    text = "\n".join(env_throughput.peer_markdown(r))
    assert "step_pooled" not in text
    assert "**15.0x**" in text


def test_the_compile_cell_shows_jaxs_and_xlas_shares_where_they_were_measured():
    assert env_throughput.compile_cell(dict(compile_s=15.24)) == "15.2"
    assert env_throughput.compile_cell(dict(compile_s=15.24, lower_s=3.1, xla_s=12.14)) == "15.2 (3.1 + 12.1)"


def test_a_missing_peer_is_refused_with_how_to_install_it(monkeypatch):
    monkeypatch.setitem(sys.modules, "vmas", None)  # importing it raises ImportError
    monkeypatch.setitem(sys.modules, "torch", None)
    with pytest.raises(SystemExit, match="pip install vmas"):
        peers.run("vmas", (2,), 3, 10, lambda run, num_envs, **extra: {}, 2, print)


def test_vmas_flocking_is_timed_where_vmas_is_installed():
    pytest.importorskip("vmas")
    got = peers.vmas_flocking((4,), agents=3, obstacles=2, timer=env_throughput.timer(2, reps=1, seconds=1.0), steps=2)
    (point,) = got["points"]
    assert point["envs"] == 4 and point["reps"] >= 1
    assert point["steps_per_s"] == pytest.approx(4 * 2 / point["best_s"])
    assert (got["agents"], got["obstacles"]) == (3, 2)


@pytest.mark.slow
def test_the_table_times_both_auto_resets_at_every_batch_size(tmp_path):
    out = tmp_path / "env"
    r = env_throughput.main(["--batches", "2,4", "--steps", "2", "--reps", "1", "--c-steps", "5", "--c-reps", "1",
                             "--profile-batch", "0", "--out", str(out)])
    assert [p["envs"] for p in r["points"]] == [2, 4]
    for p in r["points"]:
        assert p["steps_per_s"] > 0 and p["pooled"]["steps_per_s"] > 0
        assert p["pooled"]["steps_per_s"] == pytest.approx(p["envs"] * 2 / p["pooled"]["best_s"])
    text = out.with_suffix(".md").read_text()
    assert "`step_pooled` env steps/s (best)" in text and "| 4 |" in text and r["peer"] is None
    assert all(p["lower_s"] + p["xla_s"] == pytest.approx(p["compile_s"], abs=1e-6) for p in r["points"])


@pytest.mark.slow
def test_the_table_sets_vmas_beside_mjflock_where_vmas_is_installed(tmp_path):
    pytest.importorskip("vmas")
    r = env_throughput.main(["--batches", "2", "--steps", "2", "--reps", "1", "--c-steps", "5", "--c-reps", "1",
                             "--profile-batch", "0", "--peer", "vmas", "--out", str(tmp_path / "env")])
    (theirs,) = r["peer"]["points"]
    assert theirs["envs"] == 2 and theirs["make_s"] > 0 and theirs["steps_per_s"] == pytest.approx(4 / theirs["best_s"])
    assert "Best against best" in (tmp_path / "env.md").read_text()
