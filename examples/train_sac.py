"""A user's own SAC on UGVAvoid-v0 with plain stable-baselines3; its model then runs through ugv-benchmark.

    python examples/train_sac.py --timesteps 20000 --out runs/sac
    ugv-convert-sb3 runs/sac/vecnormalize.pkl
    ugv-benchmark --controllers sac=sb3:runs/sac/model.zip,fnn,ppo
"""
import argparse

import torch
from stable_baselines3 import SAC
from stable_baselines3.common.env_util import make_vec_env
from stable_baselines3.common.vec_env import VecNormalize

import ugv_gym  # noqa: F401  (registers UGVAvoid-v0)

parser = argparse.ArgumentParser()
parser.add_argument("--timesteps", type=int, default=20_000)
parser.add_argument("--out", default="runs/sac")
args = parser.parse_args()
torch.set_num_threads(1)
env = VecNormalize(make_vec_env("UGVAvoid-v0", n_envs=1, seed=0, env_kwargs={"scenario": "random"}), norm_reward=False)
model = SAC("MlpPolicy", env, seed=0, device="cpu", policy_kwargs={"net_arch": [128, 128]})
model.learn(total_timesteps=args.timesteps)
model.save(f"{args.out}/model.zip")
env.save(f"{args.out}/vecnormalize.pkl")
