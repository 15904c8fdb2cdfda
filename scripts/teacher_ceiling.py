#!/usr/bin/env python
"""The ceiling of this sensor suite: the sensed-map teacher's success on validation fields, and why it fails.

    python scripts/teacher_ceiling.py [--fields 200] [--sensors realistic,ideal] [--pose true,odometry]
                                      [--scenario random|paper] [--set key=value ...] [--workers 2]

For each (sensors, pose source) it drives `SensedExpertController` on `seeds.VALIDATION[0:fields]` (random
fields, or with `--scenario paper` the paper field with those seeds as its sensor-noise seeds) and prints
success / collision / timeout, the median heading changes per episode (|TG| > 10 deg), the share of steps
whose smallest sensed distance exceeds 10 cm, the mean SPL (the benchmark's: success x shortest route / path
length), and the failure causes:

- collision, *sensed*: the body touched an obstacle within 5 cm of a point already in the teacher's map
  (the planner or its safety filter let it come too close to something it knew);
- collision, *unsensed*: nothing within 5 cm had been sensed (a gap between the beams, an echo lost on an
  oblique surface); the bearing of the contact point from the centre, relative to the heading, is listed;
- timeout: the time limit ran out (the route kept changing, or the robot kept turning in place).

`--set` overrides `SensedExpertConfig` fields (e.g. `--set arc_half_angle_deg=7.5`); `--observation memory`
runs the env with the obstacle memory, which is what a coached teacher (`--set coach_margin_m=0.3`) reads
as the learner's inputs.
"""

from __future__ import annotations

import argparse
import math
import multiprocessing
import sys
import time

import numpy as np
import shapely

from ugv_avoid import seeds
from ugv_avoid.benchmark.runner import reference_path_m, spl
from ugv_avoid.evaluation import make_env, run_episode

SENSED_WITHIN_M = 0.05


def _contact(env, sensed_points: np.ndarray) -> tuple[str, float]:
    """Cause ("sensed" / "unsensed") and bearing [deg, negative = left] of the contact point at a collision."""
    inner = env.unwrapped
    pose = inner.world.pose
    body = shapely.Polygon(inner.body.corners(pose.x, pose.y, pose.heading))
    obstacles = [shapely.Polygon(o.vertices) if hasattr(o, "vertices") else shapely.Point(o.center).buffer(o.radius, 64)
                 for o in inner.layout.obstacles]
    field = shapely.box(0, 0, inner.layout.width, inner.layout.height).exterior
    nearest = min(obstacles + [field], key=body.distance)
    point = np.array(shapely.get_coordinates(shapely.shortest_line(nearest, body))[0])
    bearing = -math.degrees(math.atan2(point[1] - pose.y, point[0] - pose.x) - pose.heading)
    bearing = (bearing + 180.0) % 360.0 - 180.0
    if nearest is field:
        return "wall", bearing
    near = len(sensed_points) and np.min(np.hypot(*(sensed_points - point).T)) <= SENSED_WITHIN_M
    return ("sensed" if near else "unsensed"), bearing


def run_fields(job: tuple[str, str, str, str, dict, list[int]]) -> list[dict]:
    from ugv_gym.sensed_expert import SensedExpertController

    scenario, sensors, pose_source, observation, overrides, field_seeds = job
    env = make_env({"scenario": scenario, "sensors": sensors, "observation": observation})
    teacher = SensedExpertController(env, pose_source=pose_source, **overrides)
    rows = []
    for seed in field_seeds:
        result = run_episode(env, teacher, seed=seed)
        inner = env.unwrapped
        shortest = reference_path_m(inner.layout, inner.body, inner.config.goal_radius_m)
        row = {"seed": seed, "outcome": result.outcome, "heading_changes": result.heading_changes,
               "sensed_above_10cm": result.fraction_sensed_above_10cm, "steps": result.steps,
               "spl": spl(result.outcome == "success", result.path_length_m, shortest)}
        if result.outcome == "collision":
            row["cause"], row["bearing_deg"] = _contact(env, teacher.map.points)
        rows.append(row)
    env.close()
    return rows


def _value(text: str):
    try:
        return float(text)
    except ValueError:
        return text


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fields", type=int, default=200, help="validation fields per setting (default 200)")
    parser.add_argument("--sensors", default="realistic,ideal", help="comma-separated sensor modes (default realistic,ideal)")
    parser.add_argument("--pose", default="true", help="comma-separated pose sources: true, odometry (default true)")
    parser.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                        help="a SensedExpertConfig field (repeatable)")
    parser.add_argument("--observation", default="standard", help="the env's observation: standard or memory (default standard)")
    parser.add_argument("--scenario", choices=("random", "paper"), default="random",
                        help="random fields, or the paper field with each seed as its noise seed (default random)")
    parser.add_argument("--offset", type=int, default=0, help="first validation field (default 0)")
    parser.add_argument("--workers", type=int, default=1, help="processes (default 1)")
    args = parser.parse_args(argv)
    overrides = {}
    for item in args.overrides:
        key, sep, value = item.partition("=")
        if not sep:
            parser.error(f"--set {item!r}: expected KEY=VALUE")
        overrides[key] = _value(value)
    field_seeds = seeds.take(seeds.VALIDATION, args.fields, args.offset)
    for sensors in args.sensors.split(","):
        for pose_source in args.pose.split(","):
            start = time.perf_counter()
            chunks = [field_seeds[i::args.workers] for i in range(args.workers)]
            jobs = [(args.scenario, sensors, pose_source, args.observation, overrides, chunk) for chunk in chunks if chunk]
            if args.workers > 1:
                with multiprocessing.get_context("spawn").Pool(args.workers) as pool:
                    rows = [row for part in pool.map(run_fields, jobs) for row in part]
            else:
                rows = run_fields(jobs[0])
            count = len(rows)
            outcomes = {o: sum(r["outcome"] == o for r in rows) for o in ("success", "collision", "timeout")}
            causes = {}
            for r in rows:
                if r["outcome"] == "collision":
                    causes.setdefault(r["cause"], []).append(f"{r['seed']}@{r['bearing_deg']:+.0f}deg")
            episodes = "fields" if args.scenario == "random" else "noise seeds"
            print(f"{args.scenario} sensors={sensors} pose={pose_source} {overrides or ''}: {count} {episodes}, "
                  f"success {outcomes['success'] / count:.1%}, collision {outcomes['collision'] / count:.1%}, "
                  f"timeout {outcomes['timeout'] / count:.1%}; heading changes median "
                  f"{np.median([r['heading_changes'] for r in rows]):.0f}; sensed > 10 cm "
                  f"{np.mean([r['sensed_above_10cm'] for r in rows]):.1%}; SPL {np.nanmean([r['spl'] for r in rows]):.3f}; "
                  f"{time.perf_counter() - start:.0f} s")
            for cause, where in sorted(causes.items()):
                print(f"  collisions, {cause}: {len(where)}: {' '.join(where)}")
            timeouts = [str(r["seed"]) for r in rows if r["outcome"] == "timeout"]
            if timeouts:
                print(f"  timeouts: {' '.join(timeouts)}")
            sys.stdout.flush()
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
