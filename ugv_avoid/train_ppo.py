"""train-ppo: stable-baselines3 PPO on UGVAvoid-v0 random fields, with held-out validation and resumable runs.

    train-ppo [--config ppo|YAML] [--set key=value ...] [--out DIR] [--resume DIR]

A run directory holds: `config.yaml` (the resolved config, written once), `checkpoints/latest/` (policy,
optimizer, normaliser statistics and counters, written atomically every `checkpoint_every_steps` and on
Ctrl-C), `best/` (the model with the best validation success so far), `final/`, `evaluations.csv` and
`learning_curve.png`. Model folders and checkpoints are the pickle-free format of `ugv_avoid.ppo_files`.

`--resume DIR` continues exactly the run that was trained: it refuses a `--set` (or an edited
`config.yaml`) that would change it, except the budget and the display (`RESUME_SETTABLE`); the budget in
force is kept in the checkpoint, and `config.yaml` is never rewritten.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable

import numpy as np

from ugv_avoid import seeds
from ugv_avoid.cli import UsageError, load_config, new_run_dir, run_cli, training_parser
from ugv_avoid.batch_evaluation import run_batch
from ugv_avoid.evaluation import run_episodes, summarize
from ugv_avoid.io import atomic_path, write_json, write_yaml
from ugv_avoid.ppo import OBSERVATIONS, PPOController, algorithm, make_env
from ugv_avoid.ppo_files import (LEGACY_FILES, MAX_FRAME_STACK, MAX_LSTM_UNITS, POLICIES, ObservationNormalizer, PolicyMeta,
                                 policy_kwargs, read_model, read_optimizer_state, write_model)
from ugv_common.config import ConfigError, apply_overrides, check_choice, check_count, check_range, from_dict, read_json_file, shown, to_dict
from ugv_common.optional import install_hint, is_installed
from ugv_gym.env_config import OBSERVATIONS as ENV_OBSERVATIONS, EnvConfig

#: --config's default: configs/ppo.yaml.
DEFAULT_CONFIG = "ppo"
#: Settings `--resume` may change: the budget, the display and the env's processes (the shards give the same
#: rollouts whatever their number). Every other one shapes what is trained.
RESUME_SETTABLE = ("total_timesteps", "progress_bar", "vec_env_workers")


@dataclass(frozen=True)
class PPOTrainConfig:
    """Settings of a PPO run (steps are environment steps summed over all envs).

    Attributes:
        total_timesteps: training budget.
        n_envs: parallel envs (robots of the vector env).
        vec_env: "vector" (the native vector env, all robots stepped at once; `ugv_avoid.sb3_vec_env`),
            "dummy" (gym.make envs in this process) or "subproc" (one process each).
        vec_env_workers: processes the native vector env's robots are split over, stepped at once: this one
            and `vec_env_workers - 1` spawned workers (`ugv_avoid.sharded_vec_env`). The rollouts, and so the
            run, are the same bit for bit whatever the number. On two cores 2 ran the route recipe 1.11x
            faster with one torch thread and 1.43x with two (README, "PPO results"). Only with vec_env "vector".
        normalize_observations: running mean/variance normalisation (VecNormalize), saved with the model.
        observation: the policy's inputs: "standard" (the env's observation as it is) or "extended" (plus the
            distance to the goal). Not the env's observation (standard, memory or route): that is `env.observation`.
        env: the UGVAvoid-v0 config (EnvConfig keys, e.g. reward weights, all honoured), parsed once; `scenario`
            defaults to random, the training fields (PPO resets on seeds.TRAIN, validates on seeds.VALIDATION);
            a layout file, a folder of them or a list trains on those layouts, the seeds then driving the sensor
            noise and which layout each episode gets.
        train_fields: training episodes cycle through the first `train_fields` training fields (seeds.TRAIN);
            each is drawn, and its geodesic grid planned, once per process (a new field costs ~40 ms, over
            a hundred steps' worth), so a pool within the field caches (8,192) trains several times faster
            than fresh fields every episode; the sensor noise differs at every visit.
        policy: "mlp" (SB3's PPO, a feed-forward policy) or "lstm" (sb3-contrib's RecurrentPPO: an LSTM
            before the policy and value layers, its state carried from step to step).
        frame_stack: the policy reads the last `frame_stack` (normalised) observations, oldest first (SB3's
            VecFrameStack; zeros before the episode's first): 1 = only the current one.
        lstm_hidden_size: units of the LSTM (policy "lstm").
        policy_layers: hidden layer sizes of the policy and value networks.
        learning_rate, learning_rate_final: linear schedule from the first to the second.
        ent_coef, ent_coef_final: entropy bonus, linearly annealed.
        n_steps, batch_size, n_epochs, gamma, gae_lambda, clip_range, vf_coef, max_grad_norm: PPO.
        eval_every_steps, eval_episodes: validation on VALIDATION seeds; the best success rate is kept.
        checkpoint_every_steps: resumable checkpoint period.
        seed: seeds the networks, the sampling and the training-field offset.
        torch_threads: torch's threads for SB3's updates (the rollout's forward passes always run on one: a
            second thread only adds a wake-up to each of their small ops). 1 (default): a run repeats bit for
            bit on any machine. 2 on two cores is about 1.3-1.6x faster end to end (README, "PPO results");
            torch's kernels may round differently with another thread count, so such a run then repeats bit
            for bit only with the same count.
        tensorboard: write TensorBoard logs to <run>/tensorboard (needs the `tensorboard` extra).
        progress_bar: show a progress bar.
    """

    total_timesteps: int = 3_000_000
    n_envs: int = 8
    vec_env: str = "vector"
    vec_env_workers: int = 1
    normalize_observations: bool = True
    observation: str = "standard"
    env: EnvConfig = field(default_factory=lambda: EnvConfig(scenario="random"))
    train_fields: int = len(seeds.TRAIN)
    policy: str = "mlp"
    frame_stack: int = 1
    lstm_hidden_size: int = 64
    policy_layers: tuple[int, ...] = (128, 128)
    learning_rate: float = 3e-4
    learning_rate_final: float = 3e-5
    ent_coef: float = 0.01
    ent_coef_final: float = 0.0
    n_steps: int = 256
    batch_size: int = 1024
    n_epochs: int = 10
    gamma: float = 0.99
    gae_lambda: float = 0.95
    clip_range: float = 0.2
    vf_coef: float = 0.5
    max_grad_norm: float = 0.5
    eval_every_steps: int = 100_000
    eval_episodes: int = 50
    checkpoint_every_steps: int = 100_000
    seed: int = 0
    torch_threads: int = 1
    tensorboard: bool = False
    progress_bar: bool = True

    def __post_init__(self) -> None:
        # Counts and rates, each with its floor and a ceiling far beyond any sensible run.
        for name, high in (("total_timesteps", 10**10), ("n_envs", 4096), ("train_fields", len(seeds.TRAIN)), ("n_steps", 10**6), ("batch_size", 10**7),
                           ("n_epochs", 1000), ("eval_every_steps", 10**10), ("eval_episodes", len(seeds.VALIDATION)),
                           ("checkpoint_every_steps", 10**10), ("frame_stack", MAX_FRAME_STACK), ("torch_threads", 256),
                           ("lstm_hidden_size", MAX_LSTM_UNITS)):
            check_count(name, getattr(self, name), 1, high)
        for name in ("learning_rate", "learning_rate_final"):
            check_range(name, getattr(self, name), 1e-10, 1.0)
        for name in ("gamma", "gae_lambda"):
            check_range(name, getattr(self, name), 1e-6, 1.0)
        check_range("clip_range", self.clip_range, 1e-6, 10.0)
        check_range("max_grad_norm", self.max_grad_norm, 1e-6, 1e6)
        for name in ("ent_coef", "ent_coef_final"):
            check_range(name, getattr(self, name), 0.0, 10.0)
        check_range("vf_coef", self.vf_coef, 0.0, 1000.0)
        check_choice("vec_env", self.vec_env, ("vector", "dummy", "subproc"))
        check_count("vec_env_workers", self.vec_env_workers, 1, self.n_envs)
        if self.vec_env_workers > 1 and self.vec_env != "vector":
            raise ConfigError(f"vec_env_workers: {self.vec_env_workers} needs vec_env vector (vec_env {self.vec_env!r} "
                              f"has its own processes: subproc runs one per env)")
        if self.observation in ENV_OBSERVATIONS and self.observation not in OBSERVATIONS:  # a common mix-up
            raise ConfigError(f"observation: {self.observation!r} is an env observation: set env.observation={self.observation} "
                              f"(observation picks the policy's inputs, one of {list(OBSERVATIONS)})")
        check_choice("observation", self.observation, OBSERVATIONS)
        check_choice("policy", self.policy, POLICIES)
        if self.policy == "lstm" and self.frame_stack > 1:
            raise ConfigError(f"frame_stack: an lstm policy keeps its own memory; use frame_stack 1, got {self.frame_stack}")
        if not 1 <= len(self.policy_layers) <= 8:
            raise ConfigError(f"policy_layers: need 1 to 8 hidden layers, got {len(self.policy_layers)}")
        for index, size in enumerate(self.policy_layers):
            check_count(f"policy_layers[{index}]", size, 1, 4096)
        check_count("seed", self.seed, 0, 2**32 - 1)
        if self.tensorboard and not is_installed("tensorboard"):
            raise ConfigError(f"tensorboard: {install_hint('tensorboard', 'tensorboard', 'tensorboard=true')}")


def evaluate_policy_on_validation(directory: Path, config: PPOTrainConfig) -> dict[str, float]:
    """Success/collision/timeout rates and mean return of a saved model on the first VALIDATION fields.

    Batched on the vector env (`run_batch`, the same episodes and metrics as one env per episode), except
    for the extended observation, which reads the goal distance from its env one step at a time.
    """
    field_seeds = seeds.take(seeds.VALIDATION, config.eval_episodes)
    if config.observation == "extended":
        from ugv_avoid.ppo import make_env as make

        env = make(config.env, config.observation, train_seeds=False)
        results = run_episodes(env, PPOController(directory, env=env), field_seeds)
        env.close()
    else:
        results = run_batch(PPOController(directory), [(seed, None) for seed in field_seeds], {"config": config.env},
                            robots=len(field_seeds))
    return {**summarize(results), "mean_return": float(np.mean([r.episode_return for r in results]))}


def policy_meta(config: PPOTrainConfig) -> PolicyMeta:
    """What a model folder of this run says about its policy (`controller.json`)."""
    return PolicyMeta(config.observation, 2 if config.env.step_length_action else 1, tuple(config.policy_layers),
                      config.normalize_observations, to_dict(config.env), policy=config.policy,
                      frame_stack=config.frame_stack, lstm_hidden_size=config.lstm_hidden_size)


def save_model(model, directory: Path, config: PPOTrainConfig, with_optimizer: bool = False) -> None:
    """Write a self-contained model folder (policy, normaliser statistics, metadata), atomically per file."""
    vec_normalize = model.get_vec_normalize_env()
    write_model(directory, model.policy, policy_meta(config),
                ObservationNormalizer.of(vec_normalize) if vec_normalize is not None else None,
                optimizer=model.policy.optimizer if with_optimizer else None)


def _linear(start: float, end: float):
    return lambda progress_remaining: end + (start - end) * progress_remaining


class RunCallback:
    """Builds the SB3 callback that evaluates, checkpoints, anneals the entropy bonus and shows progress."""

    def __init__(self, run_dir: Path, config: PPOTrainConfig, state: dict[str, Any],
                 on_evaluation: Callable[[int, dict[str, float]], None] | None = None):
        import torch
        from stable_baselines3.common.callbacks import BaseCallback
        from tqdm.auto import tqdm

        outer = self

        class _Callback(BaseCallback):
            def _on_training_start(self) -> None:
                outer.bar = tqdm(total=config.total_timesteps, initial=self.num_timesteps, unit="step",
                                 desc="train-ppo", disable=not config.progress_bar, dynamic_ncols=True)

            def _on_step(self) -> bool:
                done = self.num_timesteps
                outer.bar.update(done - outer.bar.n)
                fraction = min(done / config.total_timesteps, 1.0)
                self.model.ent_coef = config.ent_coef + (config.ent_coef_final - config.ent_coef) * fraction
                for info in self.locals.get("infos", []):
                    if "episode" in info:
                        outer.state["train_returns"].append([done, float(info["episode"]["r"])])
                if done >= outer.state["next_eval"]:
                    outer.state["next_eval"] += config.eval_every_steps
                    outer.evaluate(self.model, done)
                if done >= outer.state["next_checkpoint"]:
                    outer.state["next_checkpoint"] += config.checkpoint_every_steps
                    outer.checkpoint(self.model)
                return True

            def _on_rollout_start(self) -> None:
                # The rollout's forward passes are a few small ops between env steps: a second thread only
                # adds a wake-up to each (measured: 6x slower passes on two threads); the updates use them.
                torch.set_num_threads(1)

            def _on_rollout_end(self) -> None:
                torch.set_num_threads(config.torch_threads)

            def _on_training_end(self) -> None:
                outer.bar.close()

        self.callback = _Callback()
        self.run_dir, self.config, self.state, self.on_evaluation = run_dir, config, state, on_evaluation

    def evaluate(self, model, steps: int) -> None:
        candidate = self.run_dir / "checkpoints" / "candidate"
        save_model(model, candidate, self.config)
        metrics = evaluate_policy_on_validation(candidate, self.config)
        record = {"timesteps": steps, **metrics, "wall_s": time.perf_counter() - self.state["wall_start"] + self.state["wall_before"]}
        self.state["evaluations"].append(record)
        if (metrics["success_rate"], metrics["mean_return"]) > tuple(self.state["best"]):
            self.state["best"] = [metrics["success_rate"], metrics["mean_return"]]
            best = self.run_dir / "best"
            shutil.rmtree(best, ignore_errors=True)
            shutil.copytree(candidate, best)
        self.bar.write(f"[{steps:>9,} steps] validation success {metrics['success_rate']:.0%} collision "
                       f"{metrics['collision_rate']:.0%} timeout {metrics['timeout_rate']:.0%} return {metrics['mean_return']:.2f}")
        write_evaluations(self.run_dir, self.state["evaluations"])
        plot_learning_curve(self.run_dir, self.state)
        if self.on_evaluation is not None:  # e.g. tune-ppo's pruning, which may stop the run here
            self.on_evaluation(steps, metrics)

    def checkpoint(self, model) -> None:
        """Latest resumable state: policy, optimizer, normaliser statistics, counters and the config in force.
        Written beside the old one and swapped in by renames, so an interruption leaves one of the two whole."""
        root = self.run_dir / "checkpoints"
        staging = root / "latest.tmp"
        shutil.rmtree(staging, ignore_errors=True)
        save_model(model, staging, self.config, with_optimizer=True)
        state = dict(self.state, timesteps=model.num_timesteps, n_updates=model._n_updates,
                     resets=model.get_env().get_attr("resets"), config=to_dict(self.config),
                     wall_before=time.perf_counter() - self.state["wall_start"] + self.state["wall_before"])
        state.pop("wall_start")
        write_json(staging / "state.json", state)
        latest = root / "latest"
        old = root / "latest.old"
        shutil.rmtree(old, ignore_errors=True)
        if latest.exists():
            latest.rename(old)
        staging.rename(latest)
        shutil.rmtree(old, ignore_errors=True)


def write_evaluations(run_dir: Path, evaluations: list[dict[str, Any]]) -> None:
    if not evaluations:
        return
    with atomic_path(run_dir / "evaluations.csv") as tmp, open(tmp, "w", newline="") as handle:
        writer = csv.DictWriter(handle, fieldnames=list(evaluations[0]))
        writer.writeheader()
        writer.writerows(evaluations)


def _legend(axes, loc: str) -> None:
    """A legend of the axes' labelled lines; none before there are any (matplotlib warns on an empty legend)."""
    if axes.get_legend_handles_labels()[0]:
        axes.legend(loc=loc)


def plot_learning_curve(run_dir: Path, state: dict[str, Any]) -> None:
    """learning_curve.png: validation success/collision rates and training returns vs environment steps."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    evaluations = state["evaluations"]
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(7, 6), sharex=True)
    if evaluations:
        steps = [e["timesteps"] for e in evaluations]
        top.plot(steps, [e["success_rate"] for e in evaluations], "o-", label="success")
        top.plot(steps, [e["collision_rate"] for e in evaluations], "s-", label="collision")
        top.plot(steps, [e["timeout_rate"] for e in evaluations], "^-", label="timeout")
    top.set_ylabel("rate on validation fields")
    top.set_ylim(-0.02, 1.02)
    _legend(top, "center right")
    top.grid(alpha=0.3)
    returns = np.array(state["train_returns"]) if state["train_returns"] else np.zeros((0, 2))
    if len(returns):
        window = max(1, len(returns) // 50)
        smooth = np.convolve(returns[:, 1], np.ones(window) / window, mode="valid")
        bottom.plot(returns[window - 1:, 0], smooth, label=f"training episodes ({window}-episode mean)")
    if evaluations:
        bottom.plot(steps, [e["mean_return"] for e in evaluations], "o-", label="validation")
    bottom.set_xlabel("environment steps")
    bottom.set_ylabel("episode return")
    _legend(bottom, "lower right")
    bottom.grid(alpha=0.3)
    fig.tight_layout()
    with atomic_path(run_dir / "learning_curve.png") as tmp:
        fig.savefig(tmp, format="png", dpi=110)
    plt.close(fig)


def build_vec_env(config: PPOTrainConfig, seed_offset: int):
    from stable_baselines3.common.monitor import Monitor
    from stable_baselines3.common.vec_env import DummyVecEnv, SubprocVecEnv, VecMonitor

    if config.vec_env == "vector":
        from ugv_avoid.sb3_vec_env import training_vec_env

        return VecMonitor(training_vec_env(config.env, config.observation, config.n_envs, seed_offset, config.train_fields,
                                           workers=config.vec_env_workers))

    def factory(index: int):
        return lambda: Monitor(make_env(config.env, config.observation, index, config.n_envs, seed_offset,
                                        fields=config.train_fields))

    cls = DummyVecEnv if config.vec_env == "dummy" else SubprocVecEnv
    return cls([factory(i) for i in range(config.n_envs)])


def train(config: PPOTrainConfig, run_dir: Path, resume: bool = False,
          on_evaluation: Callable[[int, dict[str, float]], None] | None = None) -> Path:
    """Train (or continue training) in `run_dir`; returns the directory of the best model.

    Args:
        on_evaluation: called with (steps, validation metrics) after every evaluation; an exception it
            raises ends the run there (tune-ppo prunes a trial this way).
    """
    import torch

    previous = torch.get_num_threads()
    torch.set_num_threads(config.torch_threads)
    try:
        return _train(config, run_dir, resume, on_evaluation)
    finally:
        torch.set_num_threads(previous)  # the caller's setting again (a test process, tune-ppo's trials)


def _train(config: PPOTrainConfig, run_dir: Path, resume: bool,
           on_evaluation: Callable[[int, dict[str, float]], None] | None) -> Path:
    from stable_baselines3.common.vec_env import VecFrameStack, VecNormalize

    latest = run_dir / "checkpoints" / "latest"
    # Training fields start at an offset set by the seed, so two seeds see different training fields.
    seed_offset = (config.seed * 7919) % config.train_fields
    venv = build_vec_env(config, seed_offset)
    normalized = VecNormalize(venv, norm_obs=True, norm_reward=False, clip_obs=10.0) if config.normalize_observations else None
    venv = normalized or venv
    if config.frame_stack > 1:
        # After the normaliser: the statistics stay those of one observation, which the controller stacks.
        venv = VecFrameStack(venv, config.frame_stack)
    # A resumed model is built exactly like a new one (which also seeds it the same way), then given the
    # checkpoint's weights, optimizer state, statistics and counters: SB3's PPO.load would unpickle code.
    model = algorithm(config.policy)(
        "MlpLstmPolicy" if config.policy == "lstm" else "MlpPolicy", venv, seed=config.seed, device="cpu", verbose=0,
        learning_rate=_linear(config.learning_rate, config.learning_rate_final),
        n_steps=config.n_steps, batch_size=config.batch_size, n_epochs=config.n_epochs, gamma=config.gamma,
        gae_lambda=config.gae_lambda, clip_range=config.clip_range, ent_coef=config.ent_coef,
        vf_coef=config.vf_coef, max_grad_norm=config.max_grad_norm, policy_kwargs=policy_kwargs(policy_meta(config)),
        tensorboard_log=str(run_dir / "tensorboard") if config.tensorboard else None,
    )
    if resume:
        state = read_checkpoint_state(latest)
        _, policy, normalizer = read_model(latest)
        model.policy.load_state_dict(policy.state_dict())
        optimizer_state = read_optimizer_state(latest)
        try:
            model.policy.optimizer.load_state_dict(optimizer_state)
        except (ValueError, KeyError, RuntimeError) as error:
            raise ValueError(f"{latest / 'optimizer.pth'}: does not fit the policy ({error})") from None
        if normalizer is not None:
            normalizer.apply_to(normalized)
        model.num_timesteps, model._n_updates = state["timesteps"], state["n_updates"]
        # Continue each env's seed schedule where the checkpoint left it (episodes in flight at the
        # checkpoint restart on the next training field).
        for env_index, resets in enumerate(state["resets"]):
            venv.env_method("set_reset_count", resets, indices=[env_index])
    else:
        state = {"evaluations": [], "train_returns": [], "best": [-1.0, -math.inf], "next_eval": config.eval_every_steps,
                 "next_checkpoint": config.checkpoint_every_steps, "wall_before": 0.0}
    state["wall_start"] = time.perf_counter()
    runner = RunCallback(run_dir, config, state, on_evaluation)
    remaining = config.total_timesteps - model.num_timesteps
    try:
        if remaining > 0:
            model.learn(total_timesteps=remaining, callback=runner.callback, reset_num_timesteps=not resume,
                        tb_log_name="ppo")
    except KeyboardInterrupt:
        runner.checkpoint(model)
        print(f"\ntrain-ppo: interrupted at {model.num_timesteps:,} steps; resume with --resume {run_dir}", file=sys.stderr)
        raise
    runner.checkpoint(model)
    save_model(model, run_dir / "final", config)
    if not (run_dir / "best").exists():
        shutil.copytree(run_dir / "final", run_dir / "best")
    wall = time.perf_counter() - state["wall_start"] + state["wall_before"]
    summary = {"timesteps": model.num_timesteps, "wall_s": wall, "steps_per_s": model.num_timesteps / wall if wall else None,
               "best_validation": state["evaluations"] and max(state["evaluations"], key=lambda e: (e["success_rate"], e["mean_return"]))}
    write_json(run_dir / "summary.json", summary)
    plot_learning_curve(run_dir, state)
    venv.close()
    return run_dir / "best"


def read_checkpoint_state(latest: Path) -> dict[str, Any]:
    """The counters of `checkpoints/latest/state.json`, checked."""
    path = latest / "state.json"
    if any((latest / name).exists() for name in LEGACY_FILES):
        raise UsageError(f"--resume: {latest} is a checkpoint of an older train-ppo (pickles, which can run code, "
                         f"are not loaded); start a new run")
    state = read_json_file(path, "train-ppo checkpoint")
    required = {"evaluations": list, "train_returns": list, "best": list, "next_eval": int, "next_checkpoint": int,
                "wall_before": (int, float), "timesteps": int, "n_updates": int, "resets": list, "config": dict}
    if not isinstance(state, dict):
        raise ValueError(f"{path}: expected a JSON object")
    for key, kind in required.items():
        if not isinstance(state.get(key), kind) or isinstance(state.get(key), bool):
            raise ValueError(f"{path}: {key}: missing or of the wrong type")
    n_envs = state["config"].get("n_envs")
    if len(state["resets"]) != n_envs or any(isinstance(r, bool) or not isinstance(r, int) or r < 0 for r in state["resets"]):
        raise ValueError(f"{path}: resets: expected one reset count >= 0 per env ({shown(n_envs)}), got {shown(state['resets'])}")
    return state


def resume_config(run_dir: Path, overrides: list[str]) -> PPOTrainConfig:
    """The config to continue `run_dir` with: the checkpoint's, plus `--set` of `RESUME_SETTABLE` keys only.

    Raises:
        UsageError: a `--set` or an edited `config.yaml` that would change what was trained.
    """
    latest = run_dir / "checkpoints" / "latest"
    if not (latest / "state.json").exists():
        raise UsageError(f"--resume {run_dir}: no checkpoint found in {latest}")
    trained = from_dict(PPOTrainConfig, read_checkpoint_state(latest)["config"])
    written = load_config(PPOTrainConfig, run_dir / "config.yaml")
    _refuse_changes(trained, written, f"{run_dir / 'config.yaml'} was edited since the checkpoint")
    try:
        config = from_dict(PPOTrainConfig, apply_overrides(to_dict(trained), overrides))
    except ConfigError as error:
        raise ConfigError(f"--resume {run_dir}: {error}") from None
    _refuse_changes(trained, config, "--resume continues the run that was trained; --set")
    return config


def _refuse_changes(trained: PPOTrainConfig, new: PPOTrainConfig, what: str) -> None:
    old_values, new_values = to_dict(trained), to_dict(new)
    changed = [key for key in old_values if key not in RESUME_SETTABLE and old_values[key] != new_values[key]]
    if changed:
        key = changed[0]
        raise UsageError(f"{what} cannot change {key} ({shown(old_values[key])} -> {shown(new_values[key])}): it changes "
                         f"what is trained (only {', '.join(RESUME_SETTABLE)} can); start a new run instead")


def main(argv: list[str] | None = None) -> int:
    parser = training_parser("train-ppo", "Train the PPO baseline on UGVAvoid-v0 random fields.", DEFAULT_CONFIG,
                             "--set total_timesteps=500000 or --set env.reward.clearance=-1",
                             "continue the run in DIR from its latest checkpoint, with its own config (--set may "
                             f"only change {', '.join(RESUME_SETTABLE)})")

    def body() -> int:
        args = parser.parse_args(argv)
        if args.resume:
            run_dir = Path(args.resume)
            if args.env_config:
                raise UsageError("--resume continues a run with its own env settings; --env-config cannot change them")
            config = resume_config(run_dir, args.overrides)
        else:
            config = load_config(PPOTrainConfig, args.config, args.overrides, args.env_config)
            run_dir = new_run_dir(args.out, "ppo")
            write_yaml(run_dir / "config.yaml", to_dict(config))
        print(f"train-ppo: run directory {run_dir}", file=sys.stderr)
        best = train(config, run_dir, resume=bool(args.resume))
        summary = json.loads((run_dir / "summary.json").read_text())
        print(f"train-ppo: {summary['timesteps']:,} steps in {summary['wall_s']:.0f} s "
              f"({summary['steps_per_s']:.0f} steps/s); best model: {best}")
        return 0

    return run_cli("train-ppo", body)


if __name__ == "__main__":
    raise SystemExit(main())
