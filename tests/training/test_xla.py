"""Programs compiled ahead in a background thread: the same executable a call would compile, used only where the
call matches what was compiled, and compiled once per program and call."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from training.core import xla


def _program():
    return jax.jit(lambda x, n, y: {"out": jnp.sin(x) * n + y.sum()}, static_argnums=1, donate_argnums=0)


def test_a_matching_call_runs_the_executable_compiled_ahead_with_the_jitted_result():
    f = _program()
    x, y = jnp.linspace(0.0, 1.0, 7), jnp.arange(3.0)
    want = np.asarray(f(jnp.array(x), 3, y)["out"])  # donated: a copy
    a = xla.Ahead(f, (x, 3, y), static_argnums=(1,))
    x = x + 0  # the caller may donate or drop what it passed: only shapes were read
    got = a(jnp.linspace(0.0, 1.0, 7), 3, y)
    assert a.hits == 1 and a.error is None
    np.testing.assert_array_equal(np.asarray(got["out"]), want)


@pytest.mark.parametrize("change", ["shape", "dtype", "static", "python scalar"])
def test_any_other_call_goes_to_the_jitted_function(change):
    f = _program()
    x, y = jnp.ones(4), jnp.ones(2)
    a = xla.Ahead(f, (x, 2, y), static_argnums=(1,))
    args = {"shape": (jnp.ones(5), 2, y), "dtype": (jnp.ones(4, jnp.float16), 2, y), "static": (jnp.ones(4), 3, y),
            "python scalar": (jnp.ones(4), 2, 1.5)}[change]
    want = np.sin(np.asarray(args[0], np.float32)) * args[1] + np.sum(args[2])  # before the call donates x
    got = a(*args)
    assert a.hits == 0
    np.testing.assert_allclose(np.asarray(got["out"]), want, rtol=1e-3)


def test_a_failed_compile_raises_where_the_call_is_made():
    f = jax.jit(lambda x: x @ x)  # a vector of 3 against itself works; a (2, 3) matrix does not
    a = xla.Ahead(f, (jnp.ones((2, 3)),))
    a.wait()
    assert a.error is not None
    with pytest.raises(TypeError, match="dot_general"):
        a(jnp.ones((2, 3)))


def test_a_program_compiles_ahead_once_per_call_signature():
    programs = xla.ChunkPrograms(init=None, pretrain=None, online=_program(), evaluate=None, ahead={})
    x, y = jnp.ones(4), jnp.ones(2)
    first = xla.ahead(programs, "online", (x, 2, y), (1,))
    assert xla.ahead(programs, "online", (jnp.zeros(4), 2, y), (1,)) is first  # the same shapes: found compiled
    assert xla.ahead(programs, "online", (x, 5, y), (1,)) is not first
    assert len(programs.ahead) == 2
