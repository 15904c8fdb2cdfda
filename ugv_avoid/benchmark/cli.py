"""The `ugv-benchmark` command line: flags -> a checked plan -> the run -> the outputs."""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

from ugv_avoid import seeds
from ugv_avoid.benchmark.plan import (BASELINE_FAULTS, DEFAULT_EPISODES, DEFAULT_SCENARIOS, FAULT_SWEEP, FULL_RANDOM_FIELDS,
                                      HEADING_GROUP, PROG, Plan, parse_controllers, parse_faults, parse_scenarios)
from ugv_avoid.benchmark.report import summary_markdown, write_outputs
from ugv_avoid.benchmark.runner import EpisodeRunner, run_plan
from ugv_avoid.cli import OneLineParser, UsageError, add_config_arguments, load_env_settings, new_run_dir, run_cli
from ugv_avoid.controllers import NAMES, WITH_RULES
from ugv_gym.faults import fault_presets


def build_parser() -> OneLineParser:
    parser = OneLineParser(
        prog=PROG,
        description="Benchmark the obstacle-avoidance controllers on the same held-out seeded scenarios and write "
                    "results.csv, traces.npz, summary.json/.md and the paper's figures (Figs. 7-10).",
    )
    parser.add_argument("--controllers", metavar="SPECS",
                        help=f"comma list of {', '.join(NAMES)}, fnn:PATH (an FNN checkpoint), ppo:PATH (a train-ppo run "
                             f"or model directory), or {', '.join(WITH_RULES)} with @RULES (a rule base for the 145 rules "
                             "the paper does not print: nearest_free, right_tie, free_side, expert_fit, or a rule CSV). "
                             "Default: all; a shipped model that is missing is then skipped with a note")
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
    parser.add_argument("--workers", type=int, default=1, metavar="N",
                        help="episodes in N parallel processes; the results equal those of --workers 1 (default: 1)")
    parser.add_argument("--out", metavar="DIR", default=None,
                        help="output directory (created; existing files in it are replaced). Default: runs/benchmark-<timestamp>")
    parser.add_argument("--full", action="store_true",
                        help=f"the full benchmark: {FULL_RANDOM_FIELDS} random fields (replaces random:N, or adds it)")
    add_config_arguments(parser, "the env config of every episode (scenario and faults come from --scenarios and "
                                 "--faults; paper_conditions = the paper's simulation: circle body, ideal sensors, "
                                 "paper fusion)", "default", "sensors=ideal, env.body=circle or "
                                 "sensor_models.infrared.noise_sd_v=0.02; every results row records the settings it ran "
                                 "with", aliases=("--env-config",))
    return parser


def make_plan(args: argparse.Namespace) -> Plan:
    """Check every argument and resolve it into a Plan (raising UsageError / LayoutError with one clear line)."""
    if args.episodes < 1:
        raise UsageError(f"--episodes: must be >= 1, got {args.episodes}")
    if args.seed < 0:
        raise UsageError(f"--seed: must be >= 0, got {args.seed}")
    if args.workers < 1:
        raise UsageError(f"--workers: must be >= 1, got {args.workers}")
    if args.seed + args.episodes > len(seeds.TEST):
        raise UsageError(f"--seed {args.seed} + --episodes {args.episodes} exceeds the {len(seeds.TEST):,} held-out seeds")
    env = load_env_settings(args.config, args.overrides)
    if env.faults != BASELINE_FAULTS and args.faults is None:
        raise UsageError(f"the env config sets faults={env.faults!r}: give fault settings with --faults, which also runs "
                         f"the '{BASELINE_FAULTS}' baseline and labels every result with its setting")
    controllers, skipped = parse_controllers(args.controllers)
    if not controllers:
        raise UsageError(f"no controller left to run ({'; '.join(f'{k}: {v}' for k, v in skipped.items())})")
    scenarios = parse_scenarios(args.scenarios, args.full, args.episodes, args.seed, env.robot_body, env)
    faults = parse_faults(args.faults)
    return Plan(controllers, skipped, scenarios, faults, args.episodes, args.seed, args.workers, env)


def _run(argv: list[str] | None) -> int:
    started = time.perf_counter()
    args = build_parser().parse_args(argv)
    plan = make_plan(args)
    if args.out and Path(args.out).exists() and not Path(args.out).is_dir():
        raise UsageError(f"--out: {args.out} exists and is not a directory")
    for name, why in plan.skipped.items():
        print(f"{PROG}: skipping {name}: {why}", file=sys.stderr)
    runner = EpisodeRunner(plan.env)
    runner.check_controllers(plan)
    # Created only once every argument and model has been checked: a failed start leaves no empty run folder.
    out = Path(args.out) if args.out else new_run_dir("runs", "benchmark")
    out.mkdir(parents=True, exist_ok=True)
    task_results = run_plan(plan, runner)
    command = " ".join([PROG, *(sys.argv[1:] if argv is None else argv)])
    summary = write_outputs(out, plan, task_results, command, started)
    print(summary_markdown(summary).split("## Figures")[0].rstrip())
    print(f"\n{PROG}: wrote {out}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point `ugv-benchmark`; returns the exit status (2 for bad arguments)."""
    return run_cli(PROG, lambda: _run(argv))
