"""export-fnn: write a trained FNN in a form the robot runs: C, ONNX, or readable YAML.

    export-fnn CHECKPOINT --format c|onnx|yaml --out PATH [--config PRESET|YAML] [--set KEY=VALUE ...] [--no-fusion]
               [--no-memory] [--max-samples N]

CHECKPOINT is an FNN checkpoint of any kind (train-fnn's model.pt: the paper's FNN, the grown FNN -- the
shipped `models/fnn/model.pt` -- or the behaviour-fusion FNN), or a built-in model: `table2` / `table3` (the
paper's FNN with Table 2 / Table 3 values), `grid` (the grown FNN at its Table 2 start) or `behaviour` (the
behaviour design's initial values).

- `c`: `PATH.h` + `PATH.c` (a `.c` / `.h` suffix of PATH is dropped): C99, float32, no heap, no library
  call; `float fnn_steer(const float in[6])` (in: d1..d5 [cm], theta [deg]; out: TG [deg], negative = left),
  `fnn_reset()`, and for the behaviour FNN the pure `fnn_steer_with_memory(const float in[7])`. Unless
  `--no-fusion`, the same pair holds the adaptive fusion of one ultrasonic + infrared pair
  (`ugv_fuse_pair`), with the sensor models and fusion settings of the env config `--config` (alias
  `--env-config`) as `--set` changes it. A model on the obstacle memory (`observation="memory"`: the grown
  FNN, the shipped `fnn`) takes as d1..d5 the memory's nearest obstacle per sector; unless `--no-memory`,
  the pair then also holds the memory step (`ugv_memory_reset`, `ugv_memory_observe`, with the env config's
  `memory` settings and sensor mounts), which needs libm (link with -lm).
- `onnx`: PATH, an ONNX model of the controller alone (input `inputs` (batch, 6), or (batch, 7) with the
  behaviour FNN's steering memory; output `deflection_deg` (batch,)); a memory model's d1..d5 come from the
  obstacle memory, which the robot runs beside it (the C's `ugv_memory_observe`, or
  `ugv_gym.obstacle_memory`).
- `yaml`: PATH, every parameter with units, the sets as breakpoints and the rules as text.

The output depends only on the model (and for C on the fusion settings): the same checkpoint gives the same
bytes. Exit status (`ugv_avoid.launch`): 0 done, 1 the output could not be written, 2 bad input (one line),
130 interrupted.
"""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Sequence

from ugv_avoid.cli import OneLineParser, UsageError, add_config_arguments, load_env_settings, run_cli
from ugv_gym.fusion_c import DEFAULT_MAX_SAMPLES, MAX_SAMPLES_LIMIT

PROG = "export-fnn"
BUILT_IN = ("table2", "table3", "grid", "behaviour")


def build_parser() -> OneLineParser:
    from fnn_torch.export import EXPORT_FORMATS

    parser = OneLineParser(
        prog=PROG,
        description="Export a trained FNN for the robot: a C99 header + source pair (float32, no heap, no libm; with "
                    "the adaptive pair fusion, and for a model on the obstacle memory the memory step, which needs "
                    "libm), an ONNX model, or the parameters as readable YAML.")
    parser.add_argument("checkpoint", metavar="CHECKPOINT",
                        help="an FNN checkpoint of any kind (train-fnn's model.pt; the shipped fnn is "
                             "models/fnn/model.pt), or a built-in model: "
                             f"{', '.join(BUILT_IN)} (the paper's FNN from Table 2 / Table 3, the grown FNN at its "
                             "Table 2 start, the behaviour design as written)")
    parser.add_argument("--format", required=True, choices=EXPORT_FORMATS,
                        help="c: PATH.h + PATH.c; onnx: an ONNX model at PATH; yaml: the parameters at PATH")
    parser.add_argument("--out", required=True, metavar="PATH",
                        help="where to write (for c, the stem: a .c or .h suffix is dropped; parent folders are created)")
    add_config_arguments(parser, "c only: the env config whose sensor models and adaptive_fusion settings the C fusion "
                                 "gets (and, for a model on the obstacle memory, its memory settings and sensor mounts)",
                         "default", "adaptive_fusion.gate_sigma=4", aliases=("--env-config",))
    parser.add_argument("--no-fusion", action="store_true", help="c only: leave the pair fusion out of the C")
    parser.add_argument("--no-memory", action="store_true",
                        help="c only: leave the obstacle memory step out of the C of a model on observation='memory' "
                             "(the robot then computes d1..d5 itself, as ugv_gym/obstacle_memory.py does)")
    parser.add_argument("--max-samples", type=int, default=None, metavar="N",
                        help="c only: most samples per sensor and step the C fusion accepts (its stack buffers; at "
                             f"most {MAX_SAMPLES_LIMIT}); default: the larger of {DEFAULT_MAX_SAMPLES} and the env "
                             "config's samples_per_step")
    return parser


def load_model(spec: str):
    """A built-in model name or a checkpoint path -> the FNN module."""
    if spec in BUILT_IN:
        if spec == "behaviour":
            from fnn_torch.behaviour import BehaviourFusionFNN

            return BehaviourFusionFNN()
        if spec == "grid":
            from fnn_torch.grid_fnn import GridFNN

            return GridFNN()
        from fnn_torch.fnn import FuzzyNeuralNetwork

        return FuzzyNeuralNetwork.from_table2() if spec == "table2" else FuzzyNeuralNetwork.from_table3()
    from ugv_avoid.controllers import load_fnn

    return load_fnn(spec)


def fusion_section(env_config: str, max_samples: int | None, overrides: Sequence[str] = ()):
    """The C of the adaptive pair fusion with the sensor models and settings of `env_config` and `overrides`."""
    from fnn_torch.export import CSection
    from ugv_gym.fusion_c import pair_fusion_c
    from ugv_gym.sensing import make_fusion

    config = load_env_settings(env_config, overrides)
    if config.fusion != "adaptive":
        raise UsageError(f"--config {env_config} sets fusion={config.fusion!r}; the C port is of the adaptive "
                         "estimator (pass an adaptive config, or --no-fusion)")
    if max_samples is None:
        max_samples = max(DEFAULT_MAX_SAMPLES, config.samples_per_step)
    elif max_samples < config.samples_per_step:
        raise UsageError(f"--max-samples {max_samples} is below the env config's samples_per_step "
                         f"{config.samples_per_step}")
    header, source = pair_fusion_c(make_fusion(config), max_samples)
    changed = f" with {', '.join(overrides)}" if overrides else ""
    return CSection(f"adaptive fusion of one ultrasonic + infrared pair (ugv_fuse_pair; env config "
                    f"{Path(env_config).name}{changed})", header, source)


def memory_section(env_config: str, overrides: Sequence[str] = ()):
    """The C of the obstacle memory with the `memory` settings and robot body of `env_config` and `overrides`."""
    from fnn_torch.export import CSection
    from ugv_gym.obstacle_memory_c import obstacle_memory_c

    config = load_env_settings(env_config, overrides)
    header, source = obstacle_memory_c(config.memory, config.robot_body)
    changed = f" with {', '.join(overrides)}" if overrides else ""
    return CSection(f"obstacle memory of d1..d5 (ugv_memory_observe; env config {Path(env_config).name}{changed})",
                    header, source, libraries="libm (cos, sin, atan2, sqrt: link with -lm)")


def _run(argv: list[str] | None) -> int:
    from fnn_torch.export import reads_obstacle_memory, write_export

    args = build_parser().parse_args(argv)
    if args.max_samples is not None and not 1 <= args.max_samples <= MAX_SAMPLES_LIMIT:
        raise UsageError(f"--max-samples must be in [1, {MAX_SAMPLES_LIMIT}] (the C keeps that many samples on the "
                         f"stack), got {args.max_samples}")
    if args.format != "c" and (args.no_fusion or args.no_memory or args.max_samples is not None or args.overrides):
        raise UsageError("--no-fusion, --no-memory, --max-samples and --set apply to --format c only")
    model = load_model(args.checkpoint)
    sections = []
    if args.format == "c" and not args.no_fusion:
        sections.append(fusion_section(args.config, args.max_samples, args.overrides))
    if args.format == "c" and not args.no_memory and reads_obstacle_memory(model):
        sections.append(memory_section(args.config, args.overrides))
    paths = write_export(model, args.format, args.out, sections)
    print(f"{PROG}: {type(model).__name__} -> {', '.join(map(str, paths))}")
    return 0


def main(argv: list[str] | None = None) -> int:
    """Console entry point `export-fnn`; returns the exit status (see the module docstring)."""
    return run_cli(PROG, lambda: _run(argv))


if __name__ == "__main__":
    sys.exit(main())
