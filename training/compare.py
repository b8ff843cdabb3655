"""Train several methods side by side in ONE program (vmapped over variants × seeds).

    python -m training.compare --variants pwd maddpg svl marlwd --num-seeds 5 --preset paper

Without --variants it trains the paper's seven (``training.variants.PAPER``); the extensions beyond the
paper (``pwd_online_bc``) train only when named.
"""

if __name__ == "__main__":
    from training.core.cli import main
    from training.variants import PAPER

    main(tuple(PAPER), __doc__)
