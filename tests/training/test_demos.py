"""Demonstration datasets: contents, exact round trip, refusal of every kind of bad file, the CLI."""

import dataclasses
import json
import os
import stat
import zipfile

import jax
import numpy as np
import pytest
import tyro

import mjflock
from training import demos
from training.demos import DemoError

# 100 episodes in one chunk of 100: the compiled rollout is shared with tests/training/test_apf.py.
EPISODES, CHUNK = 100, 100


@pytest.fixture(scope="module")
def data(env):
    return demos.generate_demos(env, "standard", EPISODES, seed=0, chunk_size=CHUNK, verbose=False)


@pytest.fixture(scope="module")
def saved(data, tmp_path_factory):
    return demos.save_demos(data, tmp_path_factory.mktemp("demos") / "standard.npz")
NOT_AN_ARCHIVE = r"is not a demonstration file \(not an \.npz archive, or a truncated one\); pass the path of one"
UNREADABLE = "cannot be read as one .*: it is not a file of `python -m training.demos`, or it is truncated"


def rewrite(src, dst, drop=(), **replace):
    """Copy an .npz, leaving out ``drop`` and replacing arrays by name."""
    with np.load(src, allow_pickle=False) as f:
        arrays = {k: f[k] for k in f.files if k not in drop}
    arrays.update(replace)
    np.savez(dst, **arrays)
    return dst


def test_contents_are_consistent(env, data):
    n, t = env.num_agents, data.num_transitions
    assert data.obs.shape == data.next_obs.shape == (t, n, env.obs_size) and data.obs.dtype == np.float32
    assert data.action.shape == (t, n, 2) and np.all(np.abs(data.action) <= 1)
    assert data.reward.shape == (t, n)
    assert data.num_episodes == EPISODES and int(data.episode_length.sum()) == t
    last = data.episode_start + data.episode_length - 1
    ends = np.zeros(t, bool)
    ends[last] = True
    np.testing.assert_array_equal(data.terminated | data.truncated, ends)
    assert not np.any(data.terminated & data.truncated)
    np.testing.assert_array_equal(data.truncated[last], data.episode_length == env.default_params.max_steps)
    # Successful episodes end terminated; next_obs of a step is the next step's obs within an episode.
    assert np.all(data.terminated[last][data.episode_success])
    inner = ~ends[:-1]
    np.testing.assert_array_equal(data.next_obs[:-1][inner], data.obs[1:][inner])
    np.testing.assert_array_equal(data.episode[data.episode_start], np.arange(EPISODES))
    m = data.metadata
    assert m["arena"]["sha256"] == env.arena.sha256 and m["controller"]["setting"] == "standard"
    assert m["num_transitions"] == t and m["success_rate"] == pytest.approx(data.success_rate)
    assert m["params"]["max_steps"] == env.default_params.max_steps
    assert m["controller"]["gains"]["tangent_gain"] == pytest.approx(0.9)


def test_each_episode_starts_from_the_reset_of_its_key(env, data):
    """Episode e starts from env.reset(split(PRNGKey(seed), E)[e]) (the module docstring's convention)."""
    keys = jax.random.split(jax.random.PRNGKey(0), EPISODES)
    first = np.asarray(jax.vmap(env.reset)(keys).obs)
    np.testing.assert_allclose(data.obs[data.episode_start], first, rtol=1e-6, atol=1e-6)
    assert not np.allclose(first[0], first[1])  # different keys, different starts: an order mix-up would show


def test_round_trip_is_exact(env, data, saved):
    back = demos.load_demos(saved, env)
    for name, a in data.arrays().items():
        b = getattr(back, name)
        assert b.dtype == a.dtype, name
        np.testing.assert_array_equal(b, a, err_msg=name)
    assert back.metadata == data.metadata
    with np.load(saved, allow_pickle=False) as f:  # plain numpy opens it, metadata is JSON text
        assert json.loads(str(f["metadata"][()]))["format_version"] == demos.FORMAT_VERSION
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(saved.stat().st_mode) == 0o666 & ~umask  # as any file this user writes, not mkstemp's 0600


def test_refuses_truncated_file(env, saved, tmp_path):
    bad = tmp_path / "cut.npz"
    raw = saved.read_bytes()
    bad.write_bytes(raw[: len(raw) // 2])
    with pytest.raises(DemoError, match=NOT_AN_ARCHIVE):
        demos.load_demos(bad, env)


def test_refuses_garbage_bytes(env, tmp_path):
    bad = tmp_path / "garbage.npz"
    bad.write_bytes(np.random.default_rng(0).bytes(4096))
    with pytest.raises(DemoError, match=NOT_AN_ARCHIVE):
        demos.load_demos(bad, env)


def test_refuses_corrupt_member(env, saved, tmp_path):
    # A zip whose 'reward' member is not an array: the file opens, reading the array fails.
    bad = tmp_path / "member.npz"
    with zipfile.ZipFile(saved) as src, zipfile.ZipFile(bad, "w") as dst:
        for item in src.infolist():
            dst.writestr(item, b"not an array" if item.filename == "reward.npy" else src.read(item))
    with pytest.raises(DemoError, match=UNREADABLE):
        demos.load_demos(bad, env)


def test_refuses_missing_array(env, saved, tmp_path):
    with pytest.raises(DemoError, match="lacks array 'reward'"):
        demos.load_demos(rewrite(saved, tmp_path / "missing.npz", drop=("reward",)), env)
    other = tmp_path / "state.npz"  # another kind of .npz (a checkpoint's arrays have other names)
    np.savez(other, **{".nets.actor": np.zeros(3)})
    with pytest.raises(DemoError, match=r"state.npz is an \.npz archive but not a demonstration file \(no 'obs' or "):
        demos.load_demos(other, env)


def test_refuses_wrong_obs_size(env, data, saved, tmp_path):
    wider = np.concatenate([data.obs, data.obs[..., :1]], axis=-1)
    with pytest.raises(DemoError, match=r"has 'obs' of shape \(\d+, 3, 16\), expected \(T, 3, 15\)"):
        demos.load_demos(rewrite(saved, tmp_path / "wide.npz", obs=wider), env)


def test_refuses_other_arena(env, data, saved, tmp_path):
    meta = dict(data.metadata, arena=dict(data.metadata["arena"], sha256="0" * 64))
    bad = rewrite(saved, tmp_path / "arena.npz", metadata=np.array(json.dumps(meta)))
    with pytest.raises(DemoError, match="was made on another arena"):
        demos.load_demos(bad, env)


def test_refuses_other_params(env, saved):
    params = dataclasses.replace(env.default_params, d_arrive=2.0)
    with pytest.raises(DemoError, match="was made with Params.d_arrive = 3.0, this env uses 2.0"):
        demos.load_demos(saved, env, params)


def test_refuses_inconsistent_episodes(env, data, saved, tmp_path):
    lengths = data.episode_length.copy()
    lengths[0] += 1
    with pytest.raises(DemoError, match="episode indices that do not add up"):
        demos.load_demos(rewrite(saved, tmp_path / "len.npz", episode_length=lengths), env)


def test_refuses_missing_file(env, tmp_path):
    with pytest.raises(DemoError, match="no demonstration file at .*python -m training.demos"):
        demos.load_demos(tmp_path / "none.npz", env)


def test_refuses_to_overwrite(data, saved):
    before = saved.read_bytes()
    with pytest.raises(FileExistsError, match="already exists; pass --overwrite"):
        demos.save_demos(data, saved)
    assert saved.read_bytes() == before
    assert not [p for p in saved.parent.iterdir() if p.name.endswith(".tmp")]


def test_ensure_demos_loads_matching_file_and_refuses_another(env, data, saved):
    back = demos.ensure_demos(env, "standard", EPISODES, 0, path=saved)
    np.testing.assert_array_equal(back.obs, data.obs)
    with pytest.raises(DemoError, match="not the requested"):
        demos.ensure_demos(env, "standard", EPISODES, 1, path=saved)


def test_ensure_demos_makes_missing_file(env, tmp_path, capsys, monkeypatch):
    monkeypatch.chdir(tmp_path)
    made = demos.ensure_demos(env, "worse", EPISODES, seed=3)
    path = tmp_path / "data" / "demos" / f"flocking-worse-100-s3-{env.arena.sha256[:8]}.npz"
    assert path.is_file() and made.metadata["controller"]["setting"] == "worse"
    out = capsys.readouterr()
    assert "100 episodes" in out.out and "success rate" in out.out
    assert "100/100" in out.err  # the progress bar reached the end
    np.testing.assert_array_equal(demos.load_demos(path, env).action, made.action)


def test_default_path_tells_edited_arenas_apart(env, tmp_path):
    """An edited arena (or another file of the same name) gets demonstrations of its own, not the refusal of
    the first one's."""
    xml = (mjflock.ASSETS / "flocking.xml").read_text()
    copy = tmp_path / "flocking.xml"
    copy.write_text(xml.replace('<numeric name="map_size" data="36"/>', '<numeric name="map_size" data="38"/>'))
    edited = mjflock.load_arena(copy)
    assert edited.name == env.arena.name and edited.sha256 != env.arena.sha256
    a, b = (demos.default_path(arena, "standard", 3000, 0) for arena in (env.arena, edited))
    assert a != b and a.parent == b.parent == demos.DEMO_DIR
    copy.write_text(xml)
    assert a == demos.default_path(mjflock.load_arena(copy), "standard", 3000, 0)


def test_cli(env, tmp_path, capsys, monkeypatch):
    # The session env stands in for mjflock.make so that the compiled rollout is reused.
    monkeypatch.setattr(mjflock, "make", lambda arena, params=None: env)
    out = tmp_path / "cli.npz"
    args = tyro.cli(demos.Args, args=["--episodes", str(EPISODES), "--chunk-size", str(CHUNK), "--seed", "0",
                                      "--out", str(out)])
    assert demos.main(args) == out
    np.testing.assert_array_equal(demos.load_demos(out, env).obs,
                                  demos.generate_demos(env, "standard", EPISODES, 0, chunk_size=CHUNK,
                                                       verbose=False).obs)
    assert f"wrote {out}" in capsys.readouterr().out
    with pytest.raises(FileExistsError, match="already exists; pass --overwrite"):
        demos.main(args)
    demos.main(dataclasses.replace(args, overwrite=True))
    with pytest.raises(ValueError, match="unknown APF setting 'best'"):
        demos.main(dataclasses.replace(args, setting="best"))
