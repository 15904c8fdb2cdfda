"""One evaluation loop for every controller: run seeded episodes, measure them the same way.

A controller is anything with the stable-baselines3 call
`predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)`.
"""

from __future__ import annotations

import dataclasses
import math
import time
from dataclasses import asdict, dataclass, field
from typing import Any, Callable, Iterable, Mapping, Protocol

import numpy as np

from ugv_gym.env_config import OBSERVATIONS, EnvConfig

OUTCOMES = ("success", "collision", "timeout")


class Controller(Protocol):
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]: ...


@dataclass
class EpisodeResult:
    """Metrics of one episode (lengths in metres, angles in degrees, times in seconds unless named).

    Attributes:
        outcome: "success" (goal reached), "collision" or "timeout" (time limit).
        steps: control steps taken.
        time_s: simulated time.
        path_length_m: distance the body centre travelled.
        min_clearance_m: smallest exact body-to-obstacle distance over the episode (true geometry).
        fraction_sensed_above_10cm: share of steps whose smallest sensed distance exceeds 10 cm (the paper's
            Fig. 10 criterion).
        heading_changes: steps whose |TG| exceeds the threshold: the paper compares "the number of movement
            direction changes" (section 5.2); the threshold is the project's.
        total_abs_steering_deg: sum of |TG| over the episode.
        median_latency_us: median wall time of one `predict` call [us].
        episode_return: sum of rewards.
        trace: per-step arrays when recorded: pose (n+1, 3) [x m, y m, heading deg], sensed (n+1, 5) [cm,
            the observation's distances], action (n,) [TG deg], clearance (n+1,) [m].
    """

    controller: str
    scenario: str
    seed: int | None
    outcome: str
    steps: int
    time_s: float
    path_length_m: float
    min_clearance_m: float
    fraction_sensed_above_10cm: float
    heading_changes: int
    total_abs_steering_deg: float
    median_latency_us: float
    episode_return: float
    trace: dict[str, np.ndarray] | None = field(default=None, repr=False)

    def row(self) -> dict[str, Any]:
        """The scalar metrics as a flat dict (a CSV row)."""
        row = asdict(self)
        row.pop("trace")
        return row


def check_action_scale(controller, max_turn_deg: float, name: str = "") -> None:
    """Refuse a controller whose actions are scaled for another `max_turn_deg` than the env's.

    The env reads action a as the deflection a x `max_turn_deg`; a controller built for another scale would have
    every command silently scaled (an FNN made for 80 deg in a 60 deg env turns 0.75 times as far).

    Raises:
        ValueError: the two differ, naming both.
    """
    own = getattr(controller, "max_turn_deg", None)
    if own is not None and float(own) != float(max_turn_deg):
        label = f"controller {name!r}" if name else type(controller).__name__
        raise ValueError(f"{label} scales its actions for max_turn_deg={float(own):g} deg, but the env has "
                         f"max_turn_deg={float(max_turn_deg):g} deg (every command would be scaled by "
                         f"{float(max_turn_deg) / float(own):.3g}); run it in an env with max_turn_deg={float(own):g}")


def run_episode(env, controller: Controller, seed: int | None = None, options: dict | None = None,
                name: str = "", record_trace: bool = False, heading_change_threshold_deg: float = 10.0,
                after_step: Callable[[], None] | None = None) -> EpisodeResult:
    """Run one episode of `controller` on `env` and measure it.

    Args:
        env: a `gym.make("UGVAvoid-v0", ...)` env (with its time limit).
        controller: the policy; called once per step with the observation.
        seed: `reset(seed=...)`; for random fields this picks the field.
        options: `reset(options=...)`, e.g. {"layout": ...}.
        name: controller label stored in the result.
        record_trace: keep per-step pose, sensed distances, actions and clearance.
        heading_change_threshold_deg: |TG| above which a step counts as a heading change.
        after_step: called after the reset and after every step (e.g. to keep a rendered frame).
    """
    check_action_scale(controller, env.unwrapped.config.max_turn_deg, name)
    obs, info = env.reset(seed=seed, options=options)
    if after_step is not None:
        after_step()
    poses, sensed, actions, clearances = [info["pose"]], [obs[:5].copy()], [], [info["clearance_m"]]
    latencies_ns = []
    state, episode_start = None, True
    total_reward = 0.0
    terminated = truncated = False
    while not (terminated or truncated):
        start = time.perf_counter_ns()
        action, state = controller.predict(obs, state=state, episode_start=np.array([episode_start]), deterministic=True)
        latencies_ns.append(time.perf_counter_ns() - start)
        episode_start = False
        obs, reward, terminated, truncated, info = env.step(action)
        if after_step is not None:
            after_step()
        total_reward += float(reward)
        actions.append(info["deflection_deg"])
        poses.append(info["pose"])
        sensed.append(obs[:5].copy())
        clearances.append(info["clearance_m"])
    return episode_result(name, info["scenario"], seed, poses, sensed, actions, clearances, latencies_ns, total_reward,
                          info, record_trace, heading_change_threshold_deg)


def episode_result(name: str, scenario: str, seed: int | None, poses: list, sensed: list, actions: list, clearances: list,
                   latencies_ns: list, total_reward: float, last_info: dict, record_trace: bool,
                   heading_change_threshold_deg: float) -> EpisodeResult:
    """The metrics of one finished episode from its per-step records (the one definition `run_episode` and the
    vector env's `ugv_avoid.batch_evaluation.run_batch` share).

    Args:
        poses, sensed, clearances: per observation (n + 1): pose [x m, y m, heading deg], the observation's
            distances [cm], clearance [m]; actions: per step (n): TG [deg]; latencies_ns: per `predict` call.
        last_info: the last step's info (`reached_goal`, `collision`, `contacts`, `time_s`, `path_length_m`).
    """
    if last_info["reached_goal"]:
        outcome = "success"
    elif last_info["collision"] or last_info["contacts"]:
        outcome = "collision"
    else:
        outcome = "timeout"
    sensed_arr = np.array(sensed)
    actions_arr = np.array(actions)
    trace = None
    if record_trace:
        trace = {"pose": np.array(poses), "sensed": sensed_arr, "action": actions_arr, "clearance": np.array(clearances)}
    return EpisodeResult(
        controller=name,
        scenario=scenario,
        seed=seed,
        outcome=outcome,
        steps=len(actions),
        time_s=float(last_info["time_s"]),
        path_length_m=float(last_info["path_length_m"]),
        min_clearance_m=float(min(clearances)),
        # The observation seen before each decision (the paper measures before every advance).
        fraction_sensed_above_10cm=float(np.mean(sensed_arr[:-1].min(axis=1) > 10.0)) if len(actions) else 1.0,
        heading_changes=int(np.sum(np.abs(actions_arr) > heading_change_threshold_deg)),
        total_abs_steering_deg=float(np.abs(actions_arr).sum()),
        median_latency_us=float(np.median(latencies_ns) / 1e3) if latencies_ns else math.nan,
        episode_return=total_reward,
        trace=trace,
    )


def make_env(env: EnvConfig | Mapping[str, Any] | None = None, **overrides: Any):
    """UGVAvoid-v0 for `env` (registering it first, e.g. in a worker process).

    Args:
        env: an `EnvConfig`, used as it is (a training config parses its env once), or a mapping of EnvConfig
            fields (None: the defaults).
        overrides: EnvConfig fields replacing `env`'s (e.g. ``scenario="random"``).
    """
    import gymnasium as gym

    import ugv_gym  # noqa: F401  (registers the env)

    if isinstance(env, EnvConfig):
        return gym.make("UGVAvoid-v0", config=dataclasses.replace(env, **overrides) if overrides else env)
    return gym.make("UGVAvoid-v0", **{**(env or {}), **overrides})


def run_episodes(env, controller: Controller, field_seeds: Iterable[int], name: str = "") -> list[EpisodeResult]:
    """One episode of `controller` per seed on `env`."""
    return [run_episode(env, controller, seed=seed, name=name) for seed in field_seeds]


def observation_of(controller: Any) -> str:
    """The env observation a controller reads: "memory" for one trained on the obstacle memory, "route" for
    one on the memory and the route bearing, else "standard". A controller says so by `env_observation` (a PPO
    model: the env it was trained in) or by `observation` (the FNNs)."""
    declared = getattr(controller, "env_observation", None) or getattr(controller, "observation", "standard")
    return declared if declared in OBSERVATIONS else "standard"


def batched_episodes(context: tuple[Controller, EnvConfig | Mapping[str, Any], int], field_seeds: Iterable[int]) -> list[EpisodeResult]:
    """The fields `field_seeds` of `context = (controller, env, robots)`, `robots` at a time on the vector env of
    `env` (`ugv_avoid.batch_evaluation.run_batch`), with the observation the controller reads (a parallel job).
    An episode's result depends on its seed only, not on the robots beside it."""
    from ugv_avoid.batch_evaluation import run_batch  # it builds on this module

    controller, env_settings, robots = context
    return run_batch(controller, [(seed, None) for seed in field_seeds], env_settings, robots=robots)


def closed_loop(controller: Controller, field_seeds: Iterable[int], env: EnvConfig | Mapping[str, Any],
                executor=None, robots: int = 64) -> dict[str, float]:
    """Success / collision / timeout rates, median heading changes and share of steps sensed > 10 cm of
    `controller` (with the batched `predict`) on the given fields (`summarize`), run on the vector env of `env`
    with the observation the controller reads (`batched_episodes`).

    Args:
        executor: a `ugv_avoid.parallel.Executor` to run the fields on (one job per field); the rates are the
            same as in this process, since every episode is fixed by its seed.
        robots: robots stepped at once in this process (only the speed depends on it).
    """
    field_seeds = list(field_seeds)
    if executor is None or executor.backend.in_process:
        return summarize(batched_episodes((controller, env, robots), field_seeds))
    chunks = executor.map(batched_episodes, [[seed] for seed in field_seeds], (controller, env, 1))
    return summarize(result for chunk in chunks for result in chunk)


def summarize(results: Iterable[EpisodeResult]) -> dict[str, float]:
    """Success / collision / timeout rates of a batch of episodes, the count, the median heading changes per
    episode and the mean share of steps whose smallest sensed distance exceeds 10 cm."""
    results = list(results)
    count = len(results)
    rates = {f"{o}_rate": (sum(r.outcome == o for r in results) / count if count else math.nan) for o in OUTCOMES}
    smoothness = {"median_heading_changes": float(np.median([r.heading_changes for r in results])) if count else math.nan,
                  "sensed_above_10cm": float(np.mean([r.fraction_sensed_above_10cm for r in results])) if count else math.nan}
    return {"episodes": count, **rates, **smoothness}


def wilson_interval(successes: int, trials: int, z: float = 1.959964) -> tuple[float, float]:
    """95% Wilson score interval for a binomial rate (well behaved at 0% and 100%)."""
    if trials == 0:
        return (math.nan, math.nan)
    p = successes / trials
    denominator = 1 + z * z / trials
    centre = (p + z * z / (2 * trials)) / denominator
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / denominator
    return (max(0.0, centre - half), min(1.0, centre + half))
