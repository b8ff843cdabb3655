"""results/study.py and results/build.py: program states, commands, and tables rebuilt from raw numbers."""

import gzip
import importlib.util
import json
from pathlib import Path

import pytest

from training.core.config import PAPER_FORCE_CRITIC_FORM, PAPER_FORM

ROOT = Path(__file__).resolve().parents[2]


def _load(name):
    spec = importlib.util.spec_from_file_location(f"results_{name}", ROOT / "results" / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


study = _load("study")
build = _load("build")


def test_a_program_starts_resumes_then_counts_as_finished(tmp_path):
    run = tmp_path / "main"
    assert study.state(run) == "not started"
    cmd = study.command("main", run, 5, 100, [])
    assert cmd[1:3] == ["-m", "training.compare"] and "--resume" not in cmd
    assert cmd[cmd.index("--num-seeds") + 1] == "5" and "pwd_no_overfitting" in cmd
    run.mkdir()
    (run / "config.json").write_text("{}")
    assert study.state(run) == "started" and study.command("main", run, 5, 100, [])[-1] == "--resume"
    (run / "results.md").write_text("done")
    assert study.state(run) == "finished"


def test_list_shows_a_finished_program_without_a_command(tmp_path, capsys):
    (tmp_path / "main").mkdir()
    (tmp_path / "main" / "results.md").write_text("done")
    assert study.main(["--list", "--runs-dir", str(tmp_path), "--raw-dir", str(tmp_path / "raw")]) == 0
    out = capsys.readouterr().out.splitlines()
    assert out[0] == f"main: finished ({tmp_path / 'main' / 'results.md'})"
    assert out[1].startswith("worse: not started: ") and "training.compare" in out[1]


def test_table2_and_ablations_split_main_and_run_only_when_named(tmp_path, capsys):
    def variants(name):
        args = study.PROGRAMS[name]
        return args[args.index("--variants") + 1:]

    assert sorted(variants("table2") + variants("ablations")) == sorted(variants("main"))
    assert "table2" not in study.DEFAULT_PROGRAMS and "ablations" not in study.DEFAULT_PROGRAMS
    assert study.main(["--list", "--runs-dir", str(tmp_path), "--raw-dir", str(tmp_path / "raw"),
                       "--programs", "table2", "--seeds", "5"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert len(out) == 1 and out[0].startswith("table2: not started: ") and "--variants pwd maddpg svl marlwd" in out[0]


def test_later_seeds_get_folders_of_their_own_and_start_at_their_first_seed(tmp_path, capsys):
    run = tmp_path / "table2_s5"
    cmd = study.command("table2", run, 5, 100, [], first_seed=5)
    assert cmd[cmd.index("--seed") + 1] == "5" and cmd[cmd.index("--num-seeds") + 1] == "5"
    assert "--seed" not in study.command("table2", run, 5, 100, [])  # seed 0: the runner's default
    assert study.main(["--list", "--runs-dir", str(tmp_path), "--raw-dir", str(tmp_path / "raw"),
                       "--programs", "table2", "worse", "--seeds", "5", "--first-seed", "5"]) == 0
    out = capsys.readouterr().out.splitlines()
    assert [line.split(":")[0] for line in out] == ["table2_s5", "worse_s5"]
    assert f"--run-dir {tmp_path / 'table2_s5'} " in out[0] and "--seed 5" in out[0]
    (run / "results.md").parent.mkdir()
    (run / "results.md").write_text("done")  # seeds 5-9 finished: seeds 0-4's folder is untouched
    assert study.main(["--list", "--runs-dir", str(tmp_path), "--raw-dir", str(tmp_path / "raw"),
                       "--programs", "table2", "--seeds", "5"]) == 0
    assert capsys.readouterr().out.startswith("table2: not started: ")
    with pytest.raises(SystemExit):
        study.main(["--list", "--first-seed", "-1"])


def test_a_preset_after_the_separator_replaces_the_schedules():
    cmd = study.command("fewer", Path("/nonexistent"), 2, 60, ["--preset", "smoke"])
    assert cmd.count("--preset") == 1 and cmd[cmd.index("--preset") + 1] == "smoke"
    assert cmd[cmd.index("--protocol.demo-episodes") + 1] == "1500"


def _eval_row(algo, seed, point, episodes, success):
    return {"kind": "eval", "algo": algo, "seed": seed, "point": point, "episodes": episodes,
            "eval/success_rate": success, "eval/return": -1.0, "eval/flock_distance": 1.5, "eval/length": 40.0,
            "eval/force": 18.0}


def test_build_makes_tables_csv_and_figures_from_raw_rows(tmp_path, capsys):
    raw = tmp_path / "raw" / "main"
    raw.mkdir(parents=True)
    points = lambda base, s: (("pretrain", 0, base - 0.4), ("episodes_6000", 6000, base - 0.1),  # noqa: E731
                              ("final", 12000, base + 0.01 * s))
    rows = [_eval_row(a, s, p, e, v) for a, base in (("pwd", 0.8), ("maddpg", 0.6)) for s in range(3)
            for p, e, v in points(base, s)]
    train = [{"kind": "train", "algo": a, "seed": s, "episodes": e, "phase": "online", "charts/success_rate": v,
              "charts/episode_return": -v}
             for a in ("pwd", "maddpg") for s in range(3) for e, v in ((100, 0.2), (9000, 0.7))]
    # As results/raw/ keeps them: gzip-compressed (the "fewer" folder below holds plain rows; both are read).
    (raw / "metrics.jsonl.gz").write_bytes(gzip.compress(("\n".join(json.dumps(r) for r in rows + train) + "\n").encode()))
    (raw / "config.json").write_text(json.dumps({"preset": "cpu", "protocol": {"episodes": 12000}}))
    (tmp_path / "raw" / "apf.json").write_text(json.dumps({"episodes": 10, "settings": {"standard": {
        "success_rate": 0.8, "return": -2.0, "flock_distance": 1.1, "length": 38.0, "force": 13.0}}}))
    assert build.main(["--raw", str(tmp_path / "raw"), "--out", str(tmp_path)]) == 0
    tables = (tmp_path / "tables.md").read_text()
    assert "| PwD-MARL | final | 3 | 0.810 [" in tables and "0.890 / 0.912" in tables
    assert "| APF standard | 10 | 0.800 |" in tables
    assert "| method | seeds | 0-150 | 150-9k |" in tables  # the span table: rows at 100 and 9,000 episodes
    assert "| MADDPG | 3 | 0.200 [0.200, 0.200] | 0.700 [0.700, 0.700] |" in tables
    lines = (tmp_path / "per_seed.csv").read_text().splitlines()
    assert len(lines) == 1 + len(rows) and lines[0].startswith("program,algo,seed,point")
    assert (tmp_path / "curves_main.png").stat().st_size > 1000 and (tmp_path / "eval_main.png").stat().st_size > 1000
    # One seed: its number alone; a diverged run's null: "not finite"; a program with no rows yet: named, left out.
    fewer = tmp_path / "raw" / "fewer"
    fewer.mkdir()
    (fewer / "metrics.jsonl").write_text(json.dumps(_eval_row("pwd", 0, "final", 12000, 0.7) | {"eval/return": None}))
    (tmp_path / "raw" / "worse").mkdir()
    (tmp_path / "raw" / "worse" / "metrics.jsonl").write_text("")
    assert build.main(["--raw", str(tmp_path / "raw"), "--out", str(tmp_path)]) == 0
    tables = (tmp_path / "tables.md").read_text()
    assert "| PwD-MARL | final | 1 | 0.700 | not finite | 1.500 |" in tables and "`worse`" not in tables
    assert "worse: no evaluation rows yet, left out of the tables" in capsys.readouterr().err
    assert (tmp_path / "eval_fewer.png").stat().st_size > 1000  # its return panel says it has no finite value


def test_build_refuses_an_empty_raw_folder(tmp_path):
    with pytest.raises(SystemExit, match="run results/study.py first"):
        build.main(["--raw", str(tmp_path / "raw"), "--out", str(tmp_path)])


def test_forms_pool_across_programs_by_what_each_run_trained(tmp_path):
    """A form's seeds come from several programs (one's sweep entry, another's own form); a program of another
    setting stays apart; a run trained twice counts once, from the program with more evaluations of it."""
    learner = {"noise": "gaussian", "noise_start": 0.3, "noise_end": 0.05, "ou_sigma": 0.2}
    programs = {  # name: (config, {(label, seed): success at 6,000 and at 12,000 episodes})
        "a": ({"variants": ["maddpg", "pwd"], "sweep": ["noise=ou,ou_sigma=0.1"], "seed": 0, "learner": learner},
              {("maddpg", 0): (0.2, 0.4), ("pwd", 0): (0.2, 0.4), ("maddpg", 1): (0.2, 0.5), ("pwd", 1): (0.2, 0.5),
               ("maddpg[noise=ou,ou_sigma=0.1]", 0): (0.1, 0.3), ("pwd[noise=ou,ou_sigma=0.1]", 0): (0.2, 0.5),
               ("maddpg[noise=ou,ou_sigma=0.1]", 1): (0.1, 0.3), ("pwd[noise=ou,ou_sigma=0.1]", 1): (0.2, 0.6)}),
        "b": ({"variants": ["maddpg", "pwd"], "sweep": [], "seed": 2,  # the OU form as its own, seed 2
               "learner": learner | {"noise": "ou", "ou_sigma": 0.1, "noise_start": 0.19}},
              {("maddpg", 2): (0.1, 0.2), ("pwd", 2): (0.3, 0.7)}),
        "b_again": ({"variants": ["pwd"], "sweep": [], "seed": 2, "learner": learner | {"noise": "ou", "ou_sigma": 0.1}},
                    {("pwd", 2): (0.0,)}),  # seed 2 stopped after one point: b's run is the one kept
        "other": ({"variants": ["maddpg"], "sweep": ["noise=ou"], "seed": 0, "learner": learner,
                   "protocol": {"eval_episodes": 10}}, {("maddpg", 0): (0.9, 0.9), ("maddpg[noise=ou]", 0): (0.9, 0.9)}),
    }
    by_program, forms = {}, {}
    for name, (cfg, runs) in programs.items():
        (tmp_path / name).mkdir()
        cfg = {"preset": "cpu", "protocol": {"episodes": 12000, "eval_points": [6000, 12000]} | cfg.get("protocol", {})} | {
            k: v for k, v in cfg.items() if k != "protocol"}
        by_program[name] = [_eval_row(label, seed, point, e, v)
                            for (label, seed), values in runs.items()
                            for (point, e), v in zip((("episodes_6000", 6000), ("final", 12000)), values, strict=False)]
        forms[name] = build.run_forms(tmp_path / name, cfg)
    tables = build.forms_pooled(by_program, forms)
    assert len(tables) == 1  # "other" is another setting, and alone in it
    text = "\n".join(tables[0])
    assert "`a`, `b`" in text and "`b_again`" not in text and "`other`" not in text
    # The forms are named by what tells them apart (ou_sigma is 0.1 in every OU run here: not shown).
    assert "| noise=gaussian | MADDPG | 0.200 [0.200, 0.200] (2) | 0.450 [0.400, 0.500] (2) |" in text
    assert "| noise=ou | PwD-MARL | 0.233 [0.200, 0.300] (3) | 0.600 [0.500, 0.700] (3) |" in text
    ou = next(line for line in tables[0] if line.startswith("| noise=ou | +"))
    assert ou.endswith("| +0.333 [+0.233, +0.433]*, ahead in 3 of 3 seeds |")  # 0.6 - (0.3 + 0.3 + 0.2) / 3


def test_build_names_a_corrupt_metrics_line(tmp_path):
    raw = tmp_path / "raw" / "main"
    raw.mkdir(parents=True)
    (raw / "metrics.jsonl").write_text('{"kind": "eval"\n')
    with pytest.raises(SystemExit, match="line 1"):
        build.main(["--raw", str(tmp_path / "raw"), "--out", str(tmp_path)])



def test_a_paper_schedule_program_shows_the_papers_numbers_and_borrows_only_its_schedules_maddpg(tmp_path, monkeypatch):
    raw = tmp_path / "raw"
    worse = {"demo_setting": "worse"}  # the paper's protocol on other demonstrations: not Table II's numbers
    for name, preset, algos, protocol in (("main", "cpu", ("pwd", "maddpg"), {}), ("fewer", "cpu", ("pwd",), {}),
                                          ("paper_pwd", "paper", ("pwd",), {}), ("paper_svl", "paper", ("svl",), {}),
                                          ("paper_pwd_worse", "paper", ("pwd",), worse)):
        (raw / name).mkdir(parents=True)
        (raw / name / "config.json").write_text(json.dumps({"preset": preset, "protocol": protocol}))
        train = [{"kind": "train", "algo": a, "seed": 0, "episodes": e, "phase": "online", "charts/success_rate": 0.5,
                  "charts/episode_return": -1.0} for a in algos for e in (10, 100)]
        rows = [_eval_row(a, 0, "final", 100, 0.8) for a in algos] + train
        (raw / name / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    drawn, maddpg_rates, real = {}, {}, build.plot

    def plot(rows, **kw):
        drawn[kw["title"]] = {r["algo"] for r in rows}
        maddpg_rates[kw["title"]] = {r.get("charts/success_rate") for r in rows if r["algo"] == "maddpg"}
        return real(rows, **kw)

    monkeypatch.setattr(build, "plot", plot)
    assert build.main(["--raw", str(raw), "--out", str(tmp_path)]) == 0
    fewer, paper_pwd = (f"{build.program_title(n)}: exploring training episodes" for n in ("fewer", "paper_pwd"))
    assert drawn[fewer] == {"pwd", "maddpg"}  # main's MADDPG, same schedule
    assert drawn[paper_pwd] == {"pwd"}  # no MADDPG on its schedule yet
    sections = (tmp_path / "tables.md").read_text().split("## Program ")
    # fewer, main, paper_pwd, paper_pwd_worse, paper_svl
    assert [("0.890 / 0.912" in s) for s in sections[1:]] == [False, True, True, False, False]
    assert "0.830 / 0.872" in sections[5] and "paper success" not in sections[4]

    # A MADDPG run on the paper's schedule: both paper programs draw it; main's cpu-schedule MADDPG stays out.
    (raw / "paper_maddpg").mkdir()
    (raw / "paper_maddpg" / "config.json").write_text(json.dumps({"preset": "paper"}))
    rows = [_eval_row("maddpg", 0, "final", 100, 0.7)] + [
        {"kind": "train", "algo": "maddpg", "seed": 0, "episodes": e, "phase": "online", "charts/success_rate": 0.1,
         "charts/episode_return": -3.0} for e in (10, 100)]
    (raw / "paper_maddpg" / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    drawn.clear()
    assert build.main(["--raw", str(raw), "--out", str(tmp_path)]) == 0
    assert drawn[paper_pwd] == {"pwd", "maddpg"}
    assert drawn["Paper's protocol, our choices (CPU): svl: exploring training episodes"] == {"svl", "maddpg"}
    assert drawn["Paper's protocol, our choices (CPU): maddpg: exploring training episodes"] == {"maddpg"}
    assert drawn[fewer] == {"pwd", "maddpg"}
    assert maddpg_rates[paper_pwd] == {0.1}  # paper_maddpg's, not main's
    assert maddpg_rates[fewer] == {0.5}  # main's, on fewer's schedule


def _online(algo, seed, episodes, success):
    return {"kind": "train", "algo": algo, "seed": seed, "episodes": episodes, "phase": "online",
            "charts/success_rate": success}


def test_the_span_table_averages_each_seeds_rows_per_span_then_the_seeds():
    # 200,000 episodes: the paper's spans; a row counts in the span its episode count ends in (start excluded).
    train = [{"kind": "train", "algo": "pwd", "seed": 0, "episodes": 0, "phase": "pretrain"}]  # pretraining: not a span
    for seed, shift in ((0, 0.0), (1, 0.2)):
        for e in (500, 1000, 2000, 4000, 8000, 15000, 30000, 80000, 120000, 200000):
            train.append(_online("pwd", seed, e, e / 200000 + shift))
    train += [_online("maddpg", 0, e, 0.1) for e in (1000, 2500, 5000, 10000, 20000, 50000, 100000, 150000, 200000)]
    head, rule, pwd, maddpg = build.span_table(train, 200000)
    assert head == ("| method | seeds | 0-1k | 1k-2.5k | 2.5k-5k | 5k-10k | 10k-20k | 20k-50k | 50k-100k | 100k-150k "
                    "| 150k-200k |")
    cells = pwd.split(" | ")
    assert cells[:2] == ["| PwD-MARL", "2"]
    # 0-1k: seed 0's rows at 500 and 1,000 average 0.00375, seed 1's 0.20375; the seeds' mean 0.10375.
    assert cells[2].startswith("0.104 [0.004, 0.204]")
    assert maddpg == "| MADDPG | 1 | " + " | ".join(["0.100"] * 9) + " |"


def test_the_span_table_joins_spans_some_run_has_no_row_in():
    # Chunks of ~300 episodes (the cpu schedule's 12,000): 0-60, 60-150 and 150-300 are empty for seed 1.
    train = [_online("pwd", 0, e, 0.5) for e in (200, 500, 1000, 2000, 4000, 7000, 10000, 12000)]
    train += [_online("pwd", 1, e, 0.3) for e in (350, 700, 1100, 2500, 5000, 8000, 11000, 12000)]
    head = build.span_table(train, 12000)[0]
    assert head == "| method | seeds | 0-600 | 600-1.2k | 1.2k-3k | 3k-6k | 6k-9k | 9k-12k |"
    assert build.span_table([], 12000) == []


def test_the_span_table_stops_at_the_episodes_every_run_reached():
    train = [_online("pwd", 0, e, 0.5) for e in range(250, 10300, 250)]  # stopped at 10,250 of 200,000
    train += [_online("maddpg", 0, e, 0.2) for e in range(250, 12300, 250)]
    head = build.span_table(train, 200000)[0]
    assert head == "| method | seeds | 0-1k | 1k-2.5k | 2.5k-5k | 5k-10k |"
    assert build.span_table([_online("pwd", 0, 500, 0.5)], 200000) == []  # not one whole span yet


def test_a_program_borrows_the_maddpg_runs_that_trained_furthest():
    rows = lambda algo, last: [_online(algo, 0, e, 0.5) for e in (100, last)]  # noqa: E731
    trains = {"paper_pwd": rows("pwd", 200000), "paper_early": rows("maddpg", 10000) + rows("pwd", 10000),
              "paper_maddpg": rows("maddpg", 200000), "main": rows("maddpg", 12000)}
    presets = {"paper_pwd": "paper", "paper_early": "paper", "paper_maddpg": "paper", "main": "cpu"}
    assert build.maddpg_curves("paper_pwd", trains, presets) == trains["paper_maddpg"]
    del trains["paper_maddpg"], presets["paper_maddpg"]
    assert build.maddpg_curves("paper_pwd", trains, presets) == rows("maddpg", 10000)  # the only one on its schedule
    assert build.maddpg_curves("paper_early", trains, presets) == []  # it has its own
    # Of two that trained as far, the one of the same backend: a CPU program is drawn beside CPU MADDPG runs.
    gpu_maddpg = [_online("maddpg", 1, e, 0.9) for e in (100, 200000)]
    trains |= {"paper_maddpg": rows("maddpg", 200000), "gpu_table2": gpu_maddpg + rows("pwd", 200000)}
    presets |= {"paper_maddpg": "paper", "gpu_table2": "paper"}
    backends = {"paper_pwd": "cpu", "paper_maddpg": "cpu", "gpu_table2": "gpu", "paper_early": "cpu", "main": "gpu"}
    assert build.maddpg_curves("paper_pwd", trains, presets, backends) == trains["paper_maddpg"]
    assert build.maddpg_curves("paper_pwd", trains, presets) == gpu_maddpg  # by name alone: gpu_table2 first
    backends["paper_pwd"] = "gpu"
    assert build.maddpg_curves("paper_pwd", trains, presets, backends) == gpu_maddpg
    # Only a program that explored as this one did lends: not one of the preset on another noise. A field an
    # older config.json does not record is not held against it.
    learners = {"paper_pwd": {"ou_sigma": 0.1, "tau": 0.01}, "gpu_table2": {"ou_sigma": 0.2},
                "paper_maddpg": {"ou_sigma": 0.1, "tau": 0.02}}
    assert build.maddpg_curves("paper_pwd", trains, presets, backends, learners) == trains["paper_maddpg"]
    learners["paper_maddpg"] = {"tau": 0.01}
    assert build.maddpg_curves("paper_pwd", trains, presets, backends, learners) == trains["paper_maddpg"]
    learners["paper_maddpg"]["noise"] = "ou"
    learners["paper_pwd"]["noise"] = "gaussian"
    assert build.maddpg_curves("paper_pwd", trains, presets, backends, learners) == rows("maddpg", 10000)
    assert build.backend({"device": "cpu"}) == "cpu" and build.backend({"device": "NVIDIA H200"}) == "gpu"
    assert build.backend({}) is None


def _write_programs(raw, programs):
    """Raw program folders from {name: (config.json, rows)}."""
    for name, (cfg, rows) in programs.items():
        (raw / name).mkdir(parents=True)
        (raw / name / "config.json").write_text(json.dumps(cfg))
        (raw / name / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")


def test_the_paper_protocol_table_pools_the_programs_on_that_protocol_and_only_those(tmp_path):
    raw = tmp_path / "raw"
    programs = {  # name: (config.json, rows)
        "paper_pwd": ({"preset": "paper"}, [_eval_row("pwd", s, p, e, v) for s, base in ((0, 0.9), (1, 0.92))
                                             for p, e, v in (("pretrain", 0, 0.7), ("episodes_100000", 100021, base),
                                                             ("final", 200000, base + 0.01))]),
        # A third seed part-way, in its own program: no final evaluation yet; checkpointing changes no number.
        "paper_pwd_s2": ({"preset": "paper", "protocol": {"checkpoint_seconds": 60.0}},
                         [_eval_row("pwd", 2, "pretrain", 0, 0.7), _eval_row("pwd", 2, "episodes_100000", 100000, 0.94)]),
        "paper_maddpg": ({"preset": "paper"}, [_eval_row("maddpg", 0, "final", 200000, 0.88)]),
        # Not the paper's protocol: another learner setting, other evaluation points, another preset or arena.
        "paper_early_ls20k": ({"preset": "paper", "learner": {"learning_starts": 20000}},
                              [_eval_row("pwd", 0, "final", 200000, 0.1)]),
        "paper_early": ({"preset": "paper", "protocol": {"eval_points": [250, 100000, 200000]}},
                        [_eval_row("pwd", 0, "final", 200000, 0.2)]),
        "main": ({"preset": "cpu"}, [_eval_row("pwd", 0, "final", 12000, 0.3)]),
        "paper_mine": ({"preset": "paper", "arena_sha256": "0" * 64}, [_eval_row("pwd", 0, "final", 200000, 0.4)]),
        # The GPU's minibatch order: a table of its own; with it and another change, in neither table.
        "gpu_table2": ({"preset": "paper", "learner": {"sample_first": True}},
                       [_eval_row("pwd", s, "final", 200000, v) for s, v in ((0, 0.95), (1, 0.97))]),
        # Seeds 5.. of the same program, as `study.py --first-seed 5` writes them: pooled with seeds 0-4.
        "gpu_table2_s5": ({"preset": "paper", "seed": 5, "learner": {"sample_first": True}},
                          [_eval_row("pwd", 5, "final", 200000, 0.99)]),
        "gpu_worse": ({"preset": "paper", "learner": {"sample_first": True}, "protocol": {"demo_setting": "worse"}},
                      [_eval_row("pwd", 0, "final", 200000, 0.5)]),
        # The paper's method (the `paper` preset as it is now): a table of its own; with a sweep, in none.
        "gpu_paper": ({"preset": "paper", "learner": PAPER_FORM}, [_eval_row("pwd", 0, "final", 200000, 0.0)]),
        "gpu_screening": ({"preset": "paper", "learner": PAPER_FORM, "sweep": ["noise=gaussian"]},
                          [_eval_row("pwd", 0, "final", 200000, 0.6)]),
    }
    _write_programs(raw, programs)
    assert build.main(["--raw", str(raw), "--out", str(tmp_path)]) == 0
    tables = (tmp_path / "tables.md").read_text()
    method = tables.split("## Tables II and III on the paper's method (preset `paper`)")[1].split("## ")[0]
    assert "pooled over the programs `gpu_paper`;" in method and "| PwD-MARL | 1 (0) | - | - | 0.000 |" in method
    section = tables.split("## Tables II and III on the paper's protocol with our choices\n")[1]
    section = section.split("## The demonstrations on")[0]  # then the tables of the demonstrations, then programs
    section, gpu = section.split("## Tables II and III on the paper's protocol with our choices as the `tuned`")
    assert "pooled over the programs `paper_maddpg`, `paper_pwd`, `paper_pwd_s2`;" in section
    assert ("| PwD-MARL | 3 (0, 1, 2) | 0.700 [0.700, 0.700] | 0.920 [0.900, 0.940] | 0.920 [0.910, 0.930] (2 of 3 runs)"
            " | 0.890 | 0.912 |") in section
    assert "| MADDPG | 1 (0) | - | - | 0.880 | 0.858 | 0.876 |" in section
    assert section.count("| PwD-MARL |") == 1  # the other programs' rows (0.1 to 0.4) pooled nowhere
    assert "`paper_protocol.png`" in section and (tmp_path / "paper_protocol.png").stat().st_size > 1000
    assert "pooled over the programs `gpu_table2`, `gpu_table2_s5`;" in gpu
    assert "| PwD-MARL | 3 (0, 1, 5) | - | - | 0.970 [0.950, 0.990] |" in gpu
    assert gpu.count("| PwD-MARL |") == 1 and "| MADDPG |" not in gpu
    assert "`paper_protocol_gpu.png`" in gpu and (tmp_path / "paper_protocol_gpu.png").stat().st_size > 1000
    # A config.json this mjflock cannot read: one sentence naming the file, not a traceback.
    (raw / "paper_maddpg" / "config.json").write_text(json.dumps({"preset": "paper", "learner": {"nope": 1}}))
    with pytest.raises(SystemExit, match=r"paper_maddpg/config.json holds settings this mjflock does not know: "
                                         r"learner\.nope\."):
        build.main(["--raw", str(raw), "--out", str(tmp_path)])


def test_the_demonstrations_table_sets_each_methods_sets_of_demonstrations_side_by_side(tmp_path):
    raw = tmp_path / "raw"
    programs = {  # name: (config.json, rows)
        "paper_pwd": ({"preset": "paper"}, [_eval_row("pwd", s, "final", 200000, v) for s, v in ((0, 0.9), (1, 0.92))]),
        "paper_maddpg": ({"preset": "paper"}, [_eval_row("maddpg", 0, "final", 200000, 0.88)]),
        "paper_pwd_no_rl": ({"preset": "paper"}, [_eval_row("pwd_no_rl", 0, "final", 200000, 0.5)]),  # one set only
        "paper_pwd_worse": ({"preset": "paper", "protocol": {"demo_setting": "worse"}},
                            [_eval_row("pwd", 0, "pretrain", 0, 0.77), _eval_row("pwd", 0, "final", 200000, 0.93)]),
        # Part-way: one of its two runs evaluated at 200,000 so far.
        "paper_pwd_fewer": ({"preset": "paper", "protocol": {"demo_episodes": 1500}},
                            [_eval_row("pwd", 0, "pretrain", 0, 0.55), _eval_row("pwd", 1, "pretrain", 0, 0.57),
                             _eval_row("pwd", 1, "final", 200000, 0.94)]),
        # The worse demonstrations and another learner setting: in no demonstrations table.
        "paper_pwd_worse_ls": ({"preset": "paper", "learner": {"learning_starts": 20000},
                                "protocol": {"demo_setting": "worse"}}, [_eval_row("pwd", 0, "final", 200000, 0.1)]),
        # The GPU's minibatch order on the standard demonstrations alone: one set, no GPU demonstrations table.
        "gpu_table2": ({"preset": "paper", "learner": {"sample_first": True}},
                       [_eval_row("pwd", 0, "final", 200000, 0.95)]),
    }
    _write_programs(raw, programs)
    assert build.main(["--raw", str(raw), "--out", str(tmp_path)]) == 0
    tables = (tmp_path / "tables.md").read_text()
    assert "## The demonstrations on the paper's protocol with our choices as the `tuned`" not in tables
    section = tables.split("## The demonstrations on the paper's protocol with our choices (")[1].split("## Program ")[0]
    assert ("pooled over the programs standard: `paper_maddpg`, `paper_pwd`, `paper_pwd_no_rl`; worse: "
            "`paper_pwd_worse`; fewer: 1,500 episodes: `paper_pwd_fewer`;") in section
    assert [line for line in section.splitlines() if line.startswith("| ") and "---" not in line][1:] == [
        "| PwD-MARL | standard | 2 | - | - | 0.910 [0.900, 0.920] |",
        "| PwD-MARL | worse | 1 | 0.770 | - | 0.930 |",
        "| PwD-MARL | fewer: 1,500 episodes | 2 | 0.560 [0.550, 0.570] | - | 0.940 (1 of 2 runs) |",
        "| MADDPG | none | 1 | - | - | 0.880 |",
    ]  # PwD no RL, on one set of demonstrations alone, has nothing to set beside
    assert (tmp_path / "demonstrations.png").stat().st_size > 1000
    assert not (tmp_path / "demonstrations_gpu.png").exists()


def test_the_force_critic_tables_pool_its_programs_once_per_run_on_the_papers_arena(tmp_path):
    pfc = {"preset": "paper_force_critic", "learner": PAPER_FORCE_CRITIC_FORM,
           "protocol": {"eval_points": [20000, 100000, 200000]}}  # an evaluation point more: still pooled
    points = (("episodes_20000", 20000), ("episodes_100000", 100000))
    programs = {  # name: (config.json, rows)
        "gpu_pfc": (pfc, [_eval_row(a, s, p, e, v) for a, v in (("pwd", 0.7), ("maddpg", 0.6)) for s in (0, 1)
                          for p, e in points]),
        # The same seeds stopped at 20,000 (one evaluation each): the runs above are counted, not these.
        "headroom_flocking": (pfc, [_eval_row(a, s, "episodes_20000", 20000, 0.1) for a in ("pwd", "maddpg")
                                    for s in (0, 1)]),
        # A seed no other program has: pooled.
        "gpu_pfc_s2": (pfc | {"seed": 2}, [_eval_row("pwd", 2, "episodes_100000", 100000, 0.8)]),
        "gpu_pfc_worse": (pfc | {"protocol": {"eval_points": [20000, 100000, 200000], "demo_setting": "worse"}},
                          [_eval_row("pwd", 0, "episodes_100000", 100000, 0.75)]),
        # Another arena: in neither table, and no paper columns beside it.
        "headroom_dense": (pfc | {"arena_sha256": "0" * 64}, [_eval_row("pwd", 5, "episodes_100000", 100000, 0.2)]),
    }
    _write_programs(tmp_path / "raw", programs)
    assert build.main(["--raw", str(tmp_path / "raw"), "--out", str(tmp_path)]) == 0
    tables = (tmp_path / "tables.md").read_text()
    pooled = tables.split("## Tables II and III on the paper's method with critics on forces")[1].split("## ")[0]
    assert "pooled over the programs `gpu_pfc`, `gpu_pfc_s2`;" in pooled
    assert "| PwD-MARL | 3 (0, 1, 2) | - | 0.733 [0.700, 0.800] | - | 0.890 | 0.912 |" in pooled
    assert "| MADDPG | 2 (0, 1) | - | 0.600 [0.600, 0.600] | - | 0.858 | 0.876 |" in pooled
    demos = tables.split("## The demonstrations on the paper's method with critics on forces")[1].split("## ")[0]
    assert "standard: `gpu_pfc`, `gpu_pfc_s2`; worse: `gpu_pfc_worse`;" in demos
    assert "| PwD-MARL | worse | 1 | - | 0.750 | - |" in demos
    dense = tables.split("## Program `headroom_dense`")[1].split("## ")[0]
    assert "paper success" not in dense and "paper success" in tables.split("## Program `gpu_pfc`")[1]


def test_copy_raw_keeps_the_rows_compressed_and_replaces_a_plain_copy(tmp_path):
    run = tmp_path / "runs" / "main"
    run.mkdir(parents=True)
    text = json.dumps(_eval_row("pwd", 0, "final", 12000, 0.7)) + "\n"
    (run / "metrics.jsonl").write_text(text)
    (run / "config.json").write_text("{}")
    old = tmp_path / "raw" / "main"
    old.mkdir(parents=True)
    (old / "metrics.jsonl").write_text("rows of an earlier copy\n")  # from before raw rows were compressed
    study.copy_raw("main", run, tmp_path / "raw")
    assert sorted(p.name for p in old.iterdir()) == ["config.json", "metrics.jsonl.gz"]
    assert gzip.decompress((old / "metrics.jsonl.gz").read_bytes()).decode() == text
    assert (run / "metrics.jsonl").read_text() == text  # the run folder is left as it was
