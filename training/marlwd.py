"""MARLwD (after Nair et al. 2018): MADDPG with a demonstration buffer kept for the whole online phase.

No pretraining. Every online update of agent i draws, besides its M = 32 online samples, a
demonstration minibatch (``--learner.demo-batch``, default 8) that joins the TD minibatch (each
demonstration one sample among M + 8; ``--learner.no-demo-td`` leaves them out), and adds a
behaviour-cloning term with a Q-filter: clone a demonstrated action only where the critic prefers it,

    actor:   -Q_i(o, ..., pi_i(o_i), ...)
             + beta_i * (1/M_d) sum_demo 1[Q_i(o, a) > Q_i(o, ..., pi_i(o_i), ...)] ||pi_i(o_i) - a_i||^2

with beta_i PwD's scale (ours: the paper gives no weight), so that the comparison isolates when
the demonstrations are used.

    python -m training.marlwd
"""

if __name__ == "__main__":
    from training.cli import main

    main(("marlwd",), __doc__)
