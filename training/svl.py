"""SVL-MARL (after AlphaStar, Vinyals et al. 2019): supervised pretraining of the actors, then MADDPG.

Before interaction, S_pretrain updates per agent of the actor alone on the demonstrations:

    actor:   beta_i * ||pi_i(o_i) - a_i||^2      (the critic is not pretrained)

(beta_i is PwD's scale; with Adam the loss scale barely matters.) Then MADDPG online.

    python -m training.svl
"""

if __name__ == "__main__":
    from training.cli import main

    main(("svl",), __doc__)
