#!/usr/bin/env python
"""The sensed-map teacher's decision time, and a digest of its decisions to compare code versions by.

    python scripts/bench_teacher.py [--fields 40] [--offset 0] [--rounds 3]

Drives `SensedExpertController` (the `expert-sensed` controller and train-fnn's teacher) on
`seeds.VALIDATION[offset:offset+fields]`, realistic sensors, in the single env, twice per round: plain (as the
benchmark runs it) and with every candidate TG scored (`score_candidates=True`, as train-fnn labels its rows).
The two modes alternate within each round, so load from other processes falls on both alike. Prints, per mode,
the median and mean time of one decision (`predict`, the readings' map update included) over all decisions of
each round, a SHA-256 digest of every action and, when scored, one of every candidate's cost and flags: two
code versions that decide alike print the same digests, whatever the machine's speed, and scoring does not
change a decision (the two modes' action digests are equal). Asserts nothing.
"""

from __future__ import annotations

import argparse
import hashlib
import os
import statistics
import time

import numpy as np

from ugv_avoid import seeds
from ugv_avoid.evaluation import make_env
from ugv_gym.sensed_expert import SensedExpertController


def drive(fields: list[int], score: bool) -> tuple[list[float], str, str]:
    """(seconds per decision, digest of every action, digest of every candidate score or "-") of the teacher
    over `fields`."""
    env = make_env({"scenario": "random"})
    teacher = SensedExpertController(env, score_candidates=score)
    actions, scored, spent = hashlib.sha256(), hashlib.sha256(), []
    for seed in fields:
        observation, _ = env.reset(seed=seed)
        start, done = True, False
        while not done:
            began = time.perf_counter()
            action, _ = teacher.predict(observation, episode_start=start)
            spent.append(time.perf_counter() - began)
            actions.update(action.tobytes())
            if score:
                scores = teacher.candidate_scores()
                for values in (scores.cost_to_go_m, scores.clear_with_margin, scores.clear):
                    scored.update(np.ascontiguousarray(values).tobytes())
            observation, _, terminated, truncated, _ = env.step(action)
            start, done = False, terminated or truncated
    return spent, actions.hexdigest()[:16], scored.hexdigest()[:16] if score else "-"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fields", type=int, default=40, help="validation fields per mode and round (default 40)")
    parser.add_argument("--offset", type=int, default=0, help="first validation seed index (default 0)")
    parser.add_argument("--rounds", type=int, default=3, help="alternating rounds of the two modes (default 3)")
    args = parser.parse_args(argv)
    if args.fields < 1 or args.rounds < 1:
        parser.error("--fields and --rounds must be >= 1")
    fields = seeds.take(seeds.VALIDATION, args.fields, args.offset)
    drive(fields[:1], True)  # compiled kernels load on the first call
    print(f"sensed-map teacher, seeds.VALIDATION[{args.offset}:{args.offset + args.fields}], realistic sensors, "
          f"single env; load average before: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    print(f"{'round':>5}  {'mode':<8} {'decisions':>9}  {'median us':>9}  {'mean us':>8}  {'actions':<16}  scores")
    for round_index in range(args.rounds):
        for score in (False, True):
            spent, actions, scores = drive(fields, score)
            print(f"{round_index + 1:>5}  {'scored' if score else 'plain':<8} {len(spent):>9,}  "
                  f"{statistics.median(spent) * 1e6:>9.1f}  {statistics.fmean(spent) * 1e6:>8.1f}  {actions}  {scores}",
                  flush=True)
    print(f"load average after: {' '.join(f'{v:.2f}' for v in os.getloadavg())}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
