"""Hyperparameter search with optuna: `tune-ppo` (the PPO baseline) and `tune-fnn` (train-fnn's recipe).

``study`` holds what both share (RDB storage, workers on a ugv_avoid.parallel backend, pruning, the CLI);
``ppo`` and ``fnn`` hold each search space and objective. Needs the ``[tune]`` extra.
"""
