"""The fastest iteration row of an ``iteration_latency.py --only-flags --scheduling CONCURRENT`` JSON, as options.

Prints two words, ``training.pwd``'s options and ``train_throughput.py``'s, each joined by commas (``-``
for none); ``benchmarks/gpu_session.sh first`` runs the paper preset and the throughput rows with them.
A row must be at least 2% faster than the default to be picked, the spread between repeated rows on one
machine; an option whose actors disagree with XLA's default scheduling (beyond rounding) is not picked.
Without the dot merger the products have other shapes and round otherwise, and 1,000 warm-up updates
carry that further than rounding alone: those rows are allowed ``AGREEMENT_UNMERGED``, still far below
what a kernel run out of order would leave.

    python benchmarks/gpu_session_pick.py latency.json
"""

from __future__ import annotations

import json
import sys

SAMPLE_FIRST = "minibatch sampled before the store"
CONCURRENT = "scheduling CONCURRENT"
NO_DOT_MERGER = "no dot merger"
MARGIN = 0.98
AGREEMENT = 1e-3
AGREEMENT_UNMERGED = 5e-2


def options(what: str) -> tuple[list[str], list[str]]:
    pwd, tput = [], []
    if SAMPLE_FIRST in what:
        pwd.append("--learner.sample-first")
        tput.append("--sample-first")
    if CONCURRENT in what:
        pwd += ["--xla.scheduling", "CONCURRENT"]
        tput += ["--gpu-scheduling", "CONCURRENT"]
    if NO_DOT_MERGER in what:
        pwd.append("--xla.no-dot-merger")
        tput.append("--no-dot-merger")
    return pwd, tput


def pick(rows: list[dict]) -> str:
    """The ``what`` of the fastest eligible iteration row (the default's when none beats it by the margin)."""
    agreement = next((r["agreement"] for r in rows if "agreement" in r), {})
    iterations = [r for r in rows if r.get("runs") == 1 and r.get("what", "").startswith("iteration")
                  and "baseline" not in r["what"] and "again" not in r["what"] and "us" in r]
    if not iterations:
        raise SystemExit("no iteration rows in this file: give the JSON of iteration_latency.py --only-flags")
    default = next((r for r in iterations if r["what"].startswith("iteration (")), None)
    if default is None:
        raise SystemExit("no row of the default iteration (\"iteration (1 env, ...)\") in this file")
    best = default
    for r in iterations:
        if agreement.get(r["what"], 0.0) > (AGREEMENT_UNMERGED if NO_DOT_MERGER in r["what"] else AGREEMENT):
            continue
        if r["us"] < MARGIN * default["us"] and r["us"] < best["us"]:
            best = r
    return best["what"]


def main(argv: list[str]) -> None:
    if len(argv) != 1:
        raise SystemExit(__doc__)
    try:
        with open(argv[0]) as f:
            rows = json.load(f)["rows"]
    except (OSError, ValueError, KeyError) as e:
        raise SystemExit(f"cannot read the latency rows in {argv[0]} ({e}): the defaults stand") from None
    pwd, tput = options(pick(rows))
    print(",".join(pwd) or "-", ",".join(tput) or "-")


if __name__ == "__main__":
    main(sys.argv[1:])
