"""ugv-benchmark: every controller on the same held-out seeded scenarios, with the paper's figures (Figs. 7-10).

    ugv-benchmark [--controllers SPECS] [--scenarios SPECS] [--faults SPECS] [--episodes N] [--seed N]
                  [--workers N] [--backend local|ray] [--address ADDR] [--out DIR] [--full] [--tensorboard]
                  [--config PRESET|YAML] [--set KEY=VALUE ...]

`--config` / `--set` give the env config every episode starts from (e.g. `--config paper_conditions`,
`--set sensors=ideal`; `--env-config` and `--set env.KEY=VALUE` are the same); the scenario and the faults
of each episode come from `--scenarios` and `--faults`. From Python:
`run_benchmark(controllers={"mine": obj, ...}, scenarios=..., out=...)` writes the same outputs and returns
the summary (`ugv_avoid.benchmark.api`).

One episode is one (fault setting, scenario, seed, controller); the seed alone fixes the field (random
scenarios) and every sensor-noise and fault draw, so an episode's result does not depend on which process
runs it or in which order: `--workers N` and `--backend ray` write the same results as `--workers 1` (apart
from the measured decision latency, which is wall time).

Seeds come from the held-out TEST range (`ugv_avoid.seeds`): episode k of a scenario uses seed
`TEST[--seed + k]`, so `random:N` is the first N held-out fields and the paper field's episodes differ only in
their sensor noise.

Outputs in `--out` (each written atomically):

- `results.csv`: one row per episode, columns `CSV_COLUMNS` (see `RESULT_COLUMNS` for their meaning); its
  `env` column holds the env settings the episode ran with (`--env-config`, `--set env.*`, the scenario
  group's and the fault setting, as JSON of what differs from the defaults).
- `traces.npz` (numpy archive), the per-step traces, each field one array of every row's steps in row
  order: `pose` (., 3) [x m, y m, heading deg], `sensed` (., 5) [cm, the observation's d1..d5], `action` (.,)
  [TG deg], `clearance` (.,) [m, true geometry]; `offsets` (rows + 1, 4) (int64): field f of results.csv
  data row i (0-based) is `field[offsets[i, f]:offsets[i + 1, f]]`, f in `TRACE_FIELDS` order (n + 1 poses,
  readings and clearances and n actions for an episode of n steps; none for a failed one);
  `controller`, `scenario`, `faults`, `env` (strings) and `seed` (int64), one entry per row, repeat the CSV's keys;
  `layouts` is one JSON list of the fields (layout-file format) and `layout_index` (int64) maps each row to its
  field. `load_traces` reads it back (per row, as dicts), and also reads the earlier layout.
- `summary.json` and `summary.md`: per scenario group and fault setting, per controller: success /
  collision / timeout rates with 95% Wilson intervals, mean SPL, clearance statistics, smoothness, latency.
- Figures: `trajectories_<scenario>.png` (Figs. 7-8, each controller in its own colour and dash, collisions marked with a black cross), `min_distance_vs_step.png`
  (Fig. 9), `min_distance_histogram.png` (Fig. 10), and with `--faults` `success_vs_faults.png`.

Modules: ``plan`` (the specs -> what to run), ``runner`` (the episodes, on a ``ugv_avoid.parallel`` backend),
``traces`` (traces.npz), ``report`` (results.csv, summaries, figures), ``api`` (``run_benchmark``) and ``cli``
(the flags).
"""

from ugv_avoid.benchmark.api import EpisodesFailed, plan_benchmark, run_benchmark
from ugv_avoid.benchmark.cli import build_parser, main
from ugv_avoid.benchmark.plan import (FULL_RANDOM_FIELDS, FaultSetting, Plan, Scenario, Task, parse_controllers, parse_faults,
                                      parse_scenarios)
from ugv_avoid.benchmark.report import summary_markdown, write_outputs
from ugv_avoid.benchmark.runner import (CSV_COLUMNS, MACHINE_COLUMNS, RESULT_COLUMNS, WALL_TIME_COLUMNS, BenchmarkEpisode,
                                        EpisodeRunner, TaskResult, run_plan, spl)
from ugv_avoid.benchmark.traces import TRACE_FIELDS, load_traces, write_traces

__all__ = [
    "BenchmarkEpisode", "CSV_COLUMNS", "EpisodeRunner", "FULL_RANDOM_FIELDS", "FaultSetting", "MACHINE_COLUMNS", "Plan",
    "RESULT_COLUMNS", "Scenario", "TRACE_FIELDS", "Task", "TaskResult", "WALL_TIME_COLUMNS", "build_parser", "load_traces",
    "main", "parse_controllers", "parse_faults", "parse_scenarios", "plan_benchmark", "run_benchmark",
    "run_plan", "spl", "summary_markdown", "write_outputs", "write_traces",
]
