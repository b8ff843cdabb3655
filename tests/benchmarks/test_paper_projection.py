"""benchmarks/paper_projection.py: a whole run's time from the rows of a part of it."""

import gzip
import json
import sys

import pytest

sys.path.insert(0, "benchmarks")
import paper_projection as pp  # noqa: E402


def rows():
    out = []
    for i, steps in enumerate([5_000, 10_000, 15_000]):  # 2 s per 5,000 updates after a 30 s compile
        out.append({"kind": "train", "algo": "pwd", "seed": 0, "phase": "pretrain", "pretrain_steps": steps,
                    "env_steps": 0, "episodes": 0, "run_s": 30.0 + 2.0 * i})
    for i, (steps, eps) in enumerate([(2_000, 20), (4_000, 45), (6_000, 75)]):  # 1 s per 2,000 env steps
        out.append({"kind": "train", "algo": "pwd", "seed": 0, "phase": "online", "pretrain_steps": 300_000,
                    "env_steps": steps, "episodes": eps, "run_s": 60.0 + 1.0 * i})
    out.append({"kind": "train", "algo": "maddpg", "seed": 0, "phase": "online", "env_steps": 1, "episodes": 1,
                "run_s": 1e9})  # another run of the program: not mixed in
    out.append({"kind": "eval", "algo": "pwd", "seed": 0, "episodes": 6_000})
    return out


def test_rates_leave_out_the_compile_and_read_one_run():
    r = pp.rates(rows())
    assert r["pretrain_s_per_update"] == pytest.approx(4.0 / 10_000)
    assert r["online_s_per_step"] == pytest.approx(2.0 / 4_000)
    assert r["mean_length"] == pytest.approx(6_000 / 75)


def test_projection_by_hand():
    got = dict(pp.project(pp.rates(rows()), {"pretrain_steps": 300_000, "episodes": 200_000}))
    # 300,000 x 0.4 ms = 120 s; 200,000 x 47 x 0.5 ms = 4,700 s.
    assert got["L = 47 (paper)"] == pytest.approx((120 + 4_700) / 60)
    assert got["L = 100 (limit)"] == pytest.approx((120 + 10_000) / 60)
    assert got["L = 80 (measured)"] == pytest.approx((120 + 200_000 * 80 * 0.0005) / 60)


def test_the_command_reads_totals_from_the_config_and_says_when_it_cannot_project(tmp_path, capsys):
    m = tmp_path / "metrics.jsonl"
    m.write_text("\n".join(json.dumps(r) for r in rows()))
    (tmp_path / "config.json").write_text(json.dumps({"protocol": {"pretrain_steps": 20_000, "episodes": 12_000}}))
    pp.main([str(m)])
    out = capsys.readouterr().out
    assert "20,000 pretraining updates, 12,000 episodes" in out
    assert f"| whole run, L = 47 (paper) | {(20_000 * 0.0004 + 12_000 * 47 * 0.0005) / 60:.1f} min |" in out
    packed = tmp_path / "metrics.jsonl.gz"  # as results/raw/ keeps them
    packed.write_bytes(gzip.compress(m.read_bytes()))
    pp.main([str(packed)])
    assert capsys.readouterr().out.split("; ", 1)[1] == out.split("; ", 1)[1]
    packed.write_bytes(b"not gzip")
    with pytest.raises(SystemExit, match="is not a whole gzip file"):
        pp.main([str(packed)])
    m.write_text("\n".join(json.dumps(r) for r in rows()[:3]))  # pretraining only
    pp.main([str(m)])
    assert "No projection" in capsys.readouterr().out
    m.write_text("{not json")
    with pytest.raises(SystemExit, match="not JSON lines"):
        pp.main([str(m)])
    with pytest.raises(SystemExit, match="no train rows"):
        pp.rates([{"kind": "eval"}])


def test_a_method_without_pretraining_is_projected_from_its_online_rows(tmp_path, capsys):
    """MADDPG's rows carry pretrain_steps 0: the protocol's 300,000 updates are not counted for it."""
    online = [{"kind": "train", "algo": "maddpg", "seed": 0, "phase": "online", "pretrain_steps": 0,
               "env_steps": steps, "episodes": eps, "run_s": 30.0 + 1.0 * i}
              for i, (steps, eps) in enumerate([(2_000, 50), (4_000, 100), (6_000, 150)])]
    m = tmp_path / "metrics.jsonl"
    m.write_text("\n".join(json.dumps(r) for r in online))
    (tmp_path / "config.json").write_text(json.dumps({"protocol": {"pretrain_steps": 300_000, "episodes": 200_000}}))
    pp.main([str(m)])
    out = capsys.readouterr().out
    assert "0 pretraining updates (this run's method does not pretrain), 200,000 episodes" in out
    assert f"| whole run, L = 40 (measured) | {200_000 * 40 * 0.0005 / 60:.1f} min |" in out
    # A pretraining method still needs its pretraining rate.
    assert pp.project(pp.rates(online), {"pretrain_steps": 300_000, "episodes": 200_000}) == []


def test_a_seed_picks_its_run_from_a_file_of_several():
    # A second seed's rows appended (results/raw/paper_pwd/ pools seeds): twice as slow online.
    second = [r | {"seed": 1, "run_s": 2 * r["run_s"]} for r in rows() if r["algo"] == "pwd" and r["kind"] == "train"]
    both = rows() + second
    assert pp.rates(both)["online_s_per_step"] == pytest.approx(2.0 / 4_000)  # the first run
    assert pp.rates(both, seed=1)["online_s_per_step"] == pytest.approx(4.0 / 4_000)
    assert pp.rates(both, seed=1)["run"] == "pwd seed 1"
    with pytest.raises(SystemExit, match=r"no train rows of seed 7 \(the file has seeds 0, 1\)"):
        pp.rates(both, seed=7)
