"""Session-wide fixtures: JAX compiles slowly on the CI's CPU, so compiled functions are shared."""

import pytest

import mjflock


@pytest.fixture(scope="session")
def env():
    return mjflock.make("flocking")


@pytest.fixture(scope="session")
def jit_reset(env):
    return env.reset  # FlockEnv's entry points come jitted


@pytest.fixture(scope="session")
def jit_step(env):
    return env.step
