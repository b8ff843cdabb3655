"""Train several methods side by side in ONE program (vmapped over variants × seeds).

    python -m training.compare --variants pwd maddpg svl marlwd --num-seeds 5 --preset paper

Without --variants it trains the paper's seven (``training.variants.PAPER``); the extensions beyond the
paper (``pwd_online_bc``) train only when named.
"""

from training.variants import PAPER

DEFAULT_VARIANTS = tuple(PAPER)

if __name__ == "__main__":
    from training.cli import main

    main(DEFAULT_VARIANTS, __doc__)
