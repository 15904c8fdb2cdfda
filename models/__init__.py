"""Package data (installed as ``ugv_common.models``): the shipped FNN and PPO controllers.

Read them with :func:`ugv_common.resources.model_path`; this file only makes the folder a package.
"""
