"""Training: MADDPG, PwD-MARL (and its ablations), SVL-MARL, MARLwD; demonstrations from an APF.

Each method is one file (``maddpg.py``, ``pwd.py``, ``svl.py``, ``marlwd.py``) defining its
switches; ``training.variants.VARIANTS`` names them all, and ``python -m training.compare`` trains
any of them side by side in one program.
"""
