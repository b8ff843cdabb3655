"""Every loss term on hand-computed numbers (the arithmetic is in the comments)."""

import jax.numpy as jnp
import numpy as np
import pytest

from training.core import losses
from training.core.learner import Learner, Switches


def test_td_target_bootstraps_unless_terminated():
    r = jnp.array([1.0, 1.0])
    q_next = jnp.array([2.0, 2.0])
    y = losses.td_target(r, jnp.array([False, True]), q_next, 0.95)
    # not terminated: 1 + 0.95 * 2 = 2.9;  terminated: 1 + 0 = 1
    np.testing.assert_allclose(y, [2.9, 1.0], rtol=1e-6)


def test_critic_td_loss():
    # ((1 - 2)^2 + (3 - 1)^2) / 2 = (1 + 4) / 2 = 2.5
    assert float(losses.critic_td_loss(jnp.array([1.0, 3.0]), jnp.array([2.0, 1.0]))) == pytest.approx(2.5)


def test_pooled_td_loss_counts_each_demonstration_as_one_sample():
    q, y = jnp.array([1.0, 3.0, 0.0]), jnp.array([2.0, 1.0, 0.0])  # squared errors 1, 4, 0
    q_d, y_d = jnp.array([5.0]), jnp.array([2.0])  # squared error 9
    # with the demonstration: (1 + 4 + 0 + 9) / 4 = 3.5 (a loss of its own would give 5/3 + 9 = 10.67)
    assert float(losses.pooled_td_loss(q, y, q_d, y_d, 1.0)) == pytest.approx(3.5)
    # demonstrations switched off: the online mean alone, (1 + 4 + 0) / 3
    assert float(losses.pooled_td_loss(q, y, q_d, y_d, 0.0)) == pytest.approx(5 / 3)


def test_policy_loss_is_minus_the_mean_q():
    # -(1 + 2 + 6) / 3 = -3: minimising it raises Q (a flipped sign would descend Q)
    assert float(losses.policy_loss(jnp.array([1.0, 2.0, 6.0]))) == pytest.approx(-3.0)


def test_l2_norm_is_the_norm_not_its_square():
    # sqrt(3^2 + 4^2 + 0^2) = 5
    assert float(losses.l2_norm({"w": jnp.array([3.0, 4.0]), "b": jnp.zeros(1)})) == pytest.approx(5.0)


def test_bc_loss_and_mask():
    pi = jnp.array([[1.0, 0.0], [0.0, 2.0]])
    a = jnp.zeros((2, 2))
    # (1^2 + 2^2) / 2 = 2.5; masked to the first sample: (1 + 0) / 2 = 0.5 (divided by M, not by the kept count)
    assert float(losses.bc_loss(pi, a)) == pytest.approx(2.5)
    assert float(losses.bc_loss(pi, a, jnp.array([1.0, 0.0]))) == pytest.approx(0.5)


def test_pwd_beta_scaling_paper_and_td3bc():
    q_pi = jnp.array([1.0, -3.0])  # mean |Q| = (1 + 3) / 2 = 2
    w_rl, w_bc = losses.bc_scale(q_pi, 2.5, 0)
    # paper: beta = alpha / M * sum |Q| = 2.5 * 2 = 5 on the BC term, 1 on the RL term
    assert (float(w_rl), float(w_bc)) == pytest.approx((1.0, 5.0))
    w_rl, w_bc = losses.bc_scale(q_pi, 2.5, 1)
    # TD3+BC: lambda = alpha / mean |Q| = 2.5 / 2 = 1.25 on the RL term, 1 on the BC term
    assert (float(w_rl), float(w_bc)) == pytest.approx((1.25, 1.0))


def test_q_filter():
    # clone only where Q(o, a_demo) > Q(o, pi(o)): 2 > 1 yes, 0 > 1 no, 1 > 1 no
    np.testing.assert_array_equal(losses.q_filter(jnp.array([2.0, 0.0, 1.0]), jnp.ones(3)), [1.0, 0.0, 0.0])


def test_l2_and_plain_bc_only_in_pretraining():
    s = Switches(pretrain=1.0, pretrain_l2=1.0, pretrain_bc=1.0, online_demo=0.0)
    pre, online = Learner.weights(s, "pretrain"), Learner.weights(s, "online")
    assert float(pre.l2) == 1.0 and float(pre.bc) == 1.0 and float(pre.qfilter) == 0.0
    assert online.l2 is None and float(online.bc) == 0.0  # None: the online loss has no L2 term to compute
    marlwd = Learner.weights(Switches(online_demo=1.0), "online")
    assert float(marlwd.bc) == 1.0 and float(marlwd.qfilter) == 1.0 and float(marlwd.demo) == 1.0
    no_td = Learner.weights(Switches(online_demo=1.0), "online", demo_td=False)
    assert float(no_td.demo) == 0.0 and float(no_td.bc) == 1.0 and float(no_td.qfilter) == 1.0
