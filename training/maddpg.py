"""MADDPG (Lowe et al. 2017): the online method every other one builds on.

Centralised critics Q_i(o_1..o_n, a_1..a_n), decentralised actors pi_i(o_i), 3 × 64 tanh layers,
Adam 1e-3, gamma 0.95, soft targets tau, minibatch 32 per agent, Gaussian exploration noise.
For agent i, on a minibatch from the replay buffer D (``training/core/learner.py``):

    critic:  (Q_i(o, a) - y_i)^2,   y_i = r_i + gamma (1 - terminated) Q'_i(o', pi'_1(o'_1), ..., pi'_n(o'_n))
    actor:   -Q_i(o, a_1, ..., pi_i(o_i), ..., a_n)

A time-limit truncation bootstraps from its true last observation; success and collision do not.
No demonstrations, no pretraining.

    python -m training.maddpg                 # the CPU default (training/core/config.py PRESETS)
    python -m training.maddpg --preset paper  # the paper's protocol (GPU)
"""

if __name__ == "__main__":
    from training.cli import main

    main(("maddpg",), __doc__)
