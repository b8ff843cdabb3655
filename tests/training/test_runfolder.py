"""The run folder's promise: a broken or missing piece gets one sentence naming it and the fix, before any training,
and nothing already written is changed."""

import json

import numpy as np
import pytest

from training.cli import parse
from training.core import runfolder
from training.core.config import PRESETS, RunConfig, config_from_json, to_jsonable


def _config(tmp_path, **changes) -> dict:
    protocol, learner = PRESETS["smoke"]
    return to_jsonable(RunConfig(preset="smoke", protocol=protocol, learner=learner, run_dir=str(tmp_path))) | changes


def test_a_value_of_the_wrong_kind_in_config_json_is_named(tmp_path):
    record = _config(tmp_path, num_seeds="two")
    (tmp_path / "config.json").write_text(json.dumps(record))
    with pytest.raises(SystemExit, match=r"config.json: num_seeds is 'two', not a value of its kind \(like 1\); "
                                         "restore the file"):
        parse(("pwd",), ["--resume", "--run-dir", str(tmp_path)])
    with pytest.raises(ValueError, match="protocol.eval_points is 7"):
        config_from_json(_config(tmp_path) | {"protocol": {"eval_points": 7}})
    with pytest.raises(ValueError, match="learner.hidden is 'big'"):
        config_from_json(_config(tmp_path) | {"learner": {"hidden": "big"}})
    assert (tmp_path / "config.json").read_text() == json.dumps(record)  # left as it was


def test_older_config_json_settings_are_read_where_they_are_now(tmp_path):
    old = _config(tmp_path)
    old.pop("xla"), old.pop("probe")
    old |= {"gpu_scheduling": "default", "gpu_dot_merger": False, "gpu_sample_first": True}
    old["learner"] = old["learner"] | {"critic_warmup": 7, "online_fresh_optimizer": True}
    cfg = config_from_json(old)
    assert (cfg.xla.scheduling, cfg.xla.dot_merger) == ("default", False)
    assert (cfg.probe.critic_warmup, cfg.probe.online_fresh_optimizer) == (7, True)


def test_a_checkpoint_without_its_config_sends_the_user_one_way(tmp_path):
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "state.npz").write_bytes(b"x")
    for resume in (True, False):
        with pytest.raises(FileNotFoundError, match="holds a checkpoint but no config.json .*restore config.json to "
                                                    "continue the run with --resume, or start a new run in another"):
            runfolder.check_folder(tmp_path, resume)
    with pytest.raises(SystemExit, match="holds a checkpoint: restore config.json"):
        parse(("pwd",), ["--resume", "--run-dir", str(tmp_path)])


def test_resuming_without_the_rows_says_what_is_missing(tmp_path):
    (tmp_path / "config.json").write_text("{}")
    (tmp_path / "checkpoints").mkdir()
    (tmp_path / "checkpoints" / "state.npz").write_bytes(b"x")
    with pytest.raises(FileNotFoundError, match="has a checkpoint but no metrics.jsonl .*restore metrics.jsonl"):
        runfolder.check_folder(tmp_path, resume=True)


def test_a_folder_that_cannot_be_written_is_refused_before_any_work(tmp_path):
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    with pytest.raises(PermissionError, match=r"notes.txt/run cannot be written \(Not a directory\): the run keeps "
                                              "its checkpoints and rows there; make it writable, or choose another"):
        runfolder.make_folder(a_file / "run", {"a": 1})
    assert a_file.read_text() == "mine"


def test_demonstrations_that_are_not_finite_are_refused(env, tmp_path):
    from training.demos import DemoError, ensure_demos, load_demos

    path = tmp_path / "demos.npz"
    ensure_demos(env, episodes=3, seed=0, path=path)
    with np.load(path) as f:
        arrays = {k: f[k] for k in f.files}
    arrays["reward"] = arrays["reward"].copy()
    arrays["reward"][1, 0] = np.nan
    broken = tmp_path / "broken.npz"
    np.savez(broken, **arrays)
    with pytest.raises(DemoError, match="has values in 'reward' that are not finite .*corrupt; make it with"):
        load_demos(broken, env)


def test_run_seconds_is_the_largest_run_s_of_the_rows_plain_or_packed(tmp_path):
    rows = [{"kind": "eval", "episodes": 0}, {"kind": "train", "run_s": 12.5}, {"kind": "train", "run_s": 40.0},
            {"kind": "eval", "episodes": 9}]
    runfolder.append_rows(tmp_path, rows[:1])
    assert runfolder.run_seconds(tmp_path) == 0.0  # no train row yet
    runfolder.append_rows(tmp_path, rows[1:])
    assert runfolder.run_seconds(tmp_path) == 40.0
    packed = tmp_path / "raw"
    packed.mkdir()
    runfolder.write_metrics_gz(packed, (tmp_path / "metrics.jsonl").read_text())
    assert runfolder.run_seconds(packed) == 40.0
