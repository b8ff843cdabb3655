"""Train several methods side by side in ONE program (vmapped over variants × seeds).

    python -m training.compare --variants pwd maddpg svl marlwd --num-seeds 5 --preset paper
"""

if __name__ == "__main__":
    from training.core.cli import main
    from training.variants import VARIANTS

    main(tuple(VARIANTS), __doc__)
