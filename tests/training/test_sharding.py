"""Runs sharded over a device mesh give the same results as on one device (4 simulated CPU devices)."""

import json
import os
import subprocess
import sys
import textwrap

import pytest

SCRIPT = textwrap.dedent("""
    import dataclasses, json, sys
    import jax
    from training.cli import program as make_program
    from training.core.config import PRESETS, RunConfig
    protocol, learner = PRESETS["smoke"]
    protocol = dataclasses.replace(protocol, demo_path=sys.argv[1] + "/demos.npz")
    cfg = RunConfig(preset="smoke", variants=("maddpg", "pwd"), num_seeds=2, protocol=protocol, learner=learner,
                    run_dir=sys.argv[1] + "/single")
    single = make_program(cfg).run()
    sharded_program = make_program(dataclasses.replace(cfg, shard=True, run_dir=sys.argv[1] + "/sharded"))
    leaf = jax.tree.leaves(sharded_program.programs.init(jax.numpy.zeros((4, 2), jax.numpy.uint32),
                                                  sharded_program.switches))[0]
    sharded = sharded_program.run()
    print("RESULT" + json.dumps({"devices": len(jax.devices()), "spread": len(leaf.sharding.device_set),
                                 "single": single["entries"], "sharded": sharded["entries"]}))
""")


@pytest.mark.slow
def test_sharded_runs_equal_single_device(tmp_path):
    env = dict(os.environ, XLA_FLAGS="--xla_force_host_platform_device_count=4", JAX_PLATFORMS="cpu")
    p = subprocess.run([sys.executable, "-c", SCRIPT, str(tmp_path)], capture_output=True, text=True, env=env,
                       timeout=900)
    assert p.returncode == 0, p.stderr[-3000:]
    out = json.loads(p.stdout.split("RESULT", 1)[1])
    assert out["devices"] == 4 and out["spread"] == 4
    assert len(out["single"]) == len(out["sharded"]) > 0
    for a, b in zip(out["single"], out["sharded"], strict=True):
        assert (a["algo"], a["point"], a["seeds"]) == (b["algo"], b["point"], b["seeds"])
        for m in ("success_rate", "return", "flock_distance", "length", "force"):
            for x, y in zip(a[m]["per_seed"], b[m]["per_seed"], strict=True):
                assert abs(x - y) <= 1e-4 * max(1.0, abs(x)), (a["algo"], a["point"], m, x, y)
