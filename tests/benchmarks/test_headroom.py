"""The headroom benchmark's reading of a program's rows: what it scores, what it leaves out, when it resumes."""

import json
from types import SimpleNamespace

import pytest

from benchmarks import headroom
from training.core.stats import diff_cell


def _write(folder, rows):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))


def _train(algo, seed, episodes, success, phase="online"):
    return {"kind": "train", "algo": algo, "seed": seed, "episodes": episodes, "charts/success_rate": success,
            "phase": phase, "run_s": float(episodes)}


def _eval(algo, seed, point, success):
    return {"kind": "eval", "algo": algo, "seed": seed, "point": point, "eval/success_rate": success}


def test_scores_weigh_exploring_success_by_episodes_up_to_the_stop_point(tmp_path):
    rows = [_train("pwd", 0, 0, 0.9, phase="pretrain"), _eval("pwd", 0, "pretrain", 0.3),
            _train("pwd", 0, 10, 0.0), _train("pwd", 0, 40, 0.5),  # 10 episodes at 0, 30 at 0.5
            _train("pwd", 0, 60, 1.0),  # only 10 of these 20 lie before the stop point (50)
            _eval("pwd", 0, "episodes_50", 0.7),
            _train("maddpg", 0, 30, 0.2)]  # not at the stop point yet: left out
    _write(tmp_path, rows)
    got = headroom.scores(tmp_path, 50)
    assert set(got) == {"pwd"}
    run = got["pwd"][0]
    assert run["episodes"] == 50
    assert abs(run["exploring"] - (0 * 10 + 0.5 * 30 + 1.0 * 10) / 50) < 1e-12
    assert (run["pretrain"], run["episodes_50"]) == (0.3, 0.7)
    assert not headroom.finished(tmp_path, ["maddpg", "pwd"], 1, 50)  # no config.json, and maddpg short


def test_a_difference_cell_marks_only_an_interval_clear_of_zero():
    cell, clear = diff_cell([0.50, 0.52, 0.51], [0.40, 0.42, 0.41])
    assert clear and cell.startswith("+0.100") and cell.endswith("*")
    cell, clear = diff_cell([0.45, 0.55, 0.50], [0.40, 0.60, 0.50])
    assert not clear and not cell.endswith("*")
    assert diff_cell([0.3, 0.3], [0.5, 0.5])[1]  # a clear loss separates too


def test_a_program_with_a_config_is_resumed_not_restarted(tmp_path):
    args = SimpleNamespace(episodes=20_000, budget_seconds=300, preset="paper_force_critic",
                           variants=["maddpg", "pwd"], seeds=5, eval_episodes=2500, extra=[])
    new = headroom.command(args, "dense", tmp_path)
    assert "--resume" not in new and new[new.index("--arena") + 1] == "dense"
    assert new[new.index("--protocol.eval-points") + 1:][:3] == ["20000", "100000", "200000"]
    (tmp_path / "config.json").write_text("{}")
    again = headroom.command(args, "dense", tmp_path)
    assert "--resume" in again and "--arena" not in again and "--stop-after-episodes" in again


def test_a_separation_counts_only_where_a_method_learns():
    assert headroom.verdict(True, True, [0.30, 0.45], [0.05, 0.08], 0.01) == "both"
    assert headroom.verdict(True, True, [0.30, 0.45], [0.001, 0.008], 0.01) == "evaluation"
    assert headroom.verdict(False, True, [0.30, 0.31], [0.02, 0.05], 0.01) == "exploring"
    assert headroom.verdict(False, False, [0.30, 0.31], [0.02, 0.05], 0.01) == "no"
    # 0.001 against 0.000 can be clear of zero over seeds; neither method learns.
    assert headroom.verdict(True, False, [0.001, 0.000], [0.0, 0.0], 0.01) == "neither learns"
    assert headroom.verdict(True, False, [0.001, 0.000], [0.0, 0.0], 0.0005) == "evaluation"


def test_a_table_is_rebuilt_from_its_numbers_with_its_command_and_machine(tmp_path):
    scores = {"maddpg": {s: {"episodes_50": 0.001 * (s == 0), "exploring": 0.0} for s in range(2)},
              "pwd": {s: {"episodes_50": 0.0, "exploring": 0.0, "pretrain": 0.03} for s in range(2)}}
    table = tmp_path / "t.md"
    head = ["Command: `python -m benchmarks.headroom --seeds 2 --episodes 50 --out t.md -- --x 1`  ",
            "Date: 2026-01-01; device: some card"]
    table.write_text("\n".join(head + ["", "old table"]) + "\n")
    table.with_suffix(".json").write_text(json.dumps([{"arena": "a", "agents": 3, "seconds": 5.0, "scores": scores}]))
    assert headroom.main(["--rebuild", str(table)]) == []
    text = table.read_text()
    assert text.splitlines()[:2] == head and "old table" not in text
    row = [line for line in text.splitlines() if line.startswith("| a |")][0]
    assert "neither learns" in row and row.endswith("| 5 |")
    (tmp_path / "u.md").write_text("Something else\n")
    (tmp_path / "u.json").write_text("[]")
    with pytest.raises(SystemExit, match="not a headroom command"):
        headroom.main(["--rebuild", str(tmp_path / "u.md")])
