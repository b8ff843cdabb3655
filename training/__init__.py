"""Training: MADDPG, PwD-MARL (and its ablations), SVL-MARL, MARLwD; demonstrations from an APF.

Each method is the one learner of ``training/core/`` with its switches (``training/variants.py``, the table of
them); ``maddpg.py``, ``pwd.py``, ``svl.py`` and ``marlwd.py`` describe the methods and start their command lines,
and ``python -m training.compare`` trains any of them side by side in one program.
"""
