"""PwD-MARL (Qiu et al. 2022): pretrain MADDPG's actors and critics on demonstrations, then train online.

Algorithm 1. Before any interaction, S_pretrain updates per agent on minibatches of M = 32 drawn
from the demonstration buffer P (``training/demos.py``, made by the APF controller):

    critic:  (Q_i(o, a) - y_i)^2 + alpha_critic * ||theta_Q_i||_2          (alpha_critic = 2e-5)
    actor:   -Q_i(o, ..., pi_i(o_i), ...) + beta_i * ||pi_i(o_i) - a_i||^2
             beta_i = alpha_actor / M * sum |Q_i(o, ..., pi_i(o_i), ...)|   (alpha_actor = 2.5, no gradient)

with soft target updates after every step. Then MADDPG online (``training/maddpg.py``): no BC term,
no L2 term. ``--learner.beta-form td3bc`` uses TD3+BC's lambda = alpha / mean|Q| on the RL term instead.

The ablations are this method minus one switch:

    pwd_no_bc            the actor is pretrained with -Q alone
    pwd_no_rl            the actor is pretrained with beta * BC alone (the critic still is)
    pwd_no_overfitting   the critic is pretrained without the L2 term

One variant beyond the paper, left out of ``training.compare``'s default set and of ``results/study.py``:

    pwd_online_bc        PwD's pretraining, then MARLwD's online updates (its Q-filtered BC term and its
                         demonstrations in the TD minibatch, ``training/marlwd.py``) instead of MADDPG's:
                         does keeping the demonstrations online keep what pretraining taught?

    python -m training.pwd                                # the CPU default: makes demos, pretrains, trains, evaluates
    python -m training.pwd --preset paper                 # the paper's protocol (GPU)
    python -m training.pwd --variants pwd pwd_no_bc pwd_no_rl pwd_no_overfitting --num-seeds 10
"""

if __name__ == "__main__":
    from training.cli import main

    main(("pwd",), __doc__)
