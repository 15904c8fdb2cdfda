#!/usr/bin/env python
"""Fusion accuracy and sensor cost: RMSE and worst error of the fused front distance against the truth, and
env steps/s with realistic against ideal sensors, in one run.

    python scripts/bench_fusion.py [--trials 8] [--steps 10] [--env-steps 4000] [--seed 0]

The front sensor group looks at a flat wall at axis distances 5-150 cm (drawn uniformly within each 5 cm
cell per episode) and incidence angles
0-30 deg (the angle between the beam and the wall's normal). Each trial is one episode of the realistic
suite (fresh temperature, calibration and compass bias), standing still for `--steps` control steps of
k = samples_per_step samples each, with faults off and with the `mild` and `harsh` presets. Estimators:

- ultrasonic alone, infrared alone: the adaptive fusion with the other sensor masked out (so each single
  sensor gets the same robust treatment: validity, outlier rejection, hold / far rule);
- paper: Eqs. 2-7 literally (`fusion="paper"`), on the same readings;
- adaptive: the default (`fusion="adaptive"`).

Errors are in cm against the axis distance; a group without a reading reads far (400 cm), which counts
at its full error. Targets: adaptive RMSE at least 2x lower than paper overall, and never more than 10 %
above the better single sensor in any distance bin; realistic sensors at most 2x the ideal step cost.
Prints figures; asserts nothing (exit code 0 either way).
"""

from __future__ import annotations

import argparse
import math
import time

import gymnasium as gym
import numpy as np

import ugv_gym  # noqa: F401  (registers the env)
from ugv_gym.faults import resolve_faults
from ugv_gym.fusion import AdaptiveFusion, PaperFusion
from ugv_gym.geometry import Rectangle, RobotBody
from ugv_gym.layout import Layout, StartPose
from ugv_gym.sensors import RealisticSensors, measure_in_world
from ugv_gym.world import World

DISTANCES_CM = np.arange(5.0, 150.0, 5.0)  # start of each 5 cm cell; each episode draws its distance within it
ANGLES_DEG = (0.0, 10.0, 20.0, 30.0)
BIN_EDGES_CM = (5.0, 10.0, 20.0, 40.0, 60.0, 80.0, 100.0, 150.0)
METHODS = ("ultrasonic", "infrared", "paper", "adaptive")
FRONT = 2  # group index of d3
POSE = (1.0, 3.0, 0.0)


def wall_world(body: RobotBody, distance_cm: float, incidence_deg: float) -> World:
    """The robot at POSE facing +x and a 3 m wall whose face crosses the front beam at `distance_cm`, its
    normal `incidence_deg` away from the beam. Built directly (no layout checks: at a few cm the tilted
    wall may touch the body's corner, which does not matter to the front sensor)."""
    x, y, _ = POSE
    hit = (x + body.length_m / 2 + distance_cm / 100.0, y)
    a = math.radians(incidence_deg)
    thickness = 0.1
    center = (hit[0] + math.cos(a) * thickness / 2, hit[1] - math.sin(a) * thickness / 2)
    wall = Rectangle(center, (3.0, thickness), 90.0 - incidence_deg)
    layout = Layout(6.0, 6.0, StartPose(x, y, 0.0), (5.5, 5.5), (wall,), name="bench-wall")
    return World(layout, body)


def run_cells(faults: str, trials: int, steps: int, seed: int) -> dict[str, np.ndarray]:
    """Errors [cm] of each method: arrays shaped (distances, angles, trials * steps)."""
    body = RobotBody(0.28, 0.26)
    suite = RealisticSensors(body, faults=resolve_faults(faults))
    models = (suite.ultrasonic.fusion_model(), suite.infrared.fusion_model())
    far = suite.config.ultrasonic.max_range_cm
    single = {name: AdaptiveFusion(models, suite.fusion.config, far_cm=far) for name in ("ultrasonic", "infrared")}
    paper = PaperFusion(far_cm=far)
    errors = {m: np.zeros((len(DISTANCES_CM), len(ANGLES_DEG), trials * steps)) for m in METHODS}
    no_reading = {m: np.zeros_like(errors[m], dtype=bool) for m in METHODS}
    rng = np.random.default_rng(seed)
    for i, cell in enumerate(DISTANCES_CM):
        for j, angle in enumerate(ANGLES_DEG):
            for trial in range(trials):
                # Uniform within the cell, so that no result hangs on a distance at a sensor's range limit.
                world = wall_world(body, float(cell + 5.0 * rng.random()), angle)
                pose = world.pose
                suite.reset([rng])
                for estimator in single.values():
                    estimator.reset()
                for step in range(steps):
                    measurement = measure_in_world(suite, world, pose, rng)
                    truth = measurement.true_distances_m[FRONT] * 100.0
                    readings, valid = measurement.details["range_readings_cm"], measurement.details["range_valid"]
                    results = {"adaptive": (measurement.distances_cm, measurement.details["fusion_no_reading"]),
                               "paper": _value(paper.fuse(readings[None]))}
                    for column, name in enumerate(("ultrasonic", "infrared")):
                        masked = valid.copy()
                        masked[:, 1 - column] = False
                        results[name] = _value(single[name].fuse(readings[None], masked[None]))
                    for name, (values, missing) in results.items():
                        errors[name][i, j, trial * steps + step] = values[FRONT] - truth
                        no_reading[name][i, j, trial * steps + step] = missing[FRONT]
    return errors, no_reading


def _value(result):
    """One robot's fused distances and no-reading flags (the fusions here serve a batch of one)."""
    return result.distance_cm[0], result.no_reading[0]


def rmse(values: np.ndarray) -> float:
    return float(np.sqrt(np.mean(values**2)))


def report(faults: str, errors: dict[str, np.ndarray], no_reading: dict[str, np.ndarray]) -> dict[str, float]:
    """Print one preset's tables; return the figures the targets are judged on."""
    print(f"\n== faults={faults}: RMSE [cm] by distance bin (all incidence angles) ==")
    header = f"{'bin [cm]':<12}" + "".join(f"{m:>12}" for m in METHODS) + f"{'adaptive/best single':>22}"
    print(header)
    worst_ratio = 0.0
    for low, high in zip(BIN_EDGES_CM[:-1], BIN_EDGES_CM[1:]):
        rows = (DISTANCES_CM >= low) & (DISTANCES_CM < high)
        values = {m: rmse(errors[m][rows]) for m in METHODS}
        ratio = values["adaptive"] / min(values["ultrasonic"], values["infrared"])
        worst_ratio = max(worst_ratio, ratio)
        print(f"{f'{low:.0f}-{min(high, 150):.0f}':<12}" + "".join(f"{values[m]:>12.2f}" for m in METHODS) + f"{ratio:>22.2f}")
    overall = {m: rmse(errors[m]) for m in METHODS}
    print(f"{'all 5-150':<12}" + "".join(f"{overall[m]:>12.2f}" for m in METHODS))
    print(f"{'worst |err|':<12}" + "".join(f"{np.max(np.abs(errors[m])):>12.1f}" for m in METHODS))
    print(f"{'no reading':<12}" + "".join(f"{100 * no_reading[m].mean():>11.1f}%" for m in METHODS))
    print("RMSE [cm] by incidence angle (all distances):")
    for j, angle in enumerate(ANGLES_DEG):
        print(f"{f'{angle:.0f} deg':<12}" + "".join(f"{rmse(errors[m][:, j]):>12.2f}" for m in METHODS))
    ratio = overall["paper"] / overall["adaptive"]
    print(f"paper / adaptive RMSE: {ratio:.2f} (target >= 2); adaptive / better single sensor, worst bin: "
          f"{worst_ratio:.2f} (target <= 1.10)")
    return {"paper_over_adaptive": ratio, "worst_bin_ratio": worst_ratio}


def steps_per_second(sensors: str, steps: int, seed: int) -> float:
    env = gym.make("UGVAvoid-v0", scenario="random", sensors=sensors).unwrapped
    rng = np.random.default_rng(seed)
    actions = rng.uniform(-1, 1, (steps, 1)).astype(np.float32)
    env.reset(seed=seed)
    spent = 0.0
    for action in actions:
        start = time.perf_counter()
        _, _, terminated, truncated, _ = env.step(action)
        spent += time.perf_counter() - start
        if terminated or truncated:
            env.reset()
    return steps / spent


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--trials", type=int, default=8, help="episodes per (distance, angle) cell (default 8)")
    parser.add_argument("--steps", type=int, default=10, help="control steps per episode (default 10)")
    parser.add_argument("--env-steps", type=int, default=4000, help="random-action env steps per timing (default 4000)")
    parser.add_argument("--seed", type=int, default=0)
    parser.add_argument("--faults", nargs="+", default=["none", "mild", "harsh"], help="fault presets (default none mild harsh)")
    args = parser.parse_args(argv)
    if args.trials < 1 or args.steps < 1 or args.env_steps < 1:
        parser.error("--trials, --steps and --env-steps must be >= 1")

    print(f"Fusion benchmark: front group, flat wall at {DISTANCES_CM[0]:.0f}-{DISTANCES_CM[-1] + 5:.0f} cm, incidence "
          f"{', '.join(f'{a:.0f}' for a in ANGLES_DEG)} deg, {args.trials} episodes x {args.steps} steps per cell, "
          f"k = 5 samples per step")
    summary = {}
    for faults in args.faults:
        errors, no_reading = run_cells(faults, args.trials, args.steps, args.seed)
        summary[faults] = report(faults, errors, no_reading)

    # Interleave the two timings twice and keep each one's best: other processes share these cores.
    timings = {"ideal": [], "realistic": []}
    for _ in range(2):
        for sensors in timings:
            timings[sensors].append(steps_per_second(sensors, args.env_steps, args.seed))
    ideal, realistic = max(timings["ideal"]), max(timings["realistic"])
    print(f"\n== env cost (scenario=random, {args.env_steps} random-action steps, unwrapped, best of 2) ==")
    print(f"ideal sensors:     {ideal:>8,.0f} steps/s  {1e6 / ideal:>7.1f} us/step")
    print(f"realistic sensors: {realistic:>8,.0f} steps/s  {1e6 / realistic:>7.1f} us/step  ({ideal / realistic:.2f}x ideal; target <= 2)")
    print("\nsummary: " + "; ".join(f"{name}: paper/adaptive {s['paper_over_adaptive']:.2f}, worst bin {s['worst_bin_ratio']:.2f}"
                                     for name, s in summary.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
