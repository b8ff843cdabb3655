"""Looking at flocking: rerun recordings, the replay CLI and learning-curve plots.

* :mod:`viz.record`: episodes to a headless ``.rrd`` file (the only module that imports rerun);
  ``record_policy(env, policy_fn, key, num_episodes, path)`` and ``record_rollout(env, trajectory, path)``.
* :mod:`viz.replay`: ``python -m viz.replay --source apf|demos|run ...`` writes one and prints ``rerun FILE``.
* :mod:`viz.plots`: ``python -m viz.plots runs/A runs/B --out fig.png``, success and return against episodes.

Submodules are imported on use, so ``import viz`` needs neither rerun nor matplotlib.
"""
