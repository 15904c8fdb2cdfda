"""The `ugv-benchmark` command line: flags -> a checked plan -> the run -> the outputs."""

from __future__ import annotations

import argparse
import os
import sys

from ugv_avoid import seeds
from ugv_avoid.benchmark.api import EpisodesFailed, run_benchmark
from ugv_avoid.benchmark.plan import (BASELINE_FAULTS, DEFAULT_EPISODES, DEFAULT_SCENARIOS, FAULT_SWEEP, FULL_RANDOM_FIELDS,
                                      HEADING_GROUP, PROG)
from ugv_avoid.benchmark.report import summary_markdown
from ugv_avoid.cli import OneLineParser, UsageError, add_backend_flags, add_config_arguments, load_env_settings, run_cli
from ugv_avoid.controllers import NAMES, WITH_RULES
from ugv_gym.faults import fault_presets


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog=PROG,
        description="Benchmark the obstacle-avoidance controllers on the same held-out seeded scenarios and write "
                    "results.csv, traces.npz, summary.json/.md and the paper's figures (Figs. 7-10).",
    )
    parser.add_argument("--controllers", metavar="SPECS",
                        help=f"comma list of {', '.join(NAMES)}, fnn:PATH (an FNN checkpoint), ppo:PATH (a train-ppo run or "
                             "model directory), sb3:PATH (any stable-baselines3 / sb3-contrib model zip) or module:attr (your "
                             f"own controller object or factory f(env)); {', '.join(WITH_RULES)} take @RULES (a rule base "
                             "for the 145 rules the paper does not print: nearest_free, right_tie, free_side, expert_fit, or "
                             "a rule CSV); any item may be LABEL=SPEC. Default: all built-in ones; a shipped model that is "
                             "missing is then skipped with a note")
    parser.add_argument("--scenarios", metavar="SPECS", default=None,
                        help="comma list of 'paper' (the hand-placed nine-obstacle field), 'random:N' (the first N held-out "
                             "random fields), 'paper-random:N' (N held-out fields drawn as the paper describes its field: "
                             f"nine obstacles of three shapes at random, start lower left, goal upper right), '{HEADING_GROUP}' "
                             "(the paper's real-robot run: the paper field, holding a 90 deg heading to the far side), layout "
                             f"files (.yaml/.yml/.json) or directories of them. Default: {DEFAULT_SCENARIOS}")
    parser.add_argument("--faults", metavar="SPECS", default=None,
                        help=f"robustness run: comma list of fault presets ({', '.join(fault_presets())}) or fault YAML files, "
                             f"in order of severity, or 'sweep' (= {','.join(FAULT_SWEEP)}); '{BASELINE_FAULTS}' is added first "
                             "as the baseline. Every scenario runs under each. Default: no faults")
    parser.add_argument("--episodes", type=int, default=DEFAULT_EPISODES, metavar="N",
                        help="episodes per fixed scenario (paper, layout files), each with its own sensor-noise seed; random "
                             f"fields run one episode each (default: {DEFAULT_EPISODES})")
    parser.add_argument("--seed", type=int, default=0, metavar="N",
                        help=f"offset into the held-out test seeds: episode k uses seed {seeds.TEST.start:,} + N + k (default: 0)")
    add_backend_flags(parser, "episodes", f"every core this process may use, {usable_cores()} here; the results are "
                                          "those of 1, which runs everything in this process")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output folder: new or empty (a non-empty one is refused unless --force), locked while the "
                             "run writes. Default: a new runs/benchmark-<timestamp>")
    parser.add_argument("--force", action="store_true",
                        help="reuse a non-empty --out: first delete the earlier run's outputs there (a folder holding "
                             "anything the benchmark does not write is still refused)")
    parser.add_argument("--full", action="store_true",
                        help=f"the full benchmark: {FULL_RANDOM_FIELDS} random fields (replaces random:N, or adds it)")
    parser.add_argument("--tensorboard", action="store_true",
                        help="also write the summary as TensorBoard scalars into DIR/tensorboard (needs the tensorboard extra)")
    add_config_arguments(parser, "the env config of every episode (scenario and faults come from --scenarios and "
                                 "--faults; paper_conditions = the paper's simulation: circle body, ideal sensors, "
                                 "paper fusion)", "default", "sensors=ideal, env.body=circle or "
                                 "sensor_models.infrared.noise_sd_v=0.02; every results row records the settings it ran "
                                 "with", aliases=("--env-config",))
    return parser


def usable_cores() -> int:
    """The CPU cores this process may run on (its affinity, which a container or `taskset` narrows), at least 1."""
    if hasattr(os, "sched_getaffinity"):
        return max(1, len(os.sched_getaffinity(0)))
    return max(1, os.cpu_count() or 1)  # macOS and Windows have no affinity call


def env_settings(args: argparse.Namespace):
    """The EnvConfig of --config / --set (checked against the benchmark's own flags in `plan_benchmark`)."""
    return load_env_settings(args.config, args.overrides)


def local_workers(args: argparse.Namespace) -> int | None:
    """--workers, or on the local backend without it every usable core (episodes are independent, so the rows
    do not depend on it; a plan with fewer jobs starts fewer processes). Ray keeps its own default."""
    if args.workers is None and args.backend == "local":
        return usable_cores()
    return args.workers


def print_summary(summary: dict) -> None:
    print(summary_markdown(summary).split("## Figures")[0].rstrip())
    print(f"\n{PROG}: wrote {summary['out']}")


def _run(argv: list[str] | None) -> int:
    args = build_parser().parse_args(argv)
    if args.force and not args.out:
        raise UsageError("--force needs --out (the default folder is always new)")
    command = " ".join([PROG, *(sys.argv[1:] if argv is None else argv)])
    try:
        summary = run_benchmark(args.controllers, args.scenarios, args.faults, episodes=args.episodes, seed=args.seed,
                                full=args.full, workers=local_workers(args), backend=args.backend, address=args.address,
                                out=args.out, force=args.force, env=env_settings(args), tensorboard=args.tensorboard,
                                command=command)
    except EpisodesFailed as failure:
        print_summary(failure.summary)
        raise
    print_summary(summary)
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point `ugv-benchmark`; returns the exit status (`ugv_avoid.launch`: 0 done, 1 some episodes
    failed or a file could not be written, 2 bad arguments, 130 interrupted)."""
    return run_cli(PROG, lambda: _run(argv))
