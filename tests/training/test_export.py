"""Exports of a run folder: TensorBoard event files read back record by record, marl-eval's JSON layout."""

import json
import struct
import subprocess
import sys
import venv
from collections import defaultdict
from pathlib import Path

import pytest
from tensorboardX.proto.event_pb2 import Event
from tensorboardX.record_writer import masked_crc32c

from training.export import ExportError, export_marl_eval, main, write_tensorboard

ROOT = Path(__file__).resolve().parents[2]


def _eval(seed, env_steps, point, success, ret, algo="pwd"):
    return {"kind": "eval", "algo": algo, "seed": seed, "episodes": env_steps // 50, "env_steps": env_steps,
            "point": point, "eval/success_rate": success, "eval/return": ret, "eval/flock_distance": 1.9,
            "eval/length": 47.0, "eval/force": 50.0}


def _train(seed, env_steps, ret, algo="pwd"):
    return {"kind": "train", "algo": algo, "seed": seed, "episodes": env_steps // 50, "env_steps": env_steps,
            "charts/episode_return": ret, "loss/critic": 0.5, "loss/actor": -1.0, "sps": 1000}


def _run(path, algo="pwd", arena="assets/flocking.xml", seeds=(0, 1), final=True, algos=None):
    """A run folder; ``algos``: the variants of one program (its rows interleaved, as training writes them)."""
    path.mkdir()
    algos = algos or (algo,)
    (path / "config.json").write_text(json.dumps({"algo": "+".join(algos), "arena": arena}))
    rows = []
    for s in seeds:
        for k, a in enumerate(algos):
            rows += [{"kind": "train", "algo": a, "seed": s, "episodes": 0, "env_steps": 0, "pretrain_steps": 50 * i,
                      "phase": "pretrain", "loss/bc": 1.0 / i} for i in (1, 2)]
            rows += [_eval(s, 0, "pretrain", 0.1 + s + k, -3.0, a), _train(s, 100, -2.5, a), _train(s, 200, -2.0, a),
                     _eval(s, 200, "episodes_4", 0.5 + s + k, [-1.5, -0.5], a)]
            if final:
                rows.append(_eval(s, 300, "final", 0.9 + s + k, -0.25, a))
    (path / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    return path


def _read_scalars(logdir):
    """Every scalar in a folder's event files, checking each TFRecord's length and data CRCs."""
    scalars = defaultdict(list)
    files = sorted(logdir.glob("events.out.tfevents.*"))
    for path in files:
        data, i = path.read_bytes(), 0
        while i < len(data):
            header = data[i:i + 8]
            (length,) = struct.unpack("Q", header)
            assert struct.unpack("I", data[i + 8:i + 12])[0] == masked_crc32c(header)
            body = data[i + 12:i + 12 + length]
            assert struct.unpack("I", data[i + 12 + length:i + 16 + length])[0] == masked_crc32c(body)
            i += 16 + length
            event = Event.FromString(body)
            for value in event.summary.value:
                scalars[value.tag].append((event.step, value.simple_value))
    return len(files), dict(scalars)


def test_tensorboard_one_run_per_algo_and_seed_read_back(tmp_path):
    run = _run(tmp_path / "run", algos=("pwd", "maddpg"))
    out = write_tensorboard(run)
    assert out == run / "tensorboard"
    assert sorted(p.name for p in out.iterdir()) == ["maddpg-seed0", "maddpg-seed1", "pwd-seed0", "pwd-seed1"]
    assert _read_scalars(out / "maddpg-seed1")[1]["eval/success_rate"][0] == (0, pytest.approx(2.1))
    n_files, scalars = _read_scalars(out / "pwd-seed1")
    assert n_files == 1
    assert scalars["pretrain/loss/bc"] == [(50, 1.0), (100, 0.5)], "pretraining rows on their own step axis"
    assert "loss/bc" not in scalars
    assert scalars["eval/success_rate"] == [(0, pytest.approx(1.1)), (200, pytest.approx(1.5)), (300, pytest.approx(1.9))]
    assert scalars["charts/episode_return"] == [(100, -2.5), (200, -2.0)]
    assert scalars["train/sps"] == [(100, 1000.0), (200, 1000.0)]
    assert scalars["eval/return"] == [(0, -3.0), (200, -1.0), (300, -0.25)], "a list is logged as its mean"
    assert not {"seed", "episodes", "env_steps", "train/seed", "eval/point"} & set(scalars)
    (earlier,) = (out / "pwd-seed1").glob("events.out.tfevents.*")
    earlier.rename(earlier.with_name("events.out.tfevents.1000000000.earlier-export"))
    write_tensorboard(run)
    assert _read_scalars(out / "pwd-seed1") == (n_files, scalars), "a second export must replace, not append"


def test_without_tensorboardx_the_export_says_what_to_install(tmp_path, monkeypatch):
    import sys

    run = _run(tmp_path / "run")
    monkeypatch.setitem(sys.modules, "tensorboardX", None)  # import fails as if it were not installed
    with pytest.raises(SystemExit, match=r"error: TensorBoard files need tensorboardX, which is not installed: "
                                         r"pip install 'mjflock\[tensorboard\]'"):
        main(["tensorboard", str(run)])
    assert not (run / "tensorboard").exists()


def test_marl_eval_layout(tmp_path):
    runs = [_run(tmp_path / "a"), _run(tmp_path / "b", algo="maddpg", arena="flocking", seeds=(0,))]
    data, pretrained = export_marl_eval(runs, tmp_path / "out" / "results.json")
    assert json.loads((tmp_path / "out" / "results.json").read_text()) == data
    assert list(data) == ["mjflock"] and list(data["mjflock"]) == ["flocking"]
    assert sorted(data["mjflock"]["flocking"]) == ["maddpg", "pwd"]
    assert sorted(data["mjflock"]["flocking"]["pwd"]) == ["seed_0", "seed_1"]
    seed1 = data["mjflock"]["flocking"]["pwd"]["seed_1"]
    assert list(seed1) == ["step_0", "step_1", "absolute_metrics"], "marl-eval reads the last key as absolute"
    assert [seed1[f"step_{i}"]["step_count"] for i in range(2)] == [200, 300], "the evaluation after pretraining is apart"
    assert seed1["step_0"] == {"step_count": 200, "success_rate": [1.5], "return": [-1.5, -0.5], "flock_distance": [1.9],
                               "length": [47.0], "force": [50.0]}
    assert seed1["absolute_metrics"] == {"success_rate": [1.9], "return": [-0.25], "flock_distance": [1.9],
                                         "length": [47.0], "force": [50.0]}
    assert pretrained == tmp_path / "out" / "results-pretrain.json"
    pretrain = json.loads(pretrained.read_text())["mjflock"]["flocking"]
    assert sorted(pretrain) == ["maddpg", "pwd"] and sorted(pretrain["pwd"]) == ["seed_0", "seed_1"]
    assert pretrain["pwd"]["seed_1"] == {
        "step_0": {"step_count": 0, "success_rate": [1.1], "return": [-3.0], "flock_distance": [1.9], "length": [47.0],
                   "force": [50.0]},
        "absolute_metrics": {"success_rate": [1.1], "return": [-3.0], "flock_distance": [1.9], "length": [47.0],
                             "force": [50.0]}}
    named, where = export_marl_eval(runs[:1], tmp_path / "named.json", env_name="env", task_name="wide",
                                    pretrain_out=tmp_path / "elsewhere.json")
    assert list(named["env"]) == ["wide"] and where == tmp_path / "elsewhere.json" and where.is_file()
    program, _ = export_marl_eval([_run(tmp_path / "program", algos=("pwd", "svl"))], tmp_path / "program.json")
    tasks = program["mjflock"]["flocking"]
    assert sorted(tasks) == ["pwd", "svl"] and sorted(tasks["svl"]) == ["seed_0", "seed_1"]
    assert tasks["svl"]["seed_1"]["absolute_metrics"]["success_rate"] == [pytest.approx(2.9)]
    assert tasks["pwd"]["seed_1"]["absolute_metrics"]["success_rate"] == [pytest.approx(1.9)]


def _drop_pretrain_evals(run, algo):
    """``run`` as if ``algo`` did not pretrain (MADDPG, MARLwD): no evaluation row at point "pretrain"."""
    rows = [json.loads(line) for line in (run / "metrics.jsonl").read_text().splitlines()]
    keep = [r for r in rows if not (r["algo"] == algo and r.get("point") == "pretrain")]
    (run / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in keep))
    return run


def test_every_run_gets_the_same_steps_whether_it_pretrains_or_not(tmp_path):
    """marl-eval indexes every run by the first one's steps; a method without pretraining has one evaluation less."""
    mixed = _drop_pretrain_evals(_run(tmp_path / "mixed", algos=("pwd", "maddpg")), "maddpg")
    data, pretrained = export_marl_eval([mixed], tmp_path / "mixed.json")
    runs = [run for algos in data["mjflock"].values() for seeds in algos.values() for run in seeds.values()]
    assert len(runs) == 4 and all(list(run) == list(runs[0]) for run in runs)
    assert sorted(json.loads(pretrained.read_text())["mjflock"]["flocking"]) == ["pwd"]
    assert export_marl_eval([_drop_pretrain_evals(_run(tmp_path / "none"), "pwd")], tmp_path / "none.json")[1] is None
    assert not (tmp_path / "none-pretrain.json").exists()


def test_the_papers_table2_exports_with_equal_steps_for_every_run(tmp_path):
    """The committed GPU run of Table II: PwD-MARL and SVL-MARL pretrain, MADDPG and MARLwD do not."""
    data, pretrained = export_marl_eval([ROOT / "results/raw/gpu_table2"], tmp_path / "table2.json")
    algos = data["mjflock"]["flocking"]
    assert sorted(algos) == ["maddpg", "marlwd", "pwd", "svl"]
    steps = {(algo, seed): list(run) for algo, seeds in algos.items() for seed, run in seeds.items()}
    assert len(steps) == 20 and len({tuple(s) for s in steps.values()}) == 1, steps
    assert list(steps["maddpg", "seed_0"]) == ["step_0", "step_1", "absolute_metrics"]
    assert all(run["step_0"]["step_count"] > 0 for seeds in algos.values() for run in seeds.values())
    pretrain = json.loads(pretrained.read_text())["mjflock"]["flocking"]
    assert sorted(pretrain) == ["pwd", "svl"] and all(len(seeds) == 5 for seeds in pretrain.values())


def test_runs_of_different_schedules_are_refused(tmp_path):
    early = _run(tmp_path / "early")
    late = _run(tmp_path / "late", algo="maddpg")
    rows = [json.loads(line) for line in (late / "metrics.jsonl").read_text().splitlines()]
    for r in rows:
        if r.get("point") == "episodes_4":
            r["point"] = "episodes_6"
    (late / "metrics.jsonl").write_text("".join(json.dumps(r) + "\n" for r in rows))
    with pytest.raises(ExportError, match=r"the same evaluation steps: pwd seed 0 on flocking has \['episodes_4', "
                                          r"'final'\], maddpg seed 0 on flocking .* has \['episodes_6', 'final'\]"):
        export_marl_eval([early, late], tmp_path / "x.json")


def test_corrupt_line_is_refused_with_its_number(tmp_path):
    run = _run(tmp_path / "run")
    lines = (run / "metrics.jsonl").read_text().splitlines()
    lines[2] = lines[2][:20]
    (run / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ExportError, match=r"metrics\.jsonl, line 3: not valid JSON"):
        write_tensorboard(run)
    with pytest.raises(SystemExit, match=r"line 3: not valid JSON"):
        main(["marl-eval", str(run), "--out", str(tmp_path / "x.json")])
    lines[2] = json.dumps({"kind": "train", "episodes": 3})
    (run / "metrics.jsonl").write_text("\n".join(lines) + "\n")
    with pytest.raises(ExportError, match=r"line 3: every row needs an integer \"seed\""):
        write_tensorboard(run)


def test_refuses_what_it_cannot_export(tmp_path):
    (tmp_path / "empty").mkdir()
    with pytest.raises(ExportError, match="has no metrics.jsonl"):
        write_tensorboard(tmp_path / "empty")
    unfinished = _run(tmp_path / "unfinished", final=False)
    with pytest.raises(ExportError, match="pwd seed 0 has no evaluation row with \"point\": \"final\""):
        export_marl_eval([unfinished], tmp_path / "x.json")
    done = _run(tmp_path / "done")
    with pytest.raises(ExportError, match="pwd seed 0 on flocking appears in both"):
        export_marl_eval([done, done], tmp_path / "x.json")


def test_cli(tmp_path, capsys):
    run = _run(tmp_path / "run")
    main(["tensorboard", str(run)])
    assert (run / "tensorboard" / "pwd-seed0").is_dir()
    main(["marl-eval", str(run), "--out", str(tmp_path / "r.json")])
    printed = capsys.readouterr().out
    assert "2 runs" in printed and f"wrote {tmp_path / 'r-pretrain.json'}: the evaluations after pretraining" in printed
    assert "seed_1" in json.loads((tmp_path / "r.json").read_text())["mjflock"]["flocking"]["pwd"]
    before = (tmp_path / "r.json").read_bytes()
    with pytest.raises(SystemExit, match=r"r.json already exists; pass --overwrite to replace it"):
        main(["marl-eval", str(run), "--out", str(tmp_path / "r.json")])
    assert (tmp_path / "r.json").read_bytes() == before
    with pytest.raises(SystemExit, match=r"r-pretrain.json already exists; pass --overwrite"):
        main(["marl-eval", str(run), "--out", str(tmp_path / "new.json"), "--pretrain-out",
              str(tmp_path / "r-pretrain.json")])
    main(["marl-eval", str(run), "--out", str(tmp_path / "r.json"), "--overwrite"])


def test_a_raw_folders_compressed_rows_export_as_the_plain_ones(tmp_path):
    import gzip

    plain = _run(tmp_path / "plain")
    packed = _run(tmp_path / "packed")
    (packed / "metrics.jsonl.gz").write_bytes(gzip.compress((packed / "metrics.jsonl").read_bytes()))
    (packed / "metrics.jsonl").unlink()
    export_marl_eval([plain], tmp_path / "plain.json")
    export_marl_eval([packed], tmp_path / "packed.json")
    assert (tmp_path / "plain.json").read_text() == (tmp_path / "packed.json").read_text()
    lines = gzip.decompress((packed / "metrics.jsonl.gz").read_bytes()).decode().splitlines()
    lines[2] = lines[2][:20]
    (packed / "metrics.jsonl.gz").write_bytes(gzip.compress("\n".join(lines).encode()))
    with pytest.raises(ExportError, match=r"metrics\.jsonl\.gz, line 3: not valid JSON"):
        write_tensorboard(packed)


MARL_EVAL_SCRIPT = """
import json, sys
from marl_eval.plotting_tools.plotting import aggregate_scores
from marl_eval.utils.data_processing_utils import create_matrices_for_rliable, data_process_pipeline
from marl_eval.utils.diagnose_data_errors import DiagnoseData

for path, algos in zip(sys.argv[1::2], sys.argv[2::2]):
    raw = json.load(open(path))
    checks = DiagnoseData(raw_data=raw).check_data()["mjflock"]
    assert all(checks[k] for k in ("valid_algorithms", "valid_runs", "valid_steps", "valid_metrics")), checks
    processed = data_process_pipeline(raw_data=raw, metrics_to_normalize=["return"])
    matrices, _ = create_matrices_for_rliable(processed, "mjflock", metrics_to_normalize=["return"])
    _, scores, _ = aggregate_scores(matrices, "success_rate", ["return"], tabular_results_file_path=path + ".scores")
    assert sorted(scores) == algos.split(","), scores
    print(path, {algo: s["IQM"] for algo, s in scores.items()})
print("ok")
"""


@pytest.mark.slow  # installs marl-eval 0.0.4 and its imports from the package index into a fresh venv (a minute or two)
def test_marl_evals_own_pipeline_reads_both_files(tmp_path):
    """marl-eval 0.0.4 as a new user installs it (``--no-deps``: its pandas pin has no wheel for our Python; arch,
    under rliable, needs pandas < 3): its DiagnoseData, data_process_pipeline, create_matrices_for_rliable and
    aggregate_scores go through the Table II export, where the methods that pretrain have an evaluation more."""
    env_dir = tmp_path / "venv"
    venv.EnvBuilder(system_site_packages=True, with_pip=False).create(env_dir)
    python = env_dir / "bin" / "python"
    pip = [sys.executable, "-m", "pip", "--python", str(python), "install", "-q"]
    for args in (["--no-deps", "id-marl-eval==0.0.4"], ["colorama", "colorcet", "seaborn", "pandas<3", "rliable",
                                                          "-c", str(ROOT / "constraints.txt")]):
        install = subprocess.run(pip + args, capture_output=True, text=True, timeout=900)
        assert install.returncode == 0, install.stderr[-3000:]
    main(["marl-eval", str(ROOT / "results/raw/gpu_table2"), "--out", str(tmp_path / "table2.json")])
    run = subprocess.run([str(python), "-c", MARL_EVAL_SCRIPT, str(tmp_path / "table2.json"), "MADDPG,MARLWD,PWD,SVL",
                          str(tmp_path / "table2-pretrain.json"), "PWD,SVL"], cwd=tmp_path, capture_output=True,
                         text=True, timeout=900, env={"PATH": "/usr/bin:/bin", "HOME": str(tmp_path), "MPLBACKEND": "Agg"})
    assert run.returncode == 0 and run.stdout.endswith("ok\n"), run.stdout[-2000:] + run.stderr[-3000:]
