"""The sensing pipeline of UGVAvoid-v0, built in one place from an `EnvConfig`.

The env, the vector env, `ugv-replay` (a recorded log through the same fusion) and `export-fnn` (the fusion in C) all build
their sensors here, so the three cannot disagree about which models, fault injection and fusion a config
means.
"""

from __future__ import annotations

from ugv_gym.env_config import EnvConfig
from ugv_gym.faults import resolve_faults
from ugv_gym.fusion import AdaptiveFusion, PaperFusion
from ugv_gym.sensors import IdealSensors, RealisticSensors


def make_sensors(config: EnvConfig, with_faults: bool = True, count: int = 1) -> IdealSensors | RealisticSensors:
    """The sensors `config` describes: ideal rays, or the realistic pairs with their faults and fusion.

    Args:
        config: the env config (`sensors`, `sensor_models`, `samples_per_step`, `fusion`, `adaptive_fusion`,
            `faults`, the body).
        with_faults: inject `config.faults`; False for a log replay, whose readings hold their faults already.
        count: robots the (batch-native) sensors serve: 1 for the single env, N for the vector env.
    """
    if config.sensors == "ideal":
        return IdealSensors(config.robot_body, config.ideal_max_range_m, count)
    return realistic_sensors(config, with_faults, count)


def realistic_sensors(config: EnvConfig, with_faults: bool = True, count: int = 1) -> RealisticSensors:
    """The realistic sensors of `config`, whatever its `sensors` setting says (the fusion's home)."""
    return RealisticSensors(config.robot_body, config.sensor_models, config.samples_per_step, config.fusion,
                            config.adaptive_fusion, resolve_faults(config.faults) if with_faults else None, count)


def make_fusion(config: EnvConfig) -> AdaptiveFusion | PaperFusion:
    """A fresh pair fusion (empty state) of the kind and settings the env's realistic sensors use for `config`."""
    return realistic_sensors(config, with_faults=False).fusion
