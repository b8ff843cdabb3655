"""Whether a change left the timed programs alone: hashes of the lowered training chunks, this tree and others.

    python benchmarks/program_hash.py                                  # this tree's hashes
    python benchmarks/program_hash.py --baseline old-tree              # beside a checkout's (git archive REV ... | tar x)
    python benchmarks/program_hash.py --learner '{"learning_starts": 5}' # with learner options changed

A GPU timing is only owed again where the program it times has changed. This lowers the ``paper``
preset's online chunk (PwD-MARL and MADDPG in one vmapped program, ``--iterations`` iterations) and
pretraining chunk with ``jax.jit(...).lower`` and prints the sha256 of each StableHLO text: the same
hash, the same program for XLA to compile, on any backend (lowering needs no GPU). Each tree runs in
a process of its own, with only that tree on ``sys.path``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # run as a script or with -m
import trees  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]

CHILD = """
import dataclasses, hashlib, json, sys
import jax, jax.numpy as jnp
import mjflock
from training.core import buffer as rb
from training.core.learner import Learner
from training.core.config import PRESETS
from training.variants import stacked
from functools import partial
from training.core.interact import online_chunk
iterations, changes = int(sys.argv[1]), json.loads(sys.argv[2])
_, cfg = PRESETS["tuned"]
learner = Learner(mjflock.make("flocking"), dataclasses.replace(cfg, **changes))
ts = jax.eval_shape(jax.vmap(learner.init), jax.vmap(jax.random.PRNGKey)(jnp.arange(2)), stacked(["pwd", "maddpg"]))
demos = jax.eval_shape(lambda: rb.from_arrays(jax.tree.map(lambda x: jnp.zeros((50,) + x.shape, x.dtype), learner.example)))
online = jax.jit(jax.vmap(partial(online_chunk, learner), in_axes=(0, None, None, None)), static_argnums=2)
pretrain = jax.jit(jax.vmap(learner.pretrain_chunk, in_axes=(0, None, None)), static_argnums=2)
texts = {"online": online.lower(ts, None, iterations, 10**9).as_text(),
         "pretrain": pretrain.lower(ts, demos, iterations).as_text()}
print("HASHES" + json.dumps({k: hashlib.sha256(v.encode()).hexdigest() for k, v in texts.items()}))
"""


def hashes(tree: Path, iterations: int, learner: dict) -> dict[str, str]:
    """The sha256 of each chunk's StableHLO, lowered by ``tree``'s code in a fresh process."""
    out = trees.run(tree, ["-c", CHILD, str(iterations), json.dumps(learner)], f"lowering {tree}'s programs",
                    env={"JAX_PLATFORMS": "cpu"}, timeout=900)
    if "HASHES" not in out:
        raise SystemExit(f"error: lowering {tree}'s programs printed no hashes: {out.strip()[-200:] or '(no output)'}")
    return json.loads(out.split("HASHES", 1)[1])


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--baseline", type=Path, action="append", default=[],
                    help="another tree (a checkout, or git archive REV mjflock training assets) to hash beside this one")
    ap.add_argument("--iterations", type=int, default=100, help="iterations (and pretraining updates) per chunk")
    ap.add_argument("--learner", default="{}", help="LearnerConfig fields to change, as JSON (this tree only)")
    args = ap.parse_args(argv)
    if args.iterations < 1:
        print("error: --iterations must be at least 1.", file=sys.stderr)
        return 1
    try:
        learner = json.loads(args.learner)
    except json.JSONDecodeError as e:
        print(f"error: --learner is not JSON ({e.msg}); write e.g. '{{\"learning_starts\": 5}}'.", file=sys.stderr)
        return 1
    sys.path.insert(0, str(ROOT))
    from training.core.learner import LearnerConfig

    fields = {f.name for f in dataclasses.fields(LearnerConfig)}
    if not isinstance(learner, dict) or set(learner) - fields:
        unknown = ", ".join(sorted(set(learner) - fields)) if isinstance(learner, dict) else "not an object"
        print(f"error: --learner must be a JSON object of LearnerConfig fields ({unknown}); see "
              "training/core/learner.py for them.", file=sys.stderr)
        return 1
    try:
        baselines = [(str(tree), trees.checkout(tree)) for tree in args.baseline]
    except SystemExit as e:
        print(e, file=sys.stderr)
        return 1
    rows = [(f"this tree{' ' + json.dumps(learner) if learner else ''}", hashes(ROOT, args.iterations, learner))]
    rows += [(name, hashes(tree, args.iterations, {})) for name, tree in baselines]
    mine = rows[0][1]
    print(f"| tree | online chunk ({args.iterations} iterations) | pretraining chunk | both as the first row's |")
    print("| --- | --- | --- | --- |")
    for i, (name, h) in enumerate(rows):
        same = "-" if i == 0 else ("yes" if h == mine else "no")
        print(f"| {name} | {h['online'][:16]} | {h['pretrain'][:16]} | {same} |")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
