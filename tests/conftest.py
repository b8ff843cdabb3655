"""Session-wide fixtures: JAX compiles slowly on the CI's CPU, so compiled functions are shared."""

import jax
import pytest

import mjflock


@pytest.fixture(scope="session")
def env():
    return mjflock.make("flocking")


@pytest.fixture(scope="session")
def jit_reset(env):
    return jax.jit(env.reset)


@pytest.fixture(scope="session")
def jit_step(env):
    return jax.jit(env.step)
