"""Rebuild every table and figure of ``results/`` from the raw numbers in ``results/raw/``.

    python results/build.py                                  # results/raw/ -> results/
    python results/build.py --raw other/raw --out other/tables  # another study's raw numbers, elsewhere

Reads ``results/raw/<program>/metrics.jsonl.gz`` (or a plain ``metrics.jsonl``: the rows every run writes, so a
program stopped part-way still shows what it reached) and ``results/raw/apf.json``; writes ``results/tables.md`` (the
paper's Tables II and III from every program run on the paper's own protocol, pooled, then from those run with the
GPU's minibatch order; then per program: the
evaluations, and the exploring episodes' success by span of training episodes), ``results/per_seed.csv``,
``results/paper_protocol.png`` (that first table as a picture; ``paper_protocol_gpu.png`` the same for the GPU
programs, whose minibatch order alone differs, pooled apart), ``results/demonstrations.png`` and
``demonstrations_gpu.png`` (each method on the standard, worse and fewer demonstrations of those two protocols,
the paper's Section IV-E, beside MADDPG; tables of the same in ``tables.md``) and two figures per program:
``results/curves_<program>.png``, the training curves (success and return of the exploring episodes against
training episodes, each seed averaged over 40 equal spans of episodes, then over seeds; success on a
fifth-root axis and reward on a symlog axis, as the paper's Fig. 3-6), and ``results/eval_<program>.png``, the
noise-free evaluations at the protocol's points (after pretraining, midterm, final). A program that trained
no MADDPG (the demonstration programs; ``paper_pwd``) borrows the MADDPG curves of a program on the same
schedule, ``main`` first (MADDPG uses no demonstrations, so it is not trained again). Means with 95%
bootstrap intervals over seeds (``training.core.stats.bootstrap_ci``).
"""

from __future__ import annotations

import argparse
import collections
import csv
import functools
import itertools
import json
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path[:0] = [str(HERE.parent), str(HERE)]  # the package, and collect.py beside this file

import matplotlib.pyplot as plt  # noqa: E402  (viz.plots, imported below, switches it to the headless Agg backend)
from collect import CollectError, settings  # noqa: E402
from matplotlib.patches import Patch  # noqa: E402
from screening import efficiency_figure, efficiency_table, episode_series, span_tables, split_label  # noqa: E402
from screening import figure as screening_figure  # noqa: E402

from mjflock.arena import load_arena  # noqa: E402
from training.core.config import PAPER_FORCE_CRITIC_FORM, PAPER_FORM, TUNED_FORM, parse_sweep_entry  # noqa: E402
from training.core.learner import FORM_FIELDS, LearnerConfig  # noqa: E402
from training.core.stats import diff_cell, summary_cell, summary_stats  # noqa: E402
from viz.plots import NoRowsYet, RunError, load_runs, plot  # noqa: E402

BINS = 40

# The spans of the exploring-success table, as fractions of a program's online episodes: for the paper's
# 200,000, 0-1k, 1k-2.5k, 2.5k-5k, 5k-10k, 10k-20k, 20k-50k, 50k-100k, 100k-150k and 150k-200k (early spans
# short, where the methods differ most).
SPAN_EDGES = (0.0, 0.005, 0.0125, 0.025, 0.05, 0.1, 0.25, 0.5, 0.75, 1.0)

METRICS = ("success_rate", "return", "flock_distance", "length", "force")

# The paper's success rates (Tables II and III; midterm = 100,000 episodes, final = 200,000).
PAPER_SUCCESS = {
    "pwd": (0.890, 0.912), "maddpg": (0.858, 0.876), "svl": (0.830, 0.872), "marlwd": (0.855, 0.903),
    "pwd_no_bc": (0.882, 0.901), "pwd_no_rl": (0.841, 0.874), "pwd_no_overfitting": (0.867, 0.872),
}
NAMES = {"pwd": "PwD-MARL", "maddpg": "MADDPG", "svl": "SVL-MARL", "marlwd": "MARLwD", "pwd_no_bc": "PwD no BC",
         "pwd_no_rl": "PwD no RL", "pwd_no_overfitting": "PwD no overfitting",
         "pwd_online_bc": "PwD + online BC (not in the paper)"}


TITLES = {
    "main": "CPU schedule, the seven methods", "worse": "CPU schedule, worse demonstrations",
    "fewer": "CPU schedule, fewer demonstrations",
    "gpu_table2": "Paper's protocol, our choices: Table II", "gpu_ablations": "Paper's protocol, our choices: Table III",
    "gpu_worse": "Paper's protocol, our choices, worse demonstrations",
    "gpu_fewer": "Paper's protocol, our choices, fewer demonstrations",
    "gpu_paper": "The paper's method (preset paper)", "gpu_screening": "Screening: each of our choices the paper's way",
    "gpu_screening_paper": "Screening: the paper's preset with one choice of ours",
    "gpu_paper_force_critic": "The paper's method with critics on forces (preset paper_force_critic), to 100,000",
    "gpu_pfc_worse": "The paper's method with critics on forces, worse demonstrations, to 100,000",
    "gpu_pfc_std019": "Critics on forces, exploring std 0.19 (OU sigma 0.1; constant Gaussian)",
    "gpu_pfc_std019_s5": "Critics on forces, exploring std 0.19, seeds 5-9",
    "gpu_pfc_noise_s5": "Critics on forces, OU sigma 0.2 and our decaying Gaussian, seeds 5-9",
    "gpu_pfc_gaussian": "Critics on forces, our decaying Gaussian",
    "cpu_paper_marlwd": "The paper's form on the CPU schedule: SVL-MARL and MARLwD",
    "cpu_pfc_const019_u16": "Critics on forces, constant Gaussian 0.19, 16 updates per iteration",
    "cpu_pfc_const019_p300k": "Critics on forces, constant Gaussian 0.19, 300,000 pretraining updates",
    "cpu_pfc_const019_p300k_b32": "Critics on forces, constant Gaussian 0.19, 300,000 pretraining updates of 32",
    "cpu_pfc_const019_e1": "Critics on forces, constant Gaussian 0.19, one env and one update per iteration",
    "cpu_pfc_const019_svl": "Critics on forces, constant Gaussian 0.19: SVL-MARL",
    "cpu_pfc_const019_svl_p300k_b32": "Critics on forces, constant Gaussian 0.19: SVL-MARL, 300,000 pretraining updates",
    "cpu_pfc_const019_norl": "Critics on forces, constant Gaussian 0.19: PwD no RL",
    "cpu_pfc_const019_norl_p300k_b32": "Critics on forces, constant Gaussian 0.19: PwD no RL, 300,000 pretraining updates",
    "cpu_pfc_const019_e1_p300k_b32": "Critics on forces, Gaussian 0.19, one env per iteration, 300,000 pretraining updates",
    "cpu_pfc_const019_tau": "Critics on forces, constant Gaussian 0.19, target tau 0.0004",
    "paper_early": "Paper's protocol, our choices: the first 10,000 episodes",
}
"""Figure titles by what a program holds; programs not named here are titled by their folder."""


def program_title(name: str) -> str:
    """What a program's figures show, in words (the CPU runs of the paper's protocol by their method)."""
    if name in TITLES:
        return TITLES[name]
    if name.startswith("headroom_"):
        return f"Headroom, paper_force_critic to 20,000 episodes: {name.removeprefix('headroom_')}"
    if name.startswith("paper_early_"):
        return f"Paper's protocol, our choices, first episodes: {name.removeprefix('paper_early_')}"
    if name.startswith("paper_"):
        return f"Paper's protocol, our choices (CPU): {name.removeprefix('paper_')}"
    return f"program {name}"


def eval_rows(program_dir: Path, kind: str = "eval") -> list[dict]:
    """The program's evaluation (or online training) rows; none if it has not written any yet."""
    try:
        return [r | {"program": program_dir.name} for r in load_runs([program_dir], kind)]
    except NoRowsYet:
        return []
    except RunError as e:
        raise SystemExit(str(e)) from None


def online_rows(program_dir: Path, target: int | None) -> list[dict]:
    """The program's online training rows, each run's up to the chunk in which it reached its protocol's
    episodes ``target`` (all of them where None: a program without a config.json).

    Before the runner's fix of 2026-12-14 a run that had finished kept writing rows, with zeros for its
    episode statistics, while the program's slower runs finished: those rows are not training and are
    left out here (the raw files stay as they were written).
    """
    rows = eval_rows(program_dir, "train")
    if not rows or target is None:
        return rows
    kept, finished = [], set()
    for r in rows:
        run = (r["algo"], r["seed"])
        if run in finished:
            continue
        kept.append(r)
        if r["episodes"] >= target:
            finished.add(run)
    return kept


def maddpg_curves(name: str, trains: dict[str, list[dict]], presets: dict[str, str | None],
                  backends: dict[str, str] | None = None, learners: dict[str, dict | None] | None = None) -> list[dict]:
    """MADDPG's training rows for program ``name``'s curves when it trained no MADDPG of its own.

    MADDPG uses no demonstrations, so a program that leaves it out (``worse``, ``fewer``, ``paper_pwd``)
    is drawn beside the MADDPG runs of a program on the same schedule: those that trained the most
    episodes, among equals those of the same backend (``backends``: 'cpu' or 'gpu' per program, from
    :func:`backend`), then ``main``'s, else the first such program by name. None if the program has its
    own MADDPG rows, no rows at all, or no program on its schedule has MADDPG (a program on the paper's
    schedule never borrows the ``cpu`` schedule's curves). Where ``learners`` gives the programs' learner configs,
    only a program whose run form is the same lends (a program of the preset on another exploration noise does not;
    a field an older config.json does not record is not held against it).
    """
    backends, learners = backends or {}, learners or {}
    own = trains[name]
    if not own or any(r["algo"] == "maddpg" for r in own):
        return []
    candidates = {other: [r for r in trains[other] if r["algo"] == "maddpg"] for other in trains
                  if other != name and presets[other] == presets[name]
                  and same_form(learners.get(other), learners.get(name))}
    candidates = {other: rows for other, rows in candidates.items() if rows}
    if not candidates:
        return []
    # The MADDPG runs that got furthest (a program stopped part-way, ``paper_early``, lends only if none
    # went further), then those of the same backend, then main's, then by name.
    best = min(candidates, key=lambda n: (-max(r["episodes"] for r in candidates[n]),
                                          backends.get(n) != backends.get(name), n != "main", n))
    return candidates[best]


def same_form(a: dict | None, b: dict | None) -> bool:
    """Whether two learner configs agree on every run-form field (:data:`FORM_FIELDS`) both of them record."""
    a, b = a or {}, b or {}
    return all(a[k] == b[k] for k in FORM_FIELDS if k in a and k in b)


def backend(config: dict) -> str | None:
    """'cpu' or 'gpu': what a program's config.json says it ran on (its ``device``), None if it does not say."""
    device = config.get("device")
    return None if device is None else ("cpu" if device == "cpu" else "gpu")


def config(program_dir: Path) -> dict:
    """A program's config.json (its preset, its protocol's episodes), empty if it has none."""
    path = program_dir / "config.json"
    return json.loads(path.read_text()) if path.is_file() else {}


@functools.cache
def builtin_arena() -> str:
    """The built-in arena's sha256 (its MJCF compiled once, when first asked)."""
    return load_arena("flocking").sha256


DEMOS = ("protocol.demo_setting", "protocol.demo_episodes")
"""The settings that make a program's demonstrations the paper's Tables II and III's (standard, 3,000 episodes)."""


def against_paper(program_dir: Path) -> tuple[dict, dict] | None:
    """A program's settings and those of the paper's protocol with our choices (``Protocol()`` and ``LearnerConfig()``:
    what the ``paper`` preset was before the paper's own form had a preset), as ``collect.settings`` compares runs
    (so settings that change no number, ``collect.UNPOOLED``, are left out; a config without the arena's hash counts
    as the built-in arena); None for a program on another preset (``cpu``, ``smoke``), or one that sweeps forms.
    ``collect.py`` keeps every run of one raw folder on its first run's settings, so the folder's ``config.json``
    speaks for all of them."""
    c = config(program_dir)
    if c.get("preset") not in ("paper", "paper_force_critic", "tuned") or c.get("sweep"):
        return None
    builtin = builtin_arena()
    try:
        mine = settings({"arena_sha256": builtin} | c, program_dir / "config.json")
        ours = settings({"arena_sha256": builtin}, program_dir / "config.json")  # the defaults
    except CollectError as e:
        raise SystemExit(str(e)) from None
    return mine, ours


def _differs(against: tuple[dict, dict] | None, ignore=()) -> dict | None:
    """The settings in which a program (its ``against_paper``) differs from the defaults, those in ``ignore`` aside."""
    if against is None:
        return None
    mine, ours = against
    return {k: mine.get(k) for k in mine.keys() | ours.keys() if mine.get(k) != ours.get(k) and k not in ignore}


OURS_GPU = {"learner." + k: v for k, v in TUNED_FORM.items()}
"""How the ``tuned`` preset differs from the defaults: each iteration's minibatches are drawn before its transition is
stored (the GPU's fast order), not after. GPU runs of the paper's protocol with our choices ran so."""

PAPER_METHOD = {"learner." + k: v for k, v in PAPER_FORM.items() if getattr(LearnerConfig(), k) != v}
"""How the ``paper`` preset (the paper's method as it reads) differs from the defaults (our choices)."""


PFC_METHOD = {"learner." + k: v for k, v in PAPER_FORCE_CRITIC_FORM.items() if getattr(LearnerConfig(), k) != v}
"""How the ``paper_force_critic`` preset (the paper's method with critics on the force an action means) differs from
the defaults."""

def differs_beyond_points(against: tuple[dict, dict] | None, ignore=()) -> dict | None:
    """``_differs``, evaluation points added to the protocol's aside (the ``paper_force_critic`` programs evaluate at
    20,000 episodes too; evaluations draw from their own seed, not the runs'); None where a program lacks one of
    the protocol's points."""
    if against is None or not set(against[1]["protocol.eval_points"]) <= set(against[0]["protocol.eval_points"]):
        return None
    return _differs(against, ("protocol.eval_points", *ignore))


def paper_protocol(against: tuple[dict, dict] | None) -> bool:
    """Whether a program runs the paper's protocol with our choices and minibatches drawn after the store, as every
    CPU run of it did: the defaults unchanged, on the built-in arena (``raw/paper_early*`` do not: other evaluation
    points, other learner settings)."""
    return _differs(against) == {}


def paper_protocol_gpu(against: tuple[dict, dict] | None) -> bool:
    """Whether a program runs the paper's protocol with our choices as the ``tuned`` preset has them (``OURS_GPU``):
    the GPU runs of it. Such programs pool into a table of their own, beside the store-first one."""
    return _differs(against) == OURS_GPU


def paper_method(against: tuple[dict, dict] | None) -> bool:
    """Whether a program runs the ``paper`` preset unchanged: the paper's protocol and method (``PAPER_METHOD``)."""
    return _differs(against) == PAPER_METHOD


def paper_force_critic(against: tuple[dict, dict] | None) -> bool:
    """Whether a program runs the ``paper_force_critic`` preset unchanged (``PFC_METHOD``), evaluation points aside."""
    return differs_beyond_points(against) == PFC_METHOD


def paper_demos(against: tuple[dict, dict] | None) -> bool:
    """Whether a ``paper``-preset program (its ``against_paper``) learns from the paper's demonstrations, so that
    the paper's Tables II and III are its numbers to set beside (``raw/paper_early*`` are; ``paper_pwd_worse``
    is not, nor a program on another arena)."""
    return against is not None and all(against[0].get(k) == against[1].get(k) for k in DEMOS + ("arena_sha256",))


def demonstrations(against: tuple[dict, dict] | None, base: dict, extra_points: bool = False) -> str | None:
    """Which demonstrations a program (its ``against_paper``) learns from, where it differs from the paper's
    protocol in ``base`` (``{}``: none; ``OURS_GPU``, ``PAPER_METHOD``, ``PFC_METHOD``) and in its demonstrations
    alone (with ``extra_points``, evaluation points added to the protocol's aside: ``differs_beyond_points``):
    "standard" (the paper's Tables II and III), "worse", "fewer: 1,500 episodes"; None for any other program."""
    if against is None:
        return None
    mine, paper = against
    if (differs_beyond_points(against, DEMOS) if extra_points else _differs(against, DEMOS)) != base:
        return None
    setting, episodes = mine[DEMOS[0]], mine[DEMOS[1]]
    if episodes == paper[DEMOS[1]]:
        return setting
    size = f"{episodes:,} episodes"
    which = "fewer" if episodes < paper[DEMOS[1]] else "more"
    return f"{which}: {size}" if setting == paper[DEMOS[0]] else f"{setting}, {size}"


def pooled_runs(names: list[str], by_program: dict[str, list[dict]]) -> tuple[list[str], list[dict]]:
    """The programs to pool and their rows, each (method, seed) counted once: where two programs trained the same
    method and seed (a program stopped early beside the whole one: ``headroom_flocking`` beside
    ``gpu_paper_force_critic``), the run comes from the program with more evaluations of it. Returns the programs
    that give at least one run, and the rows."""
    counts = {name: collections.Counter((r["algo"], r["seed"]) for r in by_program[name]) for name in names}
    source: dict[tuple[str, int], str] = {}
    for name in names:
        for run, count in counts[name].items():
            if run not in source or count > counts[source[run]][run]:
                source[run] = name
    rows = [r for name in names for r in by_program[name] if source[r["algo"], r["seed"]] == name]
    return [name for name in names if name in source.values()], rows


UNUSED_BY_NOISE = {"ou": ("noise_start", "noise_end"), "gaussian": ("ou_theta", "ou_sigma")}
"""The form fields a noise does not read: runs that differ only in them train alike."""


def run_forms(program_dir: Path, cfg: dict) -> dict[str, tuple[str, tuple]]:
    """Each run label of a program (``variant``, ``variant[entry]``) as (its setting, its form): the setting is
    everything but the form that decides its numbers (``collect.settings``, the task's and the probe's options),
    as one string; the form, its learner's :data:`FORM_FIELDS` with the program's sweep entry applied, less
    those its noise does not read (:data:`UNUSED_BY_NOISE`). Empty for a program without a whole config.json."""
    if "learner" not in cfg or "variants" not in cfg:
        return {}
    try:
        base = settings({"arena_sha256": builtin_arena()} | cfg, program_dir / "config.json")
    except CollectError as e:
        raise SystemExit(str(e)) from None
    setting = json.dumps({k: v for k, v in base.items() if k.removeprefix("learner.") not in FORM_FIELDS}
                         | {"env": cfg.get("env"), "probe": cfg.get("probe")}, sort_keys=True)
    out = {}
    for entry in ("", *cfg.get("sweep", [])):
        learner = {f: base[f"learner.{f}"] for f in FORM_FIELDS} | (parse_sweep_entry(entry) if entry else {})
        form = tuple(sorted((f, v) for f, v in learner.items() if f not in UNUSED_BY_NOISE[learner["noise"]]))
        for variant in cfg["variants"]:
            out[f"{variant}[{entry}]" if entry else variant] = (setting, form)
    return out


def forms_pooled(by_program: dict[str, list[dict]], forms: dict[str, dict[str, tuple[str, tuple]]]) -> list[list[str]]:
    """Tables of the runs of programs that trained the same setting in more than one form, their seeds pooled by
    form across programs (a form's seeds 0-2 in one program, 3-4 beside other forms in another's sweep): per
    setting, success at each evaluation point per form and method, then PwD-MARL - MADDPG per form and point with
    the interval of the difference and the seeds in which PwD-MARL is ahead. A run (form, method, seed) trained in
    two programs counts once, from the one with more evaluations of it."""
    runs: dict[str, dict[tuple, tuple[str, list[dict]]]] = {}  # setting -> (form, method, seed) -> (program, rows)
    for name, rows in by_program.items():
        grouped: dict[tuple[str, int], list[dict]] = {}
        for r in rows:
            if r["algo"] in forms.get(name, {}):
                grouped.setdefault((r["algo"], r["seed"]), []).append(r)
        for (label, seed), rs in grouped.items():
            setting, form = forms[name][label]
            key = (form, split_label(label)[0], seed)
            held = runs.setdefault(setting, {}).get(key)
            if held is None or len(rs) > len(held[1]):
                runs[setting][key] = (name, rs)
    tables = []
    for setting_runs in runs.values():
        # Runs evaluated after pretraining only (a program stopped before its first point) say nothing of learning.
        setting_runs = {k: (name, rs) for k, (name, rs) in setting_runs.items()
                        if any(r["point"] != "pretrain" for r in rs)}
        programs = sorted({name for name, _ in setting_runs.values()})
        form_list = list(dict.fromkeys(form for form, _, _ in sorted(setting_runs, key=lambda k: (k[2], str(k[0])))))
        if len(programs) < 2 or len(form_list) < 2:
            continue  # one program's forms are in its own table; one form's seeds, in the pooled tables above
        varies = [f for f in FORM_FIELDS if len({dict(form)[f] for form in form_list if f in dict(form)}) > 1]
        words = {form: ", ".join(f"{f}={dict(form)[f]}" for f in varies if f in dict(form)) for form in form_list}
        points = list(dict.fromkeys(r["point"] for _, rs in setting_runs.values() for r in rs))
        values: dict[tuple, dict[int, float]] = {}  # (form, method, point) -> seed -> success
        for (form, method, seed), (_, rs) in setting_runs.items():
            for r in rs:
                values.setdefault((form, method, r["point"]), {})[seed] = r["eval/success_rate"]
        methods = [m for m in list(NAMES) + sorted({k[1] for k in setting_runs} - set(NAMES))
                   if any(k[1] == m for k in setting_runs)]
        lines = ["Success on the noise-free evaluation episodes per form (the choices in which the forms differ) and "
                 "method, pooled over the programs " + ", ".join(f"`{n}`" for n in programs) + "; mean and 95% "
                 "bootstrap interval over seeds, with the number of seeds:", "",
                 "| form | method | " + " | ".join(points) + " |", "|" + " --- |" * (2 + len(points))]
        for form in form_list:
            for method in methods:
                cells = []
                for point in points:
                    v = values.get((form, method, point), {})
                    cells.append(f"{summary_cell(summary_stats(list(v.values())))} ({len(v)})" if v else "")
                if any(cells):
                    lines.append(f"| {words[form]} | {NAMES.get(method, method)} | " + " | ".join(cells) + " |")
        diffs = []
        for form in form_list:
            cells = []
            for point in points:
                pwd, maddpg = values.get((form, "pwd", point), {}), values.get((form, "maddpg", point), {})
                if len(pwd) < 2 or len(maddpg) < 2:
                    cells.append("")
                    continue
                both = sorted(pwd.keys() & maddpg.keys())
                ahead = f", ahead in {sum(pwd[s] > maddpg[s] for s in both)} of {len(both)} seeds" if both else ""
                cells.append(diff_cell(list(pwd.values()), list(maddpg.values()))[0] + ahead)
            if any(cells):
                diffs.append(f"| {words[form]} | " + " | ".join(cells) + " |")
        if diffs:
            lines += ["", "PwD-MARL - MADDPG per form (95% bootstrap interval of the difference, the methods' seeds "
                      "resampled on their own; * clear of zero), and the seeds in which PwD-MARL is ahead:", "",
                      "| form | " + " | ".join(points) + " |", "|" + " --- |" * (1 + len(points)), *diffs]
        tables.append(lines)
    return tables


def settings_order(setting: str) -> tuple:
    """The paper's order of the sets of demonstrations: standard, worse, fewer, then any other."""
    return (setting != "standard", setting != "worse", not setting.startswith("fewer"), setting)


PAPER_POINTS = (("pretrain", "after pretraining"), ("episodes_100000", "100,000 episodes"),
                ("final", "200,000 episodes"))


def paper_table(rows: list[dict]) -> list[str]:
    """Success per method at the paper protocol's points, over every run in ``rows`` (a run: a program's seed),
    beside the paper's Tables II and III. A cell some runs have not reached yet says how many it holds."""
    groups = summary(rows)
    head = ["method", "runs (seeds)", *(label for _, label in PAPER_POINTS), "paper, 100,000", "paper, 200,000"]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for algo in [a for a in NAMES if any(r["algo"] == a for r in rows)]:
        runs = sorted({(r["program"], r["seed"]) for r in rows if r["algo"] == algo}, key=lambda x: (x[1], x[0]))
        cells = [f"{len(runs)} ({', '.join(str(seed) for _, seed in runs)})"]
        for point, _ in PAPER_POINTS:
            values = [r["eval/success_rate"] for r in groups.get((algo, point), [])]
            cell = summary_cell(summary_stats(values)) if values else "-"
            cells.append(cell + (f" ({len(values)} of {len(runs)} runs)" if values and len(values) < len(runs) else ""))
        cells += [f"{v:.3f}" for v in PAPER_SUCCESS[algo]] if algo in PAPER_SUCCESS else ["", ""]
        lines.append(f"| {NAMES[algo]} | " + " | ".join(cells) + " |")
    return lines


def paper_figure(rows: list[dict], title: str = "The paper's protocol"):
    """The paper-protocol table as a picture: per method, each run's success at 100,000 and 200,000 episodes
    (dots), their mean (a bar) and the paper's number (a cross)."""
    algos = [a for a in NAMES if any(r["algo"] == a for r in rows)]
    fig, axes = plt.subplots(1, 2, figsize=(11, 4), sharey=True)
    for ax, (point, label), column in zip(axes, PAPER_POINTS[1:], (0, 1), strict=True):
        for i, algo in enumerate(algos):
            values = [r["eval/success_rate"] for r in rows if r["algo"] == algo and r["point"] == point]
            if values:
                ax.bar(i, sum(values) / len(values), width=0.6, color="tab:blue", alpha=0.35)
                ax.plot([i] * len(values), values, "o", color="tab:blue", ms=4)
            if algo in PAPER_SUCCESS:
                ax.plot(i, PAPER_SUCCESS[algo][column], "x", color="tab:red", ms=8, mew=2)
        ax.set_xticks(range(len(algos)), [NAMES[a] for a in algos], rotation=30, ha="right")
        ax.set_title(label)
        ax.grid(axis="y", alpha=0.3)
    low = min([r["eval/success_rate"] for r in rows if r["point"] != "pretrain"] + [v for a in algos
              for v in PAPER_SUCCESS.get(a, ())], default=0.0)
    axes[0].set_ylim(max(0.0, low - 0.05), 1.0)
    axes[0].set_ylabel("noise-free success rate")
    axes[1].plot([], [], "o", color="tab:blue", label="our runs (bar: their mean)")
    axes[1].plot([], [], "x", color="tab:red", mew=2, label="the paper (mean of 3 seeds)")
    axes[1].legend(loc="lower right")
    fig.suptitle(f"{title}: success at 100,000 and 200,000 episodes")
    fig.tight_layout()
    return fig


def demos_methods(rows: list[dict]) -> list[str]:
    """The methods of a demonstrations comparison: those with runs on more than one set of demonstrations, then
    MADDPG (none: the reference)."""
    algos = [a for a in NAMES if len({r["setting"] for r in rows if r["algo"] == a}) > 1]
    return algos + (["maddpg"] if any(r["algo"] == "maddpg" for r in rows) else [])


def demos_table(rows: list[dict]) -> list[str]:
    """Success per method and set of demonstrations (``rows``' ``"setting"``) at the paper protocol's points."""
    groups: dict[tuple[str, str, str], list[float]] = {}
    runs: dict[tuple[str, str], set] = {}
    for r in rows:
        groups.setdefault((r["algo"], r["setting"], r["point"]), []).append(r["eval/success_rate"])
        runs.setdefault((r["algo"], r["setting"]), set()).add((r["program"], r["seed"]))
    head = ["method", "demonstrations", "runs", *(label for _, label in PAPER_POINTS)]
    lines = ["| " + " | ".join(head) + " |", "|" + " --- |" * len(head)]
    for algo in demos_methods(rows):
        for setting in sorted({st for a, st in runs if a == algo}, key=settings_order):
            n = len(runs[(algo, setting)])
            cells = []
            for point, _ in PAPER_POINTS:
                values = groups.get((algo, setting, point), [])
                cell = summary_cell(summary_stats(values)) if values else "-"
                cells.append(cell + (f" ({len(values)} of {n} runs)" if values and len(values) < n else ""))
            shown = "none" if algo == "maddpg" else setting
            lines.append(f"| {NAMES[algo]} | {shown} | {n} | " + " | ".join(cells) + " |")
    return lines


def demos_figure(rows: list[dict], title: str):
    """``demos_table`` as a picture: per method, one bar per set of demonstrations (its runs' mean) and a dot
    per run, after pretraining, at 100,000 and at 200,000 episodes."""
    algos = demos_methods(rows)
    settings = sorted({r["setting"] for r in rows if r["algo"] != "maddpg"}, key=settings_order)
    colors = dict(zip(settings, plt.rcParams["axes.prop_cycle"].by_key()["color"], strict=False))
    width = 0.8 / max(1, len(settings))
    runs: dict[tuple[str, str], set] = {}
    for r in rows:
        runs.setdefault((r["algo"], "" if r["algo"] == "maddpg" else r["setting"]), set()).add((r["program"], r["seed"]))
    fig, axes = plt.subplots(1, len(PAPER_POINTS), figsize=(14, 4), sharey=True)
    for ax, (point, label) in zip(axes, PAPER_POINTS, strict=True):
        for i, algo in enumerate(algos):
            for j, setting in enumerate(settings):
                values = [r["eval/success_rate"] for r in rows
                          if r["algo"] == algo and r["point"] == point and (algo == "maddpg" or r["setting"] == setting)]
                if not values or (algo == "maddpg" and j):
                    continue
                x = i if algo == "maddpg" else i - 0.4 + width * (j + 0.5)
                color = "tab:gray" if algo == "maddpg" else colors[setting]
                ax.bar(x, sum(values) / len(values), width=width, color=color, alpha=0.35)
                ax.plot([x] * len(values), values, "o", color=color, ms=3)
                n = len(runs[(algo, "" if algo == "maddpg" else setting)])
                if len(values) < n:  # a program part-way: say how many of its runs got here
                    ax.text(x, max(values) + 0.01, f"{len(values)} of {n}", ha="center", fontsize="x-small")
        ax.set_xticks(range(len(algos)), [NAMES[a] for a in algos], rotation=20, ha="right")
        ax.set_title(label)
        ax.grid(axis="y", alpha=0.3)
        if not any(r["point"] == point for r in rows):  # the programs stopped before this point
            ax.text(0.5, 0.5, "no run has got here yet", transform=ax.transAxes, ha="center", color="tab:gray")
    values = [r["eval/success_rate"] for r in rows if r["algo"] in algos]
    axes[0].set_ylim(max(0.0, min(values, default=0.0) - 0.05), 1.0)
    axes[0].set_ylabel("noise-free success rate")
    handles = [Patch(color=colors[setting], alpha=0.35, label=setting) for setting in settings]
    handles.append(Patch(color="tab:gray", alpha=0.35, label="none (MADDPG)"))
    axes[0].legend(handles=handles, title="demonstrations", loc="upper right", fontsize="small")  # beside no bar:
    # MARLwD and MADDPG do not pretrain
    fig.suptitle(f"{title}: success by set of demonstrations (bars: the runs' mean; dots: runs)")
    fig.tight_layout()
    return fig


def summary(rows: list[dict]) -> dict[tuple[str, str], list[dict]]:
    out: dict[tuple[str, str], list[dict]] = {}
    for r in rows:
        out.setdefault((r["algo"], r["point"]), []).append(r)
    return out


def display(label: str) -> str:
    """A run label as a table shows it: the method's name, and the form a sweep gave it (``pwd[noise=ou]``)."""
    method, form = split_label(label)
    return NAMES.get(method, method) + (f" [{form}]" if form else "")


def labels_in_order(labels) -> list[str]:
    """Run labels, methods in the paper's order (``NAMES``), each method's forms in the order they came."""
    order = list(NAMES)
    seen = list(dict.fromkeys(labels))
    return sorted(seen, key=lambda lab: (order.index(split_label(lab)[0]) if split_label(lab)[0] in order else len(order),
                                         seen.index(lab)))


def table(rows: list[dict], points: list[str], paper: bool) -> list[str]:
    head = "| method | point | seeds | " + " | ".join(METRICS) + (" | paper success (100k / 200k) |" if paper else " |")
    lines = [head, "|" + " --- |" * (3 + len(METRICS) + int(paper))]
    groups = summary(rows)
    for algo in labels_in_order(k[0] for k in groups):
        for point in points:
            rs = groups.get((algo, point))
            if not rs:
                continue
            cells = [summary_cell(summary_stats([r[f"eval/{m}"] for r in rs])) for m in METRICS]
            extra = ""
            if paper:
                extra = f" {PAPER_SUCCESS[algo][0]:.3f} / {PAPER_SUCCESS[algo][1]:.3f} |" if algo in PAPER_SUCCESS else " |"
            lines.append(f"| {display(algo)} | {point} | {len(rs)} | " + " | ".join(cells) + " |" + extra)
    return lines


def _count(n: float) -> str:
    return f"{n / 1000:g}k" if n >= 1000 else f"{n:g}"


def span_table(train: list[dict], target: int) -> list[str]:
    """Success of the exploring training episodes per span of episodes (``SPAN_EDGES`` of ``target``): each seed's
    online rows whose ``episodes`` fall in the span (above its start, up to its end) averaged, then mean and 95%
    bootstrap interval over seeds. A row stands for the episodes of its chunk, so where chunks are longer than
    the early spans (the ``cpu`` schedule's first row comes after a few hundred episodes) a span in which some
    run has no row is joined to the next: every cell then has a value of every seed of every method. Spans
    beyond the episodes every run has reached (a program stopped part-way) are left out."""
    by_run: dict[tuple[str, int], list[dict]] = {}
    for r in train:
        if r.get("phase") != "pretrain" and "charts/success_rate" in r:
            by_run.setdefault((r["algo"], r["seed"]), []).append(r)
    if not by_run:
        return []
    reached = min(max(r["episodes"] for r in rows) for rows in by_run.values())
    edges = [e for e in (round(f * target) for f in SPAN_EDGES) if e <= reached]  # a run stopped early: its spans
    if len(edges) < 2:
        return []

    def in_span(rows: list[dict], lo: int, hi: int) -> list[float]:
        return [r["charts/success_rate"] for r in rows if lo < r["episodes"] <= hi]

    def covered(lo: int, hi: int) -> bool:
        return all(in_span(rows, lo, hi) for rows in by_run.values())

    i = 1
    while i < len(edges) - 1:  # join a span some run has no row in to the next one
        if covered(edges[i - 1], edges[i]):
            i += 1
        else:
            del edges[i]
    if len(edges) > 2 and not covered(edges[-2], edges[-1]):  # the last span: to the one before
        del edges[-2]
    spans = list(itertools.pairwise(edges))
    lines = ["| method | seeds | " + " | ".join(f"{_count(lo)}-{_count(hi)}" for lo, hi in spans) + " |",
             "|" + " --- |" * (2 + len(spans))]
    for algo in [a for a in NAMES if any(run[0] == a for run in by_run)]:
        seeds = sorted(s for a, s in by_run if a == algo)
        cells = []
        for lo, hi in spans:
            per_seed = [in_span(by_run[(algo, seed)], lo, hi) for seed in seeds]
            cells.append(summary_cell(summary_stats([sum(v) / len(v) for v in per_seed])) if all(per_seed) else "-")
        lines.append(f"| {NAMES[algo]} | {len(seeds)} | " + " | ".join(cells) + " |")
    return lines


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--raw", type=Path, default=HERE / "raw", help="the raw numbers (what results/study.py copies)")
    ap.add_argument("--out", type=Path, default=HERE, help="where tables.md, per_seed.csv and the figures go")
    args = ap.parse_args(argv)
    raw, out = args.raw, args.out
    programs = sorted(p for p in raw.iterdir() if p.is_dir()) if raw.exists() else []
    if not programs:
        raise SystemExit(f"no raw numbers under {raw}: run results/study.py first.")
    out.mkdir(parents=True, exist_ok=True)
    by_program = {p.name: eval_rows(p) for p in programs}
    configs = {name: config(raw / name) for name in by_program}
    presets = {name: c.get("preset") for name, c in configs.items()}
    targets = {name: c.get("protocol", {}).get("episodes") for name, c in configs.items()}
    trains = {name: online_rows(raw / name, targets[name]) for name in by_program}
    backends = {name: backend(c) for name, c in configs.items()}
    learners = {name: c.get("learner") for name, c in configs.items()}
    curves = {name: trains[name] + maddpg_curves(name, trains, presets, backends, learners) for name in by_program}
    try:  # the header names the raw folder as the repository does, or as given
        shown = raw.resolve().relative_to(HERE.parent)
    except ValueError:
        shown = raw
    lines = [f"# Tables (rebuilt by `python results/build.py` from {shown}/)", ""]
    apf = raw / "apf.json"
    if apf.exists():
        a = json.loads(apf.read_text())
        lines += ["## The APF demonstrator on the evaluation episodes", "",
                  "| setting | episodes | " + " | ".join(METRICS) + " |", "|" + " --- |" * (2 + len(METRICS))]
        for name, res in a["settings"].items():
            lines.append(f"| APF {name} | {a['episodes']} | " + " | ".join(f"{res[m]:.3f}" for m in METRICS) + " |")
        lines.append("")
    against = {name: against_paper(raw / name) for name in by_program}
    pooled = []  # (figure, its title, the pooled rows): the paper's protocol, then it with the GPU's order
    for figure, title, heading, which, what in (
            ("paper_method.png", "The paper's method", "the paper's method (preset `paper`)", paper_method,
             "of the paper's protocol and method as it reads (preset `paper`: raw inputs, a (magnitude, angle) "
             "head, Ornstein-Uhlenbeck noise, updates from the first minibatch, minibatches after the store)"),
            ("paper_protocol.png", "The paper's protocol, our choices", "the paper's protocol with our choices",
             paper_protocol,
             "of the paper's protocol with our choices (scaled inputs, Cartesian force head, decaying Gaussian noise), "
             "each iteration's minibatches drawn after its transition is stored, as Algorithm 1 orders it"),
            ("paper_protocol_gpu.png", "The paper's protocol, our choices, tuned order",
             "the paper's protocol with our choices as the `tuned` preset has them", paper_protocol_gpu,
             "of the `tuned` preset: the paper's protocol with our choices, each iteration's minibatches drawn "
             "before its transition is stored (`learner.sample_first`), the GPU's fast order"),
            ("paper_force_critic.png", "The paper's method, critics on forces",
             "the paper's method with critics on forces (preset `paper_force_critic`)", paper_force_critic,
             "of the `paper_force_critic` preset: the paper's method as it reads, with critics that take the force "
             "each (magnitude, angle) action means")):
        names = [name for name, rows in by_program.items() if rows and which(against[name])]
        if not names:
            continue
        names, rows = pooled_runs(names, by_program)
        pooled.append((figure, title, rows))
        lines += [f"## Tables II and III on {heading}", "",
                  f"Success on the 2,500 noise-free evaluation episodes of every run {what}, pooled over the programs "
                  + ", ".join(f"`{n}`" for n in names) + "; mean and 95% bootstrap interval over runs "
                  "(one run: its number alone). The paper's columns: its Tables II and III, means of 3 seeds.", "",
                  *paper_table(rows), "",
                  f"The same as a picture: `{figure}`.", ""]
    # The sample-efficiency figures: the runs of each pooled table's programs (the paper's method, our choices).
    efficiency = [(figure.replace(".png", "_efficiency.png"), title,
                   [name for name in by_program if trains[name] and which(against[name])])
                  for figure, title, which in (("paper_method.png", "The paper's method", paper_method),
                                               ("paper_protocol_gpu.png", "The paper's protocol, our choices, tuned "
                                                "order", paper_protocol_gpu))]
    efficiency = [e for e in efficiency if e[2]]
    demos = []  # (figure, its title, the rows, each with its program's "setting"): the CPU's, then the GPU's
    for figure, title, heading, base in (
            ("demonstrations.png", "The paper's protocol, our choices", "the paper's protocol with our choices", {}),
            ("demonstrations_gpu.png", "The paper's protocol, our choices, tuned order",
             "the paper's protocol with our choices as the `tuned` preset has them", OURS_GPU),
            ("demonstrations_paper.png", "The paper's method", "the paper's method (preset `paper`)", PAPER_METHOD),
            ("demonstrations_paper_force_critic.png", "The paper's method, critics on forces",
             "the paper's method with critics on forces (preset `paper_force_critic`)", PFC_METHOD)):
        kinds = {name: demonstrations(against[name], base, extra_points=base is PFC_METHOD)
                 for name in by_program if by_program[name]}
        names = [name for name, kind in kinds.items() if kind is not None]
        if len({kinds[name] for name in names}) < 2:
            continue
        per_kind = [pooled_runs([n for n in names if kinds[n] == kind], by_program)
                    for kind in sorted({kinds[n] for n in names}, key=settings_order)]
        names = [n for kept, _ in per_kind for n in kept]
        rows = [r | {"setting": kinds[r["program"]]} for _, kind_rows in per_kind for r in kind_rows]
        demos.append((figure, title, rows))
        lines += [f"## The demonstrations on {heading} (the paper's Section IV-E)", "",
                  "Success on the 2,500 noise-free evaluation episodes per method and set of demonstrations, pooled "
                  "over the programs " + "; ".join(
                      f"{kind}: " + ", ".join(f"`{n}`" for n in names if kinds[n] == kind)
                      for kind in sorted({kinds[n] for n in names}, key=settings_order)) + "; mean and 95% "
                  "bootstrap interval over runs (one run: its number alone). MADDPG learns from none: the "
                  "reference. The paper gives curves only (its Fig. 5 and 6).", "",
                  *demos_table(rows), "", f"The same as a picture: `{figure}`.", ""]
    forms = {name: run_forms(raw / name, configs[name]) for name in by_program}
    for i, form_table in enumerate(forms_pooled(by_program, forms)):
        lines += [f"## Forms pooled across programs ({i + 1})", "", *form_table, ""]
    for name, rows in by_program.items():
        if not rows:
            print(f"{raw / name}: no evaluation rows yet, left out of the tables", file=sys.stderr)
            continue
        points = list(dict.fromkeys(r["point"] for r in rows))
        paper = name == "main" or paper_demos(against[name])  # the paper's numbers beside ours
        lines += [f"## Program `{name}`", "", *table(rows, points, paper), ""]
        spans = span_table(curves[name], targets[name]) if targets[name] else []
        if spans:
            lines += ["Success of the exploring (noisy) training episodes, by span of training episodes (each seed's "
                      "training rows in the span averaged; mean and 95% bootstrap interval over seeds):", "", *spans, ""]
        series = episode_series(curves[name])
        if series and configs[name].get("sweep"):  # methods x forms: the screening's tables
            lines += ["Exploring success by span of training episodes, per method and form (each seed's chunks in "
                      "the span weighted by their episodes; mean and 95% bootstrap interval over seeds):", "",
                      *span_tables(series), ""]
        if series:
            lines += ["Sample efficiency: training episodes until a run's exploring success over its last 1,000 "
                      "episodes first reached each level (mean and 95% bootstrap interval over the seeds that did):",
                      "", *efficiency_table(series), ""]
    (out / "tables.md").write_text("\n".join(lines) + "\n")
    with open(out / "per_seed.csv", "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["program", "algo", "seed", "point", "episodes", *METRICS])
        for name, rows in by_program.items():
            for r in rows:
                w.writerow([name, r["algo"], r["seed"], r["point"], r["episodes"], *(r[f"eval/{m}"] for m in METRICS)])
    figures = 0
    for figure, title, rows in demos:
        fig = demos_figure(rows, title)
        fig.savefig(out / figure, dpi=120)
        plt.close(fig)
        figures += 1
    for figure, title, rows in pooled:
        fig = paper_figure(rows, title)
        fig.savefig(out / figure, dpi=120)
        plt.close(fig)
        figures += 1
    for name in by_program:  # a program that sweeps forms: each form's methods on a log axis of episodes
        series = episode_series(curves[name]) if configs[name].get("sweep") else {}
        if series:
            fig = screening_figure(series, f"{program_title(name)}: exploring success, first episodes")
            fig.savefig(out / f"early_{name}.png", dpi=110)
            plt.close(fig)
            fig = efficiency_figure(series, program_title(name), display)
            fig.savefig(out / f"efficiency_{name}.png", dpi=110)
            plt.close(fig)
            figures += 2
    for figure, title, names in efficiency:
        train = [r | {"program": name} for name in names for r in curves[name]]
        fig = efficiency_figure(episode_series(train), title, display)
        fig.savefig(out / figure, dpi=120)
        plt.close(fig)
        figures += 1
    for name, rows in by_program.items():
        for fig_name, fig_rows, kw in (
                (f"curves_{name}.png", curves[name],
                 dict(metrics=("charts/success_rate", "charts/episode_return"), bins=BINS, early=True,
                      title=f"{program_title(name)}: exploring training episodes")),
                (f"eval_{name}.png", rows, dict(title=f"{program_title(name)}: noise-free evaluations"))):
            if fig_rows:
                fig = plot(fig_rows, **kw)
                fig.savefig(out / fig_name, dpi=120)
                plt.close(fig)  # pyplot keeps every figure open until closed
                figures += 1
    print(f"wrote {out / 'tables.md'}, {out / 'per_seed.csv'} and {figures} figure(s)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
