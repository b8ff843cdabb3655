"""Every method through the whole pipeline (smoke preset), checkpoint/resume equality, CLI errors."""

import dataclasses
import json
import re
import signal
import subprocess
import sys
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from training.cli import program as make_program
from training.cli import train
from training.core import checkpoint, runfolder
from training.core.config import PRESETS, RunConfig
from training.variants import VARIANTS


@pytest.fixture(scope="module")
def program(tmp_path_factory):
    protocol, learner = PRESETS["smoke"]
    demo = tmp_path_factory.mktemp("demos") / "demos.npz"
    cfg = RunConfig(preset="smoke", variants=tuple(VARIANTS), protocol=dataclasses.replace(protocol, demo_path=str(demo)),
                    learner=learner, run_dir=str(tmp_path_factory.mktemp("unused")))
    return make_program(cfg)


@pytest.fixture(scope="module")
def uninterrupted(program, tmp_path_factory):
    run_dir = tmp_path_factory.mktemp("full") / "run"
    return train(program.with_changes(run_dir=str(run_dir))), run_dir


def test_every_method_runs_and_evaluates(program, uninterrupted):
    results, run_dir = uninterrupted
    # The online and evaluation programs compiled during pretraining, and the run used them.
    ahead = {name: a for (name, f, _), a in program.programs.ahead.items() if f is getattr(program.programs, name)}
    assert set(ahead) == {"online", "evaluate"}  # (other tests wrap the programs: theirs are keyed apart)
    assert all(a.hits > 0 and a.error is None for a in ahead.values())
    points = {(e["algo"], e["point"]) for e in results["entries"]}
    for v in VARIANTS:
        assert (v, "final") in points and (v, "episodes_12") in points
        assert ((v, "pretrain") in points) == (VARIANTS[v].pretrain > 0)
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    assert {r["kind"] for r in rows} == {"train", "eval"}
    assert {r["algo"] for r in rows if r.get("phase") == "pretrain"} == {v for v, s in VARIANTS.items() if s.pretrain}
    assert all(r["episodes"] >= 24 for r in rows if r.get("point") == "final")
    cfg = json.loads((run_dir / "config.json").read_text())
    assert cfg["variants"] == list(VARIANTS) and cfg["preset"] == "smoke"
    assert (run_dir / "results.md").read_text().count("| final |") == len(VARIANTS)
    assert (run_dir / "curves.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_online_rows_stop_when_a_run_is_done_and_never_report_zero_for_no_episodes(program, uninterrupted):
    # The runs of a program finish at different chunks; one that is done writes no more rows, and a
    # chunk in which a run ended no episode has null episode statistics, not 0.
    _, run_dir = uninterrupted
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    target = program.cfg.protocol.episodes
    for v in VARIANTS:
        online = [r for r in rows if r["kind"] == "train" and r["phase"] == "online" and r["algo"] == v]
        assert online and sum(r["episodes"] >= target for r in online) == 1 and online[-1]["episodes"] >= target
        steps = [r["env_steps"] for r in online]
        assert steps == sorted(set(steps))  # every row is a chunk that ran
        for r in online:
            assert r["charts/success_rate"] is None or 0.0 <= r["charts/success_rate"] <= 1.0


def test_pretraining_changes_only_the_networks_it_should(program, uninterrupted):
    """After a pretraining chunk each run's actor and critic (and their targets) have moved exactly where its
    switches give them a loss: SVL-MARL's critic is not pretrained, MADDPG and MARLwD do not pretrain at all."""
    _, run_dir = uninterrupted
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    pre = {r["algo"]: r["pretrain_steps"] for r in rows if r.get("point") == "final"}
    for v, s in VARIANTS.items():
        assert pre[v] == (40 if s.pretrain > 0 else 0)
    start = program.initial_state()
    before = jax.tree.map(lambda x: np.asarray(x).copy(), start.nets)  # the chunk donates its input
    after, _ = program.programs.pretrain(start, program.make_demos(program.env, program.cfg.protocol), 20)
    for r, run in enumerate(program.runs):
        s = VARIANTS[run.variant]
        actor_moves = s.pretrain > 0 and (s.pretrain_rl > 0 or s.pretrain_bc > 0)
        critic_moves = s.pretrain > 0 and (s.pretrain_critic > 0 or s.pretrain_l2 > 0)
        for name, moves in (("actor", actor_moves), ("target_actor", actor_moves), ("critic", critic_moves),
                            ("target_critic", critic_moves)):
            pairs = list(zip(jax.tree.leaves(getattr(before, name)), jax.tree.leaves(getattr(after.nets, name)),
                             strict=True))
            if moves:
                assert not all(np.array_equal(a[r], np.asarray(b)[r]) for a, b in pairs), (run.label, name)
            else:  # a target follows its unchanged network: (1 - tau) x + tau x is x up to rounding
                exact = name in ("actor", "critic") or s.pretrain == 0
                for a, b in pairs:
                    if exact:
                        np.testing.assert_array_equal(a[r], np.asarray(b)[r], err_msg=f"{run.label} {name}")
                    else:
                        np.testing.assert_allclose(a[r], np.asarray(b)[r], rtol=1e-5, atol=1e-6,
                                                   err_msg=f"{run.label} {name}")


def test_pretraining_a_subset_of_runs_leaves_the_others_as_they_were(program):
    """The loop pretrains only the runs whose method pretrains: they get the updates the whole program would give
    them, and the others keep every leaf of their state, their random key included (a MADDPG run beside PwD-MARL
    is then the run it is alone)."""
    demos = program.make_demos(program.env, program.cfg.protocol)
    subset = tuple(r for r, run in enumerate(program.runs) if VARIANTS[run.variant].pretrain > 0)
    assert 0 < len(subset) < len(program.runs)
    start = program.initial_state()
    before = jax.tree.map(lambda x: np.asarray(x).copy(), start)
    every, every_met = program.programs.pretrain(program.initial_state(), demos, 20)
    some, some_met = program.programs.pretrain(start, demos, 20, subset)
    for r in range(len(program.runs)):
        for (path, a), b, c in zip(jax.tree_util.tree_leaves_with_path(before), jax.tree.leaves(some),
                                   jax.tree.leaves(every), strict=True):
            name = f"{program.runs[r].label} {jax.tree_util.keystr(path)}"
            if r in subset:
                np.testing.assert_allclose(np.asarray(b)[r], np.asarray(c)[r], rtol=1e-6, atol=1e-7, err_msg=name)
            else:
                np.testing.assert_array_equal(np.asarray(b)[r], a[r], err_msg=name)
        for k, m in some_met.items():
            if r in subset:
                np.testing.assert_allclose(np.asarray(m)[r], np.asarray(every_met[k])[r], rtol=1e-6, err_msg=k)
            else:
                assert np.asarray(m)[r] == 0, k


def test_resume_at_every_chunk_equals_uninterrupted_run(program, uninterrupted, tmp_path, capsys):
    full, _ = uninterrupted
    run_dir = tmp_path / "resumed"
    out = program.with_changes(run_dir=str(run_dir), stop_after_seconds=1e-9).run()
    err = capsys.readouterr().err
    assert f"stopped at --stop-after-seconds 1e-09 (the next chunk would have ended past it), checkpoint saved; " \
           f"continue with: python -m training.compare --run-dir {run_dir} --resume" in err
    calls = 1
    while out.get("stopped"):
        out = program.with_changes(run_dir=str(run_dir), resume=True, stop_after_seconds=1e-9).run()
        calls += 1
    assert calls >= 4  # stopped inside pretraining and inside the online phase
    assert out["entries"] == full["entries"]
    # Train rows time the command (wall_s, from 0 in each) and the run over its commands (run_s, growing).
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    train = [r for r in rows if r["kind"] == "train"]
    times = [(r["wall_s"], r["run_s"]) for r in train if (r["algo"], r["seed"]) == (train[0]["algo"], train[0]["seed"])]
    assert [t[1] for t in times] == sorted(t[1] for t in times)
    assert any(w1 < w0 for (w0, _), (w1, _) in zip(times, times[1:], strict=False))  # a resumed command began
    assert times[-1][1] > times[-1][0]


def test_stop_after_episodes_ends_after_the_evaluations_it_crossed_and_resumes_to_the_same_end(program, uninterrupted,
                                                                                                  tmp_path, capsys):
    full, _ = uninterrupted
    run_dir = tmp_path / "first-part"
    target = program.cfg.protocol.episodes  # 24 in the smoke preset, evaluated at 12
    out = program.with_changes(run_dir=str(run_dir), stop_after_episodes=12, tensorboard=True).run()
    assert out["stopped"] and out["signal"] is None
    assert "stopped after --stop-after-episodes 12 (every run has trained as many)" in capsys.readouterr().err
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    last = {}
    for r in rows:
        if r["kind"] == "train" and r["phase"] == "online":
            last[(r["algo"], r["seed"])] = r["episodes"]
    assert len(last) == len(VARIANTS) and min(last.values()) >= 12 and min(last.values()) < target
    assert {r["algo"] for r in rows if r.get("point") == "episodes_12"} == set(VARIANTS)
    assert not any(r.get("point") == "final" for r in rows)
    # A command killed after its checkpoint leaves rows (and TensorBoard points) that the resumed run writes again.
    from training.live import LiveTensorBoard

    ghost = dict(rows[-1], env_steps=10**9, **{"loss/critic": 123.0})
    runfolder.append_rows(run_dir, [ghost])
    LiveTensorBoard(run_dir).write([ghost])
    out = program.with_changes(run_dir=str(run_dir), resume=True, tensorboard=True).run()  # to the same end
    assert out["entries"] == full["entries"]
    live = _tensorboard(run_dir / "tensorboard")
    assert 123.0 not in [v for _, v in live[f"{ghost['algo']}-seed0"]["loss/critic"]]
    from training.export import write_tensorboard

    write_tensorboard(run_dir)
    assert _tensorboard(run_dir / "tensorboard") == live  # as if it had never stopped
    with pytest.raises(ValueError, match=r"stop_after_episodes .+ between 1 and protocol.episodes - 1 \(23\)"):
        program.with_changes(stop_after_episodes=target)


def _checkpointed(program, run_dir):
    """The state in ``run_dir``'s checkpoint, read as --resume reads it, its host record and a fresh state."""
    fresh = program.initial_state()
    saved, host = checkpoint.load(run_dir / "checkpoints" / "state.npz", fresh)
    return saved, host, fresh


def test_online_fresh_optimizer_starts_adam_over_after_pretraining(program, tmp_path):
    """With ``--probe.online-fresh-optimizer`` the runs' Adam step counts, read from the checkpoint, are their
    online updates alone; without it (the paper's way), they count the 40 pretraining updates too."""
    import copy

    def counts(prog, run_dir):
        prog.with_changes(run_dir=str(run_dir), stop_after_episodes=12).run()
        ts, host, _ = _checkpointed(prog, run_dir)
        assert host["phase"] == "online"
        return (np.asarray(ts.nets.actor_opt[0].count[:, 0]), np.asarray(ts.nets.critic_opt[0].count[:, 0]),
                np.asarray(ts.nets.updates), np.asarray(ts.pretrain_steps))

    fresh = copy.copy(program)
    fresh.learner = copy.copy(program.learner)  # start_online reads the config; the compiled chunks are shared
    fresh.learner.probe = dataclasses.replace(program.learner.probe, online_fresh_optimizer=True)
    actor, critic, updates, pre = counts(fresh, tmp_path / "fresh")
    assert pre.max() == 40 and np.all(updates > pre)  # pretrained runs made online updates since
    np.testing.assert_array_equal(actor, updates - pre)
    np.testing.assert_array_equal(critic, updates - pre)
    actor, _, updates, _ = counts(program, tmp_path / "carried")
    np.testing.assert_array_equal(actor, updates)


def _rows_without_times(run_dir):
    rows = [json.loads(line) for line in (run_dir / "metrics.jsonl").read_text().splitlines()]
    return [{k: v for k, v in r.items() if k not in ("wall_s", "run_s")} for r in rows]


@pytest.mark.parametrize("signum", [signal.SIGINT, signal.SIGTERM])
def test_a_signal_stops_the_run_at_the_chunk_boundary_with_a_checkpoint(program, uninterrupted, tmp_path, capsys, signum):
    """Ctrl-C (or a SIGTERM) during a chunk lets it end, saves a checkpoint and says how to continue; resumed, the
    run ends as an uninterrupted one."""
    full, full_dir = uninterrupted
    run_dir = tmp_path / "signalled"
    stopping = program.with_changes(run_dir=str(run_dir))
    real, calls = stopping.programs.online, []

    def online(*args):
        calls.append(1)
        if len(calls) == 2:
            signal.raise_signal(signum)  # arrives while the chunk is running
        return real(*args)

    stopping.programs = stopping.programs._replace(online=online)
    before = signal.getsignal(signum)
    out = stopping.run()
    assert out["stopped"] and out["signal"] == signum and len(calls) == 2  # that chunk ended, no other began
    err = capsys.readouterr().err
    name = signal.Signals(signum).name
    assert f"{name}: stopping at the end of this chunk" in err
    assert f"stopped by {name}, checkpoint saved; continue with: python -m training.compare --run-dir {run_dir} " \
           "--resume" in err
    assert signal.getsignal(signum) is before  # the handlers are put back
    out = program.with_changes(run_dir=str(run_dir), resume=True).run()
    assert out["entries"] == full["entries"]
    assert _rows_without_times(run_dir) == _rows_without_times(full_dir)


def test_stop_after_seconds_stops_before_a_chunk_that_would_end_past_the_limit():
    """The deadline judges the next chunk by the last one, and not by a phase's first (its compile)."""
    from training.core.stopping import Deadline as _Deadline

    now = [100.0]
    d = _Deadline(60.0, start=100.0, clock=lambda: now[0])
    d.phase()
    now[0] += 30.0  # the first chunk: a compile and the chunk
    d.lap()
    assert not d.passed()  # 30 s in; no estimate from a compile
    now[0] += 10.0
    d.lap()
    assert not d.passed()  # 40 s in, the next ends near 50
    now[0] += 12.0
    d.lap()
    assert d.passed()  # 52 s in, the next would end near 64: stop now, with 8 s to spare
    d.phase()  # a new phase compiles again: its first chunk is not judged by the last phase's
    assert not d.passed()
    now[0] += 9.0
    assert d.passed()  # past the limit itself
    assert not _Deadline(None, start=0.0, clock=lambda: 1e9).passed()


def test_resume_before_the_first_checkpoint_starts_the_run_over(program, uninterrupted, tmp_path, capsys):
    """A command killed before its first checkpoint leaves config.json and some rows; --resume starts it over."""
    full, full_dir = uninterrupted
    run_dir = tmp_path / "early"
    runfolder.make_folder(run_dir, program.with_changes(run_dir=str(run_dir))._record())
    (run_dir / "metrics.jsonl").write_text('{"kind": "train", "phase": "pretrain"}\n')
    out = program.with_changes(run_dir=str(run_dir), resume=True).run()
    assert "has no checkpoint yet; starting the run from its beginning" in capsys.readouterr().err
    assert out["entries"] == full["entries"]
    assert _rows_without_times(run_dir) == _rows_without_times(full_dir)


def test_a_run_refused_while_setting_up_leaves_no_folder(program, tmp_path):
    not_demos = tmp_path / "notes.json"
    not_demos.write_text('{"a": 1}')
    run_dir = tmp_path / "refused"
    bad = program.with_changes(run_dir=str(run_dir), protocol=dataclasses.replace(program.cfg.protocol,
                                                                                demo_path=str(not_demos)))
    with pytest.raises(ValueError, match="notes.json"):
        bad.run()
    assert not run_dir.exists()
    assert not_demos.read_text() == '{"a": 1}'  # the user's file is left as it was


def _tensorboard(folder):
    """Every scalar of every TensorBoard run under ``folder`` (``tensorboard/``), by run and tag."""
    from test_export import _read_scalars

    return {d.name: _read_scalars(d)[1] for d in sorted(folder.iterdir())} if folder.is_dir() else {}


def test_tensorboard_while_the_run_goes_on_and_every_evaluation_on_the_same_episodes(program, uninterrupted, tmp_path,
                                                                                    capsys):
    """One more run of the program (the compiled functions shared): --tensorboard writes event files after every
    chunk, the same an export of metrics.jsonl writes afterwards; the progress bar shows the last chunk's success
    and return; and every evaluation, of every run and at every point, is given the same key (the same episodes)."""
    from training.export import write_tensorboard

    _, run_dir = uninterrupted
    assert not (run_dir / "tensorboard").exists()  # off by default
    second = program.with_changes(run_dir=str(tmp_path / "tb"), tensorboard=True)
    keys, during = [], []

    def evaluate(ts, key, num_episodes, total_episodes):
        keys.append(np.asarray(jax.random.key_data(key)))
        during.append(_tensorboard(tmp_path / "tb" / "tensorboard"))  # what TensorBoard can show now
        return program.programs.evaluate(ts, key, num_episodes, total_episodes)

    second.programs = second.programs._replace(evaluate=evaluate)
    train(second)
    points = {json.loads(line).get("point") for line in (tmp_path / "tb" / "metrics.jsonl").read_text().splitlines()}
    assert len(keys) >= 3 and {"pretrain", "episodes_12", "final"} <= points
    assert all(np.array_equal(k, keys[0]) for k in keys)
    # After pretraining, its chunks are there; at 12 episodes, the online chunks before it.
    assert "pretrain/loss/critic" in during[0]["pwd-seed0"] and "charts/success_rate" not in during[0]["pwd-seed0"]
    assert "charts/success_rate" in during[1]["maddpg-seed0"] and "eval/success_rate" in during[1]["pwd-seed0"]
    live = _tensorboard(tmp_path / "tb" / "tensorboard")
    assert set(live) == {f"{v}-seed0" for v in VARIANTS}
    write_tensorboard(tmp_path / "tb")  # an export of the same rows, afterwards
    assert _tensorboard(tmp_path / "tb" / "tensorboard") == live
    assert re.search(r"online.*success \d\.\d\d, return -?\d+\.\d\d", capsys.readouterr().err)


def test_the_progress_note_is_the_mean_over_the_runs_that_ended_episodes():
    from training.core.loop import progress_note

    charts = {"charts/success_rate": np.array([0.5, np.nan, 1.0, 0.0]),
              "charts/episode_return": np.array([-1.0, np.nan, -3.0, 9.0])}
    assert progress_note(charts, np.array([True, True, True, False])) == "success 0.75, return -2.00"
    assert progress_note(charts, np.array([False, True, False, False])) is None


def test_run_folder_is_never_overwritten(program, uninterrupted):
    _, run_dir = uninterrupted
    with pytest.raises(FileExistsError, match="--resume"):
        program.with_changes(run_dir=str(run_dir)).run()


def test_corrupt_checkpoint_is_refused(tmp_path, monkeypatch):
    tree = {"a": jnp.zeros(3), "b": jnp.ones((2, 2), jnp.int32)}
    path = tmp_path / "state.npz"
    checkpoint.save(path, tree, {"phase": "online"})
    back, meta = checkpoint.load(path, tree)
    assert meta == {"phase": "online"}
    jax.tree.map(np.testing.assert_array_equal, back, tree)
    with pytest.raises(checkpoint.CheckpointError, match="different state layout"):
        checkpoint.load(path, {"a": jnp.zeros(3)})
    with pytest.raises(checkpoint.CheckpointError, match="shape"):
        checkpoint.load(path, {"a": jnp.zeros(4), "b": jnp.ones((2, 2), jnp.int32)})
    old = tmp_path / "old.npz"  # a checkpoint of an earlier format: its networks saw other input scaling
    monkeypatch.setattr(checkpoint, "FORMAT", 1)
    checkpoint.save(old, tree, {})
    monkeypatch.undo()
    with pytest.raises(checkpoint.CheckpointError,
                       match="format 1, this mjflock reads 5 .*agent diameters.*MARLwD.*one row.*its form.*train the run"):
        checkpoint.load(old, tree)
    path.write_bytes(path.read_bytes()[:100])
    with pytest.raises(checkpoint.CheckpointError, match="corrupt or truncated"):
        checkpoint.load(path, tree)


def test_load_part_reads_one_subtree_also_from_formats_whose_actors_are_ours(tmp_path, monkeypatch):
    tree = {"buffer": jnp.zeros(5), "nets": {"actor": {"w": jnp.arange(3.0)}, "critic": jnp.ones(2)}}
    actor = {"w": jax.ShapeDtypeStruct((3,), jnp.float32)}
    path = tmp_path / "state.npz"
    monkeypatch.setattr(checkpoint, "FORMAT", 3)  # written before the buffer became one array: same actors
    checkpoint.save(path, tree, {})
    monkeypatch.undo()
    back = checkpoint.load_part(path, actor, "['nets']['actor']", oldest=checkpoint.ACTORS_SINCE)
    np.testing.assert_array_equal(back["w"], [0.0, 1.0, 2.0])
    with pytest.raises(checkpoint.CheckpointError, match="has format 3, this mjflock reads 5 .*one row.*its form"):
        checkpoint.load(path, tree)  # a whole run cannot resume from it
    with pytest.raises(checkpoint.CheckpointError, match="has no \\['nets'\\]\\['policy'\\]\\['w'\\]"):
        checkpoint.load_part(path, actor, "['nets']['policy']", oldest=checkpoint.ACTORS_SINCE)
    with pytest.raises(checkpoint.CheckpointError, match="shape"):
        checkpoint.load_part(path, {"w": jax.ShapeDtypeStruct((4,), jnp.float32)}, "['nets']['actor']", oldest=2)
    monkeypatch.setattr(checkpoint, "FORMAT", 1)  # actors that saw other input scaling
    checkpoint.save(path, tree, {})
    monkeypatch.undo()
    with pytest.raises(checkpoint.CheckpointError, match="has format 1, this mjflock reads 2 to 5 .*agent diameters"):
        checkpoint.load_part(path, actor, "['nets']['actor']", oldest=checkpoint.ACTORS_SINCE)


def test_truncated_episodes_bootstrap_from_their_last_observation(program):
    # Start every env at step 99 so that the first online iteration truncates all that do not terminate.
    ts = program.initial_state()
    ts = ts.replace(env_state=ts.env_state.replace(t=jnp.full_like(ts.env_state.t, 99)))
    demos = program.make_demos(program.env, program.cfg.protocol)
    ts, _ = program.programs.online(ts, demos, program.cfg.protocol.chunk_online, program.cfg.protocol.episodes)
    data = jax.device_get(ts.buffer.data)
    first = slice(0, program.cfg.learner.num_envs)  # the rows of the first iteration
    trunc, term = data.truncated[:, first], data.terminated[:, first]
    assert trunc.sum() > 0 and not np.any(trunc & term)
    assert np.all(trunc | term)
    # A truncated row's next_obs is the episode's true last observation (moving), not the next reset (at rest).
    velocity = data.next_obs[:, first][..., -2:]
    assert np.all(np.abs(velocity[trunc]).sum(axis=(-1, -2)) > 0)


@pytest.mark.parametrize("args,message", [
    (["--learner.gamma", "1.5"], "invalid learner config (the --learner.* options): gamma must lie in [0, 1)."),
    (["--variants", "nope"], "unknown variant"),
    (["--protocol.episodes", "0"], "invalid protocol (the --protocol.* options): episodes must be at least 1."),
    (["--num-seeds", "0"], "num_seeds (--num-seeds) must be at least 1."),
    (["--preset", "huge"], "unknown --preset"),
    (["--xla.scheduling", "BOGUS"], "--xla.scheduling"),
])
def test_cli_refuses_nonsense(args, message):
    p = subprocess.run([sys.executable, "-m", "training.pwd", *args], capture_output=True, text=True, timeout=120)
    assert p.returncode != 0
    assert message in p.stderr and "Traceback" not in p.stderr


def test_gpu_scheduling_reaches_the_compiler():
    """XLA itself refuses a mode it does not know: the option is passed to it, not dropped (a CPU keeps the field)."""
    from training.core.xla import compiler_options

    assert compiler_options("default") is None
    assert int(jax.jit(lambda x: x + 1, compiler_options=compiler_options("CONCURRENT"))(1)) == 2
    with pytest.raises(Exception, match="not a valid enum value"):
        jax.jit(lambda x: x + 2, compiler_options=compiler_options("NO_SUCH_MODE"))(1)


def test_an_entry_point_trains_its_own_methods_and_points_elsewhere_for_others():
    """``python -m training.maddpg --variants pwd`` used to train PwD-MARL under MADDPG's name."""
    from training.cli import parse
    from training.variants import FAMILIES

    family = FAMILIES["training.pwd"]
    assert parse(("pwd",), ["--preset", "smoke", "--variants", "pwd", "pwd_no_bc", "pwd_online_bc"],
                 family=family).variants == ("pwd", "pwd_no_bc", "pwd_online_bc")
    with pytest.raises(SystemExit, match="trains maddpg; to train pwd .*training.compare --variants pwd"):
        parse(("maddpg",), ["--preset", "smoke", "--variants", "pwd"], family=FAMILIES["training.maddpg"])
    with pytest.raises(SystemExit, match="unknown variant"):  # a typo is named as one, not sent elsewhere
        parse(("pwd",), ["--preset", "smoke", "--variants", "pdw"], family=family)
    assert parse(("pwd",), ["--preset", "smoke", "--variants", "pwd", "maddpg"]).variants == ("pwd", "maddpg")


def test_no_gpu_dot_merger_reaches_the_compiler_options():
    from training.cli import parse
    from training.core.xla import compiler_options

    assert parse(("pwd",), ["--preset", "smoke"]).xla.dot_merger
    assert not parse(("pwd",), ["--preset", "smoke", "--xla.no-dot-merger"]).xla.dot_merger
    both = compiler_options("CONCURRENT", dot_merger=False)
    assert both == {"xla_gpu_command_buffer_scheduling_mode": "CONCURRENT", "xla_gpu_dot_merger_threshold_mb": 0}
    assert compiler_options("default", dot_merger=False) == {"xla_gpu_dot_merger_threshold_mb": 0}
    assert int(jax.jit(lambda x: x + 3, compiler_options=both)(1)) == 4  # XLA knows the option's name
    with pytest.raises(Exception, match="No such compile option"):  # as a misspelt name would be
        jax.jit(lambda x: x + 4, compiler_options={"xla_gpu_dot_merger_threshold_mbx": 0})(1)


def test_presets_set_the_update_order_the_same_on_every_backend_and_paper_is_the_papers_form():
    """The update order is a preset's value, recorded in config.json, whatever JAX's backend: 'tuned' draws the
    minibatches first (the GPU's fast order), 'paper' and 'cpu' store first as Algorithm 1 does; 'paper' has the
    paper's form (raw inputs, polar head, OU noise, noise-free evaluation), the others ours."""
    from training.cli import parse
    from training.core.config import PAPER_FORM
    from training.core.xla import compiler_options

    paper, tuned, cpu = (parse(("pwd",), ["--preset", p]) for p in ("paper", "tuned", "cpu"))
    assert (paper.learner.sample_first, tuned.learner.sample_first, cpu.learner.sample_first) == (False, True, False)
    assert {k: getattr(paper.learner, k) for k in PAPER_FORM} == PAPER_FORM
    assert (paper.learner.input_scaling, paper.learner.action_head, paper.learner.noise) == ("none", "polar", "ou")
    assert paper.learner.critic_action == "output"  # the paper's Q_i takes the actions
    forces = parse(("pwd",), ["--preset", "paper_force_critic"])
    assert dataclasses.replace(forces.learner, critic_action="output") == paper.learner
    assert forces.learner.critic_action == "force" and forces.protocol == paper.protocol
    for ours in (tuned, cpu):
        assert (ours.learner.input_scaling, ours.learner.action_head, ours.learner.noise) == ("fixed", "cartesian",
                                                                                              "gaussian")
    assert dataclasses.replace(tuned, preset="paper", learner=dataclasses.replace(
        tuned.learner, **PAPER_FORM)) == paper  # the two presets differ in their form alone
    assert paper.xla.scheduling == "CONCURRENT"
    assert compiler_options(paper.xla.scheduling, paper.xla.dot_merger) == {
        "xla_gpu_command_buffer_scheduling_mode": "CONCURRENT"}
    assert parse(("pwd",), ["--preset", "paper", "--learner.sample-first"]).learner.sample_first
    assert parse(("pwd",), ["--preset", "paper", "--xla.scheduling", "default"]).xla.scheduling == "default"


def test_cli_help_documents_options():
    p = subprocess.run([sys.executable, "-m", "training.pwd", "--help"], capture_output=True, text=True, timeout=120)
    assert p.returncode == 0 and p.stdout.lstrip().startswith("usage: python -m training.pwd ")
    for flag in ("--preset", "--variants", "--num-seeds", "--resume", "--protocol.pretrain-steps", "--learner.alpha-actor"):
        assert flag in p.stdout


def test_load_policy_and_replay_a_trained_run(program, uninterrupted, tmp_path):
    from training.policy import load_policy
    from viz import replay

    _, run_dir = uninterrupted
    env, pwd = load_policy(run_dir, seed=0, variant="pwd")
    _, maddpg = load_policy(run_dir, seed=0, variant="maddpg")
    obs = env.reset(jax.random.PRNGKey(0)).obs
    a = np.asarray(pwd(obs))
    assert a.shape == (env.num_agents, 2) and np.all(np.abs(a) <= 1) and hasattr(pwd, "lower")  # jitted
    np.testing.assert_array_equal(a, np.asarray(pwd(obs)))
    assert not np.allclose(a, np.asarray(maddpg(obs)))
    # The actor is the run's trained one: the whole checkpoint read back (checkpoint.load, as --resume reads it)
    # gives the same actions through the learner, and a fresh run's actors do not.
    saved, _, fresh = _checkpointed(program, run_dir)
    r = [(run.label, run.seed) for run in program.runs].index(("pwd", 0))
    trained, untrained = (jax.tree.map(lambda x: x[r], ts.nets.actor) for ts in (saved, fresh))
    np.testing.assert_allclose(a, np.asarray(program.learner.act(trained, obs)), rtol=1e-6, atol=1e-6)
    assert not np.allclose(a, np.asarray(program.learner.act(untrained, obs)))
    with pytest.raises(ValueError, match="not variant"):
        load_policy(run_dir, seed=7)
    out = replay.main(replay.Args(source="run", path=run_dir, episodes=(1,), out=tmp_path / "run.rrd"))
    assert out.exists() and out.stat().st_size > 0


def test_a_run_whose_arena_file_changed_is_refused_by_resume_and_load_policy(program, uninterrupted, tmp_path):
    import shutil

    from training.policy import load_policy

    _, run_dir = uninterrupted
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    record = json.loads((copy / "config.json").read_text())
    assert record["arena_sha256"] == program.env.arena.sha256
    record["arena_sha256"] = "0" * 64  # as if the arena file had been edited since the run was trained
    (copy / "config.json").write_text(json.dumps(record))
    before = {p.name: p.read_bytes() for p in copy.rglob("*") if p.is_file()}
    for attempt in (lambda: load_policy(copy), lambda: program.with_changes(run_dir=str(copy), resume=True).run()):
        with pytest.raises(ValueError, match=r"was trained on arena '.+' with sha256 000000000000\.\.\., but that file "
                                             r"now has .+: it has changed since; restore it"):
            attempt()
    assert {p.name: p.read_bytes() for p in copy.rglob("*") if p.is_file()} == before  # nothing touched


def test_a_relative_arena_path_is_found_from_another_folder_or_named_with_the_fix(program, uninterrupted, tmp_path,
                                                                                monkeypatch, capsys):
    import shutil

    from training.cli import parse
    from training.core.runfolder import run_arena

    _, run_dir = uninterrupted
    recorded = json.loads((run_dir / "config.json").read_text())["arena_path"]
    assert recorded == str(Path(program.env.arena.path).resolve())  # the file the run was built from
    started, elsewhere = tmp_path / "started", tmp_path / "elsewhere"
    started.mkdir(), elsewhere.mkdir()
    shutil.copy(recorded, started / "mine.xml")
    record = {"arena": "mine.xml", "arena_path": str(started / "mine.xml")}
    monkeypatch.chdir(started)
    assert run_arena(run_dir, record) == "mine.xml"  # as given, where it was given
    monkeypatch.chdir(elsewhere)
    assert run_arena(run_dir, record) == str(started / "mine.xml")
    assert "'mine.xml' is not found from" in capsys.readouterr().err
    assert run_arena(run_dir, {"arena": "flocking"}) == "flocking"
    (started / "mine.xml").unlink()
    with pytest.raises(FileNotFoundError, match=r"trained on arena 'mine.xml', which is neither an arena name nor a file "
                                                r"found from .+ nor at .+mine.xml, where it was when the run started: "
                                                r"run the command from the folder the run started in"):
        run_arena(run_dir, record)
    saved = RunConfig(preset="smoke", arena="mine.xml", run_dir=str(elsewhere))
    (elsewhere / "config.json").write_text(json.dumps(dataclasses.asdict(saved)))  # a folder from before arena_path
    with pytest.raises(SystemExit, match=r"--resume: .+ trained on arena 'mine.xml', which is neither .+ from .+elsewhere: "
                                         r"run the command"):
        parse(("pwd",), ["--resume", "--run-dir", str(elsewhere)])


def test_resume_says_which_flags_its_config_overrides(tmp_path, capsys):
    from training.cli import parse

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    saved = RunConfig(preset="smoke", num_seeds=2, run_dir=str(run_dir))
    (run_dir / "config.json").write_text(json.dumps(dataclasses.asdict(saved)))
    cfg = parse(("pwd",), ["--resume", "--run-dir", str(run_dir), "--num-seeds", "5", "--preset=cpu",
                           "--stop-after-seconds", "60", "--stop-after-episodes", "5"])
    assert (cfg.num_seeds, cfg.preset, cfg.stop_after_seconds, cfg.resume) == (2, "smoke", 60.0, True)
    assert cfg.stop_after_episodes == 5
    assert "ignoring --num-seeds, --preset" in capsys.readouterr().err
    parse(("pwd",), ["--resume", "--run-dir", str(run_dir)])
    assert "ignoring" not in capsys.readouterr().err


def test_resume_refuses_a_broken_config_json_and_a_file_as_run_folder_in_one_sentence(program, tmp_path):
    from training.cli import parse

    run_dir = tmp_path / "run"
    run_dir.mkdir()
    saved = dataclasses.asdict(RunConfig(preset="smoke", run_dir=str(run_dir)))
    for text, message in [
        ('{"preset": "smoke", ', r"config.json is not valid JSON \(.+\): it is the run's settings, .+ restore it"),
        ("[1, 2]", r"config.json: expected a JSON object of the run's settings, got list"),
        (json.dumps(saved | {"protocol": saved["protocol"] | {"warmup": 3}, "mjflock": "9.9"}),
         r"holds settings this mjflock does not know: protocol.warmup. It was written by mjflock 9.9; "
         r"use that version for this run folder"),
        (json.dumps(saved | {"num_envs": 4}), r"holds settings this mjflock does not know: num_envs\."),
    ]:
        (run_dir / "config.json").write_text(text)
        with pytest.raises(SystemExit, match=r"^error: --resume: .*" + message):
            parse(("pwd",), ["--resume", "--run-dir", str(run_dir)])
        assert (run_dir / "config.json").read_text() == text
    a_file = tmp_path / "notes.txt"
    a_file.write_text("mine")
    with pytest.raises(FileExistsError, match=r"--run-dir .+notes.txt is a file, not a folder; choose another"):
        program.with_changes(run_dir=str(a_file)).run()
    assert a_file.read_text() == "mine"


def test_a_diverged_run_leaves_its_metric_empty_and_the_others_summarized(program, tmp_path, capsys):
    from training.core.evaluate import METRICS

    rows = [{"algo": "pwd", "point": "final", "seed": s, "episodes": 24}
            | {f"eval/{m}": None if (s, m) == (1, "return") else 0.25 * (s + 1) for m in METRICS} for s in (0, 1)]
    out = runfolder.summarize(tmp_path, rows)
    (entry,) = out["entries"]
    assert entry["return"] == {"mean": None, "ci95": [None, None], "per_seed": [0.25, None]}
    assert entry["success_rate"]["mean"] == pytest.approx(0.375)
    assert "not finite" in (tmp_path / "results.md").read_text()
    assert json.loads((tmp_path / "eval.json").read_text())["table"][0]["return"]["mean"] is None
    assert "pwd at final: eval/return is not finite for seed(s) [1]" in capsys.readouterr().err


def test_a_chunk_without_ended_episodes_has_no_episode_statistics(program, tmp_path):
    from training.core.loop import episode_charts

    met = {"episodes_done": np.array([0.0, 4.0]), "success": np.array([0.0, 3.0]), "return": np.array([0.0, -2.0]),
           "length": np.array([0.0, 180.0])}
    charts = episode_charts(met)
    np.testing.assert_allclose([charts[k][1] for k in sorted(charts)], [45.0, -0.5, 0.75])  # length, return, success
    assert all(np.isnan(charts[k][0]) for k in charts)
    # Written as null, not 0 (the rows' writer, on a two-run program's rows).
    two = program.with_changes(run_dir=str(tmp_path / "rows"))
    two.runs = two.runs[:2]
    ts = type("TS", (), {"episodes": np.zeros(2, int), "env_steps": np.zeros(2, int), "pretrain_steps": np.zeros(2, int),
                         "nets": type("N", (), {"updates": np.zeros(2, int)})})
    rows = two._rows("train", ts, charts, {"phase": "online"})
    assert [r["charts/success_rate"] for r in rows] == [None, 0.75]
    assert json.loads(json.dumps(rows[0]))["charts/episode_length"] is None


def test_evaluate_scores_every_run_on_another_arena_and_refuses_another_flock(uninterrupted, tmp_path, capsys):
    from training import evaluate
    _, run_dir = uninterrupted
    result = evaluate.evaluate_folder(run_dir, "dense", episodes=4, progress=False)
    assert {m["algo"] for m in result["methods"]} == set(VARIANTS) and result["arena"].endswith("dense.xml")
    # Each run's numbers are its own policy's: the methods' differ.
    scores = {(r["algo"], r["seed"]): (r["success_rate"], r["return"]) for r in result["runs"]}
    assert len(scores) == len(result["runs"]) and scores[("pwd", 0)] != scores[("maddpg", 0)]
    with pytest.raises(ValueError, match=r"has 6 agents with 21 observations each, but the policies .* 3 agents"):
        evaluate.evaluate_folder(run_dir, "swarm6", episodes=4, progress=False)
    out = tmp_path / "scores.json"
    assert evaluate.main([str(run_dir), "--episodes", "2", "--out", str(out)]) == 0
    assert json.loads(out.read_text())["episodes"] == 2 and "| pwd |" in capsys.readouterr().out
    assert evaluate.main([str(run_dir), "--episodes", "2", "--out", str(out)]) == 2  # an existing file is kept


def test_a_run_trained_on_other_task_numbers_is_loaded_and_scored_with_them(uninterrupted, tmp_path, monkeypatch):
    import shutil

    from training import evaluate
    from training.policy import load_policies

    _, run_dir = uninterrupted
    copy = tmp_path / "run"
    shutil.copytree(run_dir, copy)
    record = json.loads((copy / "config.json").read_text())
    record["env"]["max_steps"] = 7  # as `--env.max-steps 7` records it
    (copy / "config.json").write_text(json.dumps(record))
    assert load_policies(copy).env.default_params.max_steps == 7
    made, real = [], evaluate.mjflock.make

    def make(arena, params=None):  # another arena plays the run's task, not the paper's
        if arena != "dense":
            return real(arena, params)
        made.append(params)
        raise RuntimeError("enough")

    monkeypatch.setattr(evaluate.mjflock, "make", make)
    with pytest.raises(RuntimeError, match="enough"):
        evaluate.evaluate_folder(copy, "dense", episodes=2, progress=False)
    assert made[0].max_steps == 7


@pytest.mark.slow  # a training program of its own (a set's env): about two minutes on a 2-core CPU
def test_a_run_trains_on_a_set_of_arenas_resumes_and_is_scored_on_a_held_out_one(tmp_path):
    from mjflock import arenas
    from training import evaluate
    from training.cli import parse

    other = tmp_path / "open.xml"
    other.write_text(arenas.build(walls=False, map_size=30.0, round_obstacles=2, square_obstacles=7))
    run_dir = tmp_path / "run"
    flags = ["--preset", "smoke", "--variants", "maddpg", "pwd", "--arena", f"flocking,{other}",
             "--protocol.demo-path", str(tmp_path / "demos.npz"), "--run-dir", str(run_dir)]
    prog = make_program(parse(("maddpg", "pwd"), flags))
    assert prog.env.arena.name == "flocking+open"
    train(prog.with_changes(stop_after_episodes=12))
    resumed = parse(("maddpg", "pwd"), ["--resume", "--run-dir", str(run_dir)])
    assert resumed.arena == f"flocking,{other}"  # the set comes back from config.json
    results = train(make_program(resumed))
    assert {e["algo"] for e in results["entries"] if e["point"] == "final"} == {"maddpg", "pwd"}
    record = json.loads((run_dir / "config.json").read_text())
    assert record["arena_sha256"] == prog.env.arena.sha256
    scored = evaluate.evaluate_folder(run_dir, "dense", episodes=4, progress=False)
    assert scored["trained_on"] == prog.env.arena.path and {m["algo"] for m in scored["methods"]} == {"maddpg", "pwd"}
