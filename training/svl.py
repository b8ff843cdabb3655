"""SVL-MARL (after AlphaStar, Vinyals et al. 2019): supervised pretraining of the actors, then MADDPG.

Before interaction, S_pretrain updates per agent of the actor alone on the demonstrations:

    actor:   beta_i * ||pi_i(o_i) - a_i||^2      (the critic is not pretrained)

(beta_i is PwD's scale; with Adam the loss scale barely matters.) Then MADDPG online.

    python -m training.svl
"""

from training.core.learner import Switches

VARIANTS = {"svl": Switches(pretrain=1.0, pretrain_critic=0.0, pretrain_l2=0.0, pretrain_rl=0.0, pretrain_bc=1.0)}

if __name__ == "__main__":
    from training.core.cli import main

    main(("svl",), __doc__, family=tuple(VARIANTS))
