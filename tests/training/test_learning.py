"""The learning check: pretraining alone on the standard demonstrations (about 4 minutes of a 2-core CPU): behind
the slow marker, for CI's 15 minutes. The default run pins each method's losses to hand-computed values
(``test_method_losses.py``), which a wrong algorithm fails in seconds."""

from functools import partial

import jax
import pytest

import mjflock
from training.core.interact import evaluate
from training.core.learner import Learner, LearnerConfig
from training.demos import generate_demos
from training.variants import VARIANTS

PRETRAIN_UPDATES = 20_000


@pytest.mark.slow
def test_pretraining_on_standard_demonstrations_reaches_0_6_success():
    """PwD-MARL's pretraining alone (actor and critic, the paper's losses) on 3,000 standard APF
    episodes: the cloned policy succeeds in at least 60% of 1,000 fresh noise-free episodes.

    The CPU default's pretraining (minibatch 256 per agent; the paper's is 32 for 300,000 updates).
    It reached 0.41 while the other agents' positions were scaled by half the map; scaled by one agent
    diameter (``training/core/learner.py``) it passes (``benchmarks/learning_cpu.md``).
    """
    env = mjflock.make("flocking")
    demos = generate_demos(env, "standard", 3000, seed=0, verbose=False)
    assert demos.success_rate > 0.75
    learner = Learner(env, LearnerConfig(pretrain_batch_size=256, tau=0.005))
    ts = learner.init(jax.random.PRNGKey(0), VARIANTS["pwd"])
    ts, metrics = jax.jit(learner.pretrain_chunk, static_argnums=2)(ts, demos.buffer(), PRETRAIN_UPDATES)
    assert int(ts.pretrain_steps) == PRETRAIN_UPDATES
    result = jax.jit(partial(evaluate, learner), static_argnums=2)(ts, jax.random.PRNGKey(2027), 1000)
    assert float(result["success_rate"]) >= 0.6, f"success {float(result['success_rate']):.3f} after pretraining"
