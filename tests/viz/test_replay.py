"""The replay CLI: a demonstration file shown in its arena, the APF source, and refused arguments."""

import dataclasses
import functools
import subprocess
import sys
import types

import numpy as np
import pytest
import tyro
from rerun.chunk import RrdReader

from training import demos as demo_files
from viz import replay


def save_rollout_as_demos(env, rollout, path):
    """The shared rollout written in training.demos's file format: its episodes came from
    ``reset_batch(PRNGKey(key), E)``, which is the format's convention for episode e with seed ``key``."""
    traj = rollout.traj
    obs = np.swapaxes(np.asarray(rollout.states.obs), 0, 1)
    action = np.clip(np.asarray(rollout.policy(obs[:, :-1])), -1, 1)
    term = np.asarray(rollout.steps.terminated).T
    trunc = np.asarray(rollout.steps.truncated).T
    take = lambda a: np.concatenate([a[e, :n] for e, n in enumerate(traj.length)])  # noqa: E731
    length = traj.length.astype(np.int32)
    params = {f.name: np.asarray(getattr(env.default_params, f.name)).item()
              for f in dataclasses.fields(env.default_params)}
    metadata = {"format_version": demo_files.FORMAT_VERSION,
                "arena": {"name": env.arena.name, "path": env.arena.path, "sha256": env.arena.sha256},
                "params": params, "seed": rollout.key, "num_episodes": rollout.episodes,
                "num_transitions": int(length.sum())}
    data = demo_files.Demos(
        obs=take(obs[:, :-1]), action=take(action), reward=take(traj.reward.astype(np.float32)), next_obs=take(obs[:, 1:]),
        terminated=take(term), truncated=take(trunc), episode=np.repeat(np.arange(rollout.episodes, dtype=np.int32), length),
        episode_start=np.concatenate([[0], np.cumsum(length)[:-1]]).astype(np.int64), episode_length=length,
        episode_success=traj.success, metadata=metadata)
    return demo_files.save_demos(data, path)


def agent_rows(path):
    chunk = next(c for c in RrdReader(path).stream() if c.entity_path == "/world/agents")
    return np.array(chunk.to_record_batch().column("Points3D:positions").to_pylist(), dtype=float)


def test_demos_replay_places_the_dataset_in_its_arena(env, rollout, tmp_path, read_rrd, capsys):
    path = save_rollout_as_demos(env, rollout, tmp_path / "demos.npz")
    args = tyro.cli(replay.Args, args=["--source", "demos", "--path", str(path), "--episodes", "2", "0",
                                       "--out", str(tmp_path / "d.rrd")])
    out = replay.main(args)
    assert f"rerun {out}" in capsys.readouterr().out
    traj = rollout.traj
    got = read_rrd(out)
    assert got.rows["/world/agents"] == int(traj.length[[2, 0]].sum()) + 2
    assert got.rows["/world/obstacles/round"] == 2 + 1 and got.rows["/world/walls/square"] == 1
    pos = agent_rows(out)  # (states, n, 3), episode 2 first
    np.testing.assert_allclose(pos[0, :, :2], traj.pos[2, 0], atol=1e-4)
    np.testing.assert_allclose(pos[traj.length[2] + 1, :, :2], traj.pos[0, 0], atol=1e-4)
    np.testing.assert_allclose(pos[traj.length[2], :, :2], traj.pos[2, traj.length[2]], atol=1e-4)

    flat = replay.main(dataclasses.replace(args, layouts=False, out=tmp_path / "flat.rrd"))
    rows = read_rrd(flat).rows
    assert "/world/obstacles/round" not in rows and "/world/map" not in rows
    np.testing.assert_allclose(agent_rows(flat)[0, :, :2], traj.pos[2, 0] - traj.target[2], atol=1e-4)
    held = len(traj.length)
    with pytest.raises(replay.ReplayError, match=rf"--episodes 0 {held}: .*demos.npz holds episodes 0 to {held - 1}; "):
        replay.main(dataclasses.replace(args, episodes=(0, held), out=tmp_path / "none.rrd"))
    assert not (tmp_path / "none.rrd").exists()


def test_bad_arguments_are_refused_before_any_work(tmp_path):
    Args = functools.partial(replay.Args, out=tmp_path / "r.rrd")
    with pytest.raises(replay.ReplayError, match="one positive number of episodes"):
        replay.main(Args(source="apf", episodes=(1, 2)))
    with pytest.raises(replay.ReplayError, match="needs --path"):
        replay.main(Args(source="demos"))
    with pytest.raises(replay.ReplayError, match="needs --path: the run folder"):
        replay.main(Args(source="run"))
    with pytest.raises(replay.ReplayError, match="no demonstration file"):
        replay.main(Args(source="demos", path=tmp_path / "missing.npz"))
    with pytest.raises(ValueError, match="unknown APF setting"):
        replay.main(Args(source="apf", setting="best"))
    notes = tmp_path / "notes.json"
    notes.write_text('{"a": 1}')
    with pytest.raises(replay.ReplayError, match=r"notes.json is not a demonstration file \(not an \.npz archive"):
        replay.main(Args(source="demos", path=notes))
    other = tmp_path / "state.npz"
    np.savez(other, **{".nets.actor": np.zeros(3)})
    with pytest.raises(replay.ReplayError, match=r"^\S+state.npz is an \.npz archive but not a demonstration file"):
        replay.main(Args(source="demos", path=other))
    with pytest.raises(replay.ReplayError, match=r"--arena does not apply to --source run \(it reads --episodes, "):
        replay.main(Args(source="run", path=tmp_path, arena="corridor"))
    with pytest.raises(replay.ReplayError, match=r"--seed does not apply to --source apf"):
        replay.main(Args(source="apf", seed=5))
    existing = tmp_path / "old.rrd"
    existing.write_bytes(b"an earlier replay")
    with pytest.raises(ValueError, match=r"old.rrd already exists; pass --overwrite to replace it"):
        replay.main(replay.Args(source="apf", episodes=(1,), out=existing))
    assert existing.read_bytes() == b"an earlier replay"
    with pytest.raises(ValueError, match=r"is a folder; give a file name"):
        replay.main(replay.Args(source="apf", episodes=(1,), out=tmp_path))
    with pytest.raises(ValueError, match=r"this command writes \.rrd, \.png, \.gif, \.mp4 files"):
        replay.main(replay.Args(source="apf", episodes=(1,), out=tmp_path / "replay.jpg"))


def test_cli_names_a_missing_run_folder_in_one_line(tmp_path):
    p = subprocess.run([sys.executable, "-m", "viz.replay", "--source", "run", "--path", str(tmp_path / "nope")],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 1 and "Traceback" not in p.stderr
    assert p.stderr.strip().splitlines()[-1] == f"error: {tmp_path / 'nope'} is not a run folder (no config.json); " \
                                               "pass the folder training wrote."
    assert "warp" not in p.stdout + p.stderr  # mjflock's import keeps MJX's lines about its absent warp backend out


@pytest.mark.slow
def test_apf_replay_writes_the_asked_episodes(tmp_path, read_rrd):
    out = replay.main(replay.Args(source="apf", episodes=(2,), out=tmp_path / "apf.rrd"))
    assert read_rrd(out).rows["/episode/success"] == 2


def test_run_replay_records_the_policy_load_policy_returns(env, rollout, tmp_path, read_rrd, monkeypatch):
    # training/policy.py's load_policy(run_dir, seed) -> (env, policy_fn), stood in for by the shared rollout's policy.
    asked = []
    fake = types.ModuleType("training.policy")
    fake.load_policy = lambda run_dir, seed=0: asked.append((run_dir, seed)) or (env, rollout.policy)
    monkeypatch.setitem(sys.modules, "training.policy", fake)
    args = tyro.cli(replay.Args, args=["--source", "run", "--path", str(tmp_path), "--seed", "2",
                                       "--key", str(rollout.key), "--out", str(tmp_path / "run.rrd")])
    got = read_rrd(replay.main(args))
    assert asked == [(tmp_path, 2)]
    assert got.rows["/episode/success"] == rollout.episodes  # the default: 3 episodes
    assert got.rows["/world/agents"] == int((rollout.traj.length + 1).sum())  # same key, same episodes


def test_run_replay_draws_a_picture_and_an_animation_by_the_out_suffix(env, rollout, tmp_path, monkeypatch):
    import imageio_ffmpeg
    from PIL import Image

    fake = types.ModuleType("training.policy")
    fake.load_policy = lambda run_dir, seed=0: (env, rollout.policy)
    monkeypatch.setitem(sys.modules, "training.policy", fake)
    for name in ("run.png", "run.gif"):
        out = replay.main(replay.Args(source="run", path=tmp_path, key=rollout.key, out=tmp_path / name))
        with Image.open(out) as im:
            assert im.format == ("PNG" if name.endswith("png") else "GIF")
    out = replay.main(replay.Args(source="run", path=tmp_path, key=rollout.key, out=tmp_path / "run.mp4"))
    reader = imageio_ffmpeg.read_frames(str(out))
    assert next(reader)["size"] == (480, 480)
    assert sum(1 for _ in reader) == int(rollout.traj.length[0]) + 1
    monkeypatch.setitem(sys.modules, "imageio_ffmpeg", None)  # as if not installed: said before any simulating
    monkeypatch.setattr(replay, "replay_run", lambda args: pytest.fail("simulated before refusing"))
    with pytest.raises(ValueError, match=r"an MP4 needs ffmpeg.*pip install 'mjflock\[video\]'"):
        replay.main(replay.Args(source="run", path=tmp_path, key=rollout.key, out=tmp_path / "other.mp4"))
