"""A program over two processes (``--shard --distributed``, jax.distributed on localhost) ends as one process does."""

import json
import os
import socket
import subprocess
import sys

import pytest

COMMAND = [sys.executable, "-m", "training.compare", "--preset", "smoke", "--variants", "maddpg", "pwd"]
ENV = dict(os.environ, JAX_PLATFORMS="cpu")


def _two_processes(args):
    """Run ``COMMAND + args`` as processes 0 and 1 of one jax.distributed job; returns their outputs."""
    with socket.socket() as s:
        s.bind(("localhost", 0))
        port = s.getsockname()[1]
    procs = [subprocess.Popen(COMMAND + args + ["--shard", "--distributed", "--coordinator-address", f"localhost:{port}",
                                                "--num-processes", "2", "--process-id", str(i)],
                              stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=ENV) for i in range(2)]
    outs = [p.communicate(timeout=900) for p in procs]
    for p, (_, err) in zip(procs, outs, strict=True):
        assert p.returncode == 0, err[-3000:]
    return outs


def _rows(run_dir):
    return [{k: v for k, v in json.loads(line).items() if k not in ("wall_s", "run_s")}
            for line in (run_dir / "metrics.jsonl").read_text().splitlines()]


@pytest.mark.slow(reason="three commands of the smoke pipeline, two of them as two processes: about 10 minutes on "
                         "a 2-core CPU")
def test_two_processes_stopped_and_resumed_end_as_one_process(tmp_path):
    demos = ["--protocol.demo-path", str(tmp_path / "demos.npz")]
    single, double = tmp_path / "single", tmp_path / "double"
    p = subprocess.run(COMMAND + demos + ["--run-dir", str(single)], capture_output=True, text=True, env=ENV,
                       timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    first = _two_processes(demos + ["--run-dir", str(double), "--stop-after-episodes", "12"])
    assert "continue with" in first[0][1] and "continue with" not in first[1][1]  # process 0 speaks for both
    (out0, _), (out1, _) = _two_processes(["--resume", "--run-dir", str(double)])
    assert "| final |" in out0 and "| final |" not in out1  # the table, once
    ones, twos = (json.loads((d / "eval.json").read_text())["table"] for d in (single, double))
    assert [(e["algo"], e["point"], e["seeds"]) for e in ones] == [(e["algo"], e["point"], e["seeds"]) for e in twos]
    for a, b in zip(ones, twos, strict=True):
        for m in ("success_rate", "return", "flock_distance", "length", "force"):
            for x, y in zip(a[m]["per_seed"], b[m]["per_seed"], strict=True):
                assert abs(x - y) <= 1e-4 * max(1.0, abs(x)), (a["algo"], a["point"], m, x, y)
    # One writer: every row once (two writers would append each twice), and the same rows as one process's.
    r1, r2 = _rows(single), _rows(double)
    assert len(r1) == len(r2) and [(r["kind"], r["algo"], r["episodes"]) for r in r1] == \
        [(r["kind"], r["algo"], r["episodes"]) for r in r2]
    assert json.loads((double / "config.json").read_text())["distributed"] is True


PLACE = ["--coordinator-address", "localhost:1", "--num-processes", "2"]


@pytest.mark.parametrize("args,message", [
    (["--shard", "--distributed"], "--distributed needs --run-dir: every process must name the same run folder."),
    (["--num-processes", "2"], "--coordinator-address, --num-processes and --process-id go together"),
    (["--shard", "--distributed", "--run-dir", "r", *PLACE, "--process-id", "2"], "--process-id must lie in 0 to"),
])
def test_the_process_options_are_checked(args, message):
    from training.cli import parse

    with pytest.raises(SystemExit, match=message):
        parse(("pwd",), args)


def test_a_resumed_process_takes_its_place_from_its_command_line(tmp_path, capsys):
    from training.cli import parse
    from training.core.config import to_jsonable

    run_dir = tmp_path / "run"
    saved = parse(("pwd",), ["--preset", "smoke", "--shard", "--distributed", "--run-dir", str(run_dir), *PLACE,
                             "--process-id", "0"])
    run_dir.mkdir()
    (run_dir / "config.json").write_text(json.dumps(to_jsonable(saved)))
    cfg = parse(("pwd",), ["--resume", "--run-dir", str(run_dir), *PLACE, "--process-id", "1"])
    assert (cfg.process_id, cfg.distributed, cfg.preset) == (1, True, "smoke")
    assert "ignoring" not in capsys.readouterr().err
