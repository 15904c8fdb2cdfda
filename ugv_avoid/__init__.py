"""ugv_avoid: the glue between the env (ugv_gym) and the controllers (fnn_torch, PPO, expert).

Command-line tools (train-fnn, train-ppo, ugv-benchmark, export-fnn, ugv-replay), imitation datasets, the
shared evaluation loop and the controller registry live here, so that neither library imports the other.
"""

from ugv_common import __version__

__all__ = ["__version__"]
