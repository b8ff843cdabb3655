"""Learning-curve plots from tiny synthetic run folders."""

import json
import struct

import numpy as np
import pytest
import tyro

from training.core.outputs import OutputError
from viz import plots


def write_run(folder, algo, rows):
    folder.mkdir(parents=True)
    (folder / "config.json").write_text(json.dumps({"algo": algo}))
    (folder / "metrics.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return folder


def eval_row(seed, episodes, success, ret, **extra):
    return {"kind": "eval", "seed": seed, "episodes": episodes, "eval/success_rate": success, "eval/return": ret,
            "eval/flock_distance": 1.8, "eval/length": 47, "eval/force": 50, **extra}


@pytest.fixture
def runs(tmp_path):
    a = write_run(tmp_path / "pwd", "pwd", [
        eval_row(0, 0, 0.2, -3.0), eval_row(1, 0, 0.4, -1.0), {"kind": "train", "loss/critic": 0.5},
        eval_row(0, 100, 0.6, -0.5), eval_row(1, 100, 0.8, 0.5),
        eval_row(0, 100, 0.5, -0.2, algo="maddpg"),  # a folder may hold several algorithms
    ])
    b = write_run(tmp_path / "maddpg", "maddpg", [eval_row(3, 0, 0.1, -4.0), eval_row(3, 100, 0.7, -1.0)])
    return a, b


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and data[12:16] == b"IHDR"
    return struct.unpack(">II", data[16:24])


def test_the_shaded_interval_is_the_tables_bootstrap_interval():
    """Figures and tables (results.md, results/tables.md) give one interval for the same seeds."""
    from training.core.stats import bootstrap_ci

    values = [0.2, 0.4, 0.9]
    mean, low, high = plots.interval(values)
    assert mean == pytest.approx(0.5) and (low, high) == bootstrap_ci(values)
    assert 0.2 <= low < mean < high <= 0.9  # a percentile interval of resampled means stays inside the data
    assert np.isnan(plots.interval([0.5])[1])  # one seed: nothing to shade
    rows = [{"algo": "pwd", "seed": s, "episodes": 100, "eval/success_rate": v} for s, v in enumerate(values)]
    np.testing.assert_allclose(plots.curves(rows, "eval/success_rate")["pwd"], [[100, mean, low, high, 3]])


def test_curves_group_by_algorithm_and_seed(runs):
    rows = plots.load_runs(runs)
    assert len(rows) == 7
    c = plots.curves(rows, "eval/success_rate")
    assert sorted(c) == ["maddpg", "pwd"]
    np.testing.assert_allclose(c["pwd"][:, [0, 1, 4]], [[0, 0.3, 2], [100, 0.7, 2]])
    # maddpg: seed 3 of one folder and seed 0 of the other are two seeds at 100 episodes
    np.testing.assert_allclose(c["maddpg"][:, [0, 1, 4]], [[0, 0.1, 1], [100, 0.6, 2]])


def test_cli_writes_a_png_of_the_expected_size(runs, tmp_path):
    out = tmp_path / "figs" / "fig.png"
    args = tyro.cli(plots.Args, args=[str(runs[0]), str(runs[1]), "--out", str(out), "--dpi", "50"])
    assert plots.main(args) == out
    assert png_size(out) == (2 * 5 * 50, 4 * 50)
    again = [str(runs[0]), "--out", str(out), "--metrics", "eval/success_rate", "eval/return", "eval/flock_distance",
             "--dpi", "40"]
    with pytest.raises(OutputError, match=r"fig.png already exists; pass --overwrite to replace it"):
        plots.main(tyro.cli(plots.Args, args=again))
    assert png_size(out) == (2 * 5 * 50, 4 * 50)  # the first figure, untouched
    plots.main(tyro.cli(plots.Args, args=[*again, "--overwrite"]))
    assert png_size(out) == (3 * 5 * 40, 4 * 40)
    # No suffix: matplotlib writes a .png, and the command says so; a suffix it cannot write is refused at once.
    assert plots.main(tyro.cli(plots.Args, args=[str(runs[0]), "--out", str(tmp_path / "bare")])) == tmp_path / "bare.png"
    assert png_size(tmp_path / "bare.png")[1] == 4 * 100
    with pytest.raises(OutputError, match=r"fig.rrd: this command writes \.png, .*\.pdf"):
        plots.main(tyro.cli(plots.Args, args=[str(runs[0]), "--out", str(tmp_path / "fig.rrd")]))


def test_figure_has_one_curve_per_algorithm_and_the_papers_axes(runs):
    fig = plots.plot(plots.load_runs(runs))
    success, reward = fig.axes
    assert [line.get_label() for line in success.get_lines()] == ["MADDPG (2 seeds)", "PwD-MARL (2 seeds)"]
    assert success.get_yscale() == "function" and reward.get_yscale() == "symlog"
    assert success.yaxis.get_transform().transform([0.5 ** 5])[0] == pytest.approx(0.5)


def test_a_return_axis_between_minus_3_and_0_has_ticks_between_the_decades():
    rows = [{"algo": "pwd", "seed": 0, "episodes": e, "eval/success_rate": 0.5, "eval/return": r}
            for e, r in [(0, -3.0), (50, -1.5), (100, -0.2)]]
    reward = plots.plot(rows).axes[1]
    lo, hi = reward.get_ylim()
    ticks = [t for t in reward.get_yticks() if lo <= t <= hi]
    assert {-2.0, -1.0} <= set(ticks)  # decades alone would label only -1 here


def test_episode_ticks_are_few_and_short_on_a_200k_axis():
    """The paper's 200,000 episodes drew nine 6-digit labels that ran together (results/eval_paper_pwd.png)."""
    rows = [{"algo": "pwd", "seed": 0, "episodes": e, "eval/success_rate": 0.9, "eval/return": 0.0}
            for e in (0, 100_021, 200_000)]
    fig = plots.plot(rows)
    fig.canvas.draw()
    for ax in fig.axes:
        lo, hi = ax.get_xlim()
        labels = [t.get_text() for t in ax.get_xticklabels() if lo <= t.get_position()[0] <= hi]
        assert "100k" in labels and "200k" in labels and len(labels) <= 6, labels
    assert [plots._episodes_label(v) for v in (0, 500, 2500, 12_000)] == ["0", "500", "2.5k", "12k"]


def test_a_narrow_return_range_is_widened_to_two_labelled_ticks():
    rows = [{"algo": "pwd", "seed": 0, "episodes": e, "eval/success_rate": 0.5, "eval/return": r}
            for e, r in [(0, -3.4), (50, -3.1), (100, -2.8)]]
    reward = plots.plot(rows).axes[1]
    assert reward.get_ylim() == (-5.0, -2.0)  # the ticks on either side of the data
    lo, hi = reward.get_ylim()
    assert [t for t in reward.get_yticks() if lo <= t <= hi] == [-5.0, -2.0]


def test_bad_folders_are_refused(tmp_path, runs):
    (tmp_path / "empty").mkdir()
    with pytest.raises(plots.NoRowsYet, match="has no metrics.jsonl"):
        plots.load_runs([tmp_path / "empty"])
    bad = write_run(tmp_path / "bad", "pwd", [{"kind": "eval", "episodes": 0, "eval/success_rate": 0.1}])
    with pytest.raises(plots.RunError, match="without seed") as broken:
        plots.load_runs([bad])
    assert not isinstance(broken.value, plots.NoRowsYet)  # results/build.py skips only folders with no rows yet
    with pytest.raises(plots.RunError, match="no row holds 'eval/nope'"):
        plots.plot(plots.load_runs(runs), metrics=("eval/nope",))
    with pytest.raises(plots.NoRowsYet, match="no training rows"):
        plots.load_runs([bad], kind="train")
    with pytest.raises(plots.RunError, match="bins must be a positive number"):
        plots.curves(plots.load_runs(runs), "eval/success_rate", bins=0)
    with pytest.raises(plots.RunError, match="at least one run folder"):
        plots.main(plots.Args(runs=()))
    (bad / "config.json").write_text('{"algo": ')
    with pytest.raises(plots.RunError, match=r"bad/config.json is not valid JSON \(.+\): it is the run's settings"):
        plots.load_runs([bad])


def test_named_points_group_seeds_that_reached_them_a_few_episodes_apart(tmp_path):
    # With several envs per run, seeds reach an evaluation point at slightly different episode counts.
    run = write_run(tmp_path / "pwd", "pwd", [
        eval_row(0, 0, 0.5, -1.0, point="pretrain"), eval_row(1, 0, 0.7, -1.0, point="pretrain"),
        eval_row(0, 6003, 0.8, -0.5, point="episodes_6000"), eval_row(1, 6017, 0.6, -0.5, point="episodes_6000"),
    ])
    c = plots.curves(plots.load_runs([run]), "eval/success_rate")["pwd"]
    np.testing.assert_allclose(c[:, [0, 1, 4]], [[0, 0.6, 2], [6010, 0.7, 2]])


def test_training_rows_binned_per_seed_then_across_seeds(tmp_path):
    def train_row(seed, episodes, success, phase="online"):
        return {"kind": "train", "seed": seed, "episodes": episodes, "charts/success_rate": success, "phase": phase}

    run = write_run(tmp_path / "pwd", "pwd", [
        train_row(0, 0, 0.9, phase="pretrain"),  # left out: not the online phase
        train_row(0, 10, 0.0), train_row(0, 40, 0.2), train_row(1, 30, 0.4),  # first span [0, 50)
        train_row(0, 60, 0.6), train_row(1, 100, 1.0),  # second span [50, 100]
    ])
    rows = plots.load_runs([run], kind="train")
    assert len(rows) == 5
    c = plots.curves(rows, "charts/success_rate", bins=2)["pwd"]
    # span 1: seed 0 averages 0.0 and 0.2 to 0.1, seed 1 is 0.4 -> 0.25; span 2: (0.6 + 1.0) / 2
    np.testing.assert_allclose(c[:, [0, 1, 4]], [[25, 0.25, 2], [75, 0.8, 2]])
    fig = plots.plot(rows, metrics=("charts/success_rate",), bins=2)
    assert len(fig.axes[0].lines) == 1


def test_binned_curve_leaves_out_spans_some_seeds_have_not_reached(tmp_path):
    """A run stopped part-way beside one that went further: the mean over seeds stops where the shorter ends."""
    def train_row(seed, episodes, success):
        return {"kind": "train", "seed": seed, "episodes": episodes, "charts/success_rate": success, "phase": "online"}

    run = write_run(tmp_path / "pwd", "pwd", [
        train_row(0, 10, 0.2), train_row(1, 20, 0.4),  # span [0, 50): both seeds
        train_row(0, 60, 0.6), train_row(0, 100, 1.0),  # span [50, 100]: seed 0 alone
    ])
    rows = plots.load_runs([run], kind="train")
    c = plots.curves(rows, "charts/success_rate", bins=2)["pwd"]
    np.testing.assert_allclose(c[:, [0, 1, 4]], [[25, 0.3, 2]])
    # A span inside the runs that one seed logged no row in (rows are sparse) stays, with the seeds it has.
    sparse = write_run(tmp_path / "svl", "svl", [train_row(0, 10, 0.2), train_row(0, 40, 0.5), train_row(0, 90, 0.8),
                                                 train_row(1, 10, 0.4), train_row(1, 90, 1.0)])
    c = plots.curves(plots.load_runs([sparse], kind="train"), "charts/success_rate", bins=3)["svl"]
    np.testing.assert_allclose(c[:, [0, 1, 4]], [[15, 0.3, 2], [45, 0.5, 1], [75, 0.9, 2]])


def test_cli_default_metrics_follow_the_kind(tmp_path, capsys, monkeypatch):
    """With --kind train and no --metrics, the training rows' success rate and return are plotted."""
    rows = [{"kind": "train", "phase": "online", "seed": 0, "episodes": e, "charts/success_rate": s,
             "charts/episode_return": r} for e, s, r in ((10, 0.2, -2.0), (20, 0.5, -1.0), (30, 0.7, 0.5))]
    run = write_run(tmp_path / "pwd", "pwd", rows)
    figures, plot = [], plots.plot
    monkeypatch.setattr(plots, "plot", lambda *a, **k: figures.append(plot(*a, **k)) or figures[-1])
    out = plots.main(tyro.cli(plots.Args, args=[str(run), "--kind", "train", "--out", str(tmp_path / "t.png"),
                                                "--dpi", "40"]))
    assert out.is_file() and png_size(out) == (2 * 5 * 40, 4 * 40)  # two panels of 5 x 4 inches
    (fig,) = figures
    assert [ax.get_ylabel() for ax in fig.axes] == ["success rate (exploring episodes), fifth-root axis",
                                                    "return (exploring episodes), symlog axis"]
    monkeypatch.undo()
    assert plots.DEFAULT_METRICS["train"] == ("charts/success_rate", "charts/episode_return")
    with pytest.raises(plots.RunError, match="eval/success_rate"):  # what --kind train used to plot by default
        plots.plot(plots.load_runs([run], kind="train"), metrics=plots.DEFAULT_METRICS["eval"])


def test_compressed_rows_load_as_the_plain_ones_and_a_broken_archive_is_named(tmp_path, runs):
    import gzip

    plain = plots.load_runs(runs)
    for run in runs:
        (run / "metrics.jsonl.gz").write_bytes(gzip.compress((run / "metrics.jsonl").read_bytes()))
        (run / "metrics.jsonl").unlink()
    assert [{k: v for k, v in r.items() if k != "run"} for r in plots.load_runs(runs)] == \
        [{k: v for k, v in r.items() if k != "run"} for r in plain]
    (runs[0] / "metrics.jsonl.gz").write_bytes(b"\x1f\x8b not gzip")
    with pytest.raises(plots.RunError, match="is not a whole gzip file"):
        plots.load_runs(runs)
