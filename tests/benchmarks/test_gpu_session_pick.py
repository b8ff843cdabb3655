"""benchmarks/gpu_session_pick.py: which options the one GPU call runs the paper preset and throughput with."""

import json
import subprocess
import sys

import pytest

sys.path.insert(0, "benchmarks")
import gpu_session_pick as pick  # noqa: E402

DEFAULT = "iteration (1 env, 1 update per agent)"
FIRST = "iteration, minibatch sampled before the store (LearnerConfig.sample_first)"
CONC = "iteration, scheduling CONCURRENT"
BOTH = "iteration, minibatch sampled before the store (LearnerConfig.sample_first), scheduling CONCURRENT"


def rows(default, first, conc, both, agreement=None):
    out = [{"what": w, "runs": 1, "us": us} for w, us in [(DEFAULT, default), (FIRST, first), (CONC, conc), (BOTH, both)]]
    out += [{"what": "iteration, baseline checkout 771687c", "runs": 1, "us": 1.0},
            {"what": "iteration again, after the subprocess rows", "runs": 1, "us": 1.0},
            {"what": "agreement", "agreement": agreement or {CONC: 0.0, BOTH: 0.0}}]
    return out


def test_the_fastest_row_wins_and_maps_to_both_commands_options():
    assert pick.pick(rows(200, 190, 180, 120)) == BOTH
    assert pick.options(BOTH) == (["--learner.sample-first", "--xla.scheduling", "CONCURRENT"],
                                  ["--sample-first", "--gpu-scheduling", "CONCURRENT"])
    assert pick.pick(rows(200, 150, 180, 170)) == FIRST
    assert pick.options(FIRST) == (["--learner.sample-first"], ["--sample-first"])


def test_the_default_stays_unless_beaten_by_the_margin_and_baseline_rows_never_count():
    assert pick.pick(rows(200, 199, 197, 198)) == DEFAULT  # within 2%: the machine's spread
    assert pick.options(DEFAULT) == ([], [])


def test_an_option_whose_actors_disagree_is_not_picked():
    assert pick.pick(rows(200, 190, 100, 150, agreement={CONC: 0.5, BOTH: 0.0})) == BOTH


def test_the_command_prints_dashes_for_the_defaults_and_refuses_a_file_without_iterations(tmp_path):
    good, bad = tmp_path / "good.json", tmp_path / "bad.json"
    good.write_text(json.dumps({"header": "", "rows": rows(200, 199, 199, 199)}))
    bad.write_text(json.dumps({"header": "", "rows": [{"what": "env step", "runs": 1, "us": 3.0}]}))
    run = [sys.executable, "benchmarks/gpu_session_pick.py"]
    assert subprocess.run([*run, str(good)], capture_output=True, text=True, check=True).stdout.split() == ["-", "-"]
    failed = subprocess.run([*run, str(bad)], capture_output=True, text=True)
    assert failed.returncode != 0 and "no iteration rows" in failed.stderr
    missing = subprocess.run([*run, str(tmp_path / "none.json")], capture_output=True, text=True)
    assert missing.returncode != 0 and "cannot read the latency rows" in missing.stderr and not missing.stdout


@pytest.mark.parametrize("what", [FIRST, CONC])
def test_every_option_row_is_recognised(what):
    assert pick.options(what) != ([], [])


UNMERGED = BOTH + ", no dot merger (RunConfig.gpu_dot_merger)"


def test_a_row_without_the_dot_merger_maps_to_its_flags_and_may_round_further():
    table = rows(200, 190, 180, 150) + [{"what": UNMERGED, "runs": 1, "us": 100}]
    table[-3]["agreement"] = {CONC: 0.0, BOTH: 0.0, UNMERGED: 0.01}  # beyond AGREEMENT, within the unmerged bound
    assert pick.pick(table) == UNMERGED
    assert pick.options(UNMERGED) == (["--learner.sample-first", "--xla.scheduling", "CONCURRENT", "--xla.no-dot-merger"],
                                      ["--sample-first", "--gpu-scheduling", "CONCURRENT", "--no-dot-merger"])
    table[-3]["agreement"][UNMERGED] = 0.5  # a kernel run out of order
    assert pick.pick(table) == BOTH
