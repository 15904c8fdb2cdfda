"""ugv_gym: a Gymnasium environment of the paper's UGV, with pymunk physics and ray casts.

`import ugv_gym` registers `UGVAvoid-v0`; `gym.make("ugv_gym:UGVAvoid-v0")` works without the import.
`gym.make_vec("UGVAvoid-v0", num_envs=N, vectorization_mode="vector_entry_point")` builds the native vector
env (`ugv_gym.vector_env.UGVAvoidVectorEnv`), N robots stepped at once.
`python -m ugv_gym --controller fnn` shows a controller driving the paper field (`--record` writes a video).
"""

from gymnasium.envs.registration import register, registry

from ugv_common import __version__

from ugv_common.config import ConfigError
from ugv_gym.env import UGVAvoidEnv
from ugv_gym.env_config import EnvConfig, RewardConfig, load_env_config
from ugv_gym.layout import Layout, LayoutError, load_layout
from ugv_gym.scenarios import RandomFieldConfig, ScenarioError

MAX_EPISODE_STEPS = 600

if "UGVAvoid-v0" not in registry:
    register(id="UGVAvoid-v0", entry_point="ugv_gym.env:UGVAvoidEnv", max_episode_steps=MAX_EPISODE_STEPS,
             vector_entry_point="ugv_gym.vector_env:UGVAvoidVectorEnv")

__all__ = [
    "__version__",
    "ConfigError",
    "EnvConfig",
    "Layout",
    "LayoutError",
    "RandomFieldConfig",
    "RewardConfig",
    "ScenarioError",
    "UGVAvoidEnv",
    "load_env_config",
    "load_layout",
    "MAX_EPISODE_STEPS",
]
