"""A small batch of episodes shared by the viz tests (compiled once per session)."""

import collections
import types

import jax
import jax.numpy as jnp
import pytest
from rerun.chunk import RrdReader

from viz import record


def to_target(obs):
    """Full force straight at the target, turned a little so that episodes differ in length."""
    d = obs[..., 0:2]
    angle = jnp.arctan2(d[..., 1], d[..., 0]) / jnp.pi + 0.05
    return jnp.stack([jnp.ones_like(angle), angle], axis=-1)


@pytest.fixture(scope="session")
def rollout(env):
    """``episodes`` episodes of ``policy`` from ``reset_batch(PRNGKey(key))``: their states, steps and Trajectory."""
    key, episodes = 3, 3
    states, steps = record.simulate(env, to_target, jax.random.PRNGKey(key), episodes)
    traj = record.Trajectory.from_rollout(env, states, steps)
    return types.SimpleNamespace(states=states, steps=steps, traj=traj, policy=to_target, key=key, episodes=episodes)


def read_back(path):
    """Rows per entity path, the largest ``step`` and the number of blueprint stores of a .rrd file."""
    reader = RrdReader(path)
    rows, steps = collections.Counter(), []
    for chunk in reader.stream():
        rows[chunk.entity_path] += chunk.num_rows
        batch = chunk.to_record_batch()
        if "step" in batch.schema.names:
            steps += batch.column("step").to_pylist()
    return types.SimpleNamespace(rows=rows, last_step=max(steps), blueprints=len(reader.blueprints()))


@pytest.fixture(scope="session")
def read_rrd():
    """:func:`read_back`: what a written .rrd holds, read with rerun's own reader."""
    return read_back
