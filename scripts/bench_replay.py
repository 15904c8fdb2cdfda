#!/usr/bin/env python
"""ugv-replay on long logs: wall time and peak memory against the log's length (the replay streams).

    python scripts/bench_replay.py [--rows 100000 1000000] [--controller fnn-table2]

Writes a synthetic sensor log of each length (k = 5 samples per step, every column of the format, seeded
readings), then runs `ugv-replay` on it in a fresh process and prints the wall time and the process's peak
resident memory, and its CPU time (the figure to compare on a shared machine). Target: 1M rows well under a
minute, memory flat in the log's length. Asserts nothing.
"""

from __future__ import annotations

import argparse
import csv
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from ugv_gym.sensor_log import COLUMNS, GROUPS

SAMPLES_PER_STEP = 5


def write_log(path: Path, rows: int, seed: int = 0) -> None:
    """A log of `rows` sample rows: readings drift smoothly around plausible distances, with dropouts."""
    rng = np.random.default_rng(seed)
    with open(path, "w", newline="") as handle:
        handle.write("# ugv-avoid sensor log v1 (synthetic, scripts/bench_replay.py)\n")
        writer = csv.writer(handle, lineterminator="\n")
        writer.writerow(COLUMNS)
        chunk = 10_000
        for first in range(0, rows, chunk):
            n = min(chunk, rows - first)
            index = np.arange(first, first + n)
            step = index // SAMPLES_PER_STEP
            base = 60 + 40 * np.sin(step[:, None] / 50.0 + np.arange(len(GROUPS)))
            us = np.round(base + rng.normal(0, 1.0, (n, len(GROUPS))), 1)
            ir = np.round(np.clip(base + rng.normal(0, 2.0, (n, len(GROUPS))), 10, 80), 1)
            us_valid = rng.random((n, len(GROUPS))) > 0.02
            us = np.where(us_valid, us, np.nan)
            ir_valid = (ir > 10) & (ir < 80)
            compass = np.round(90 + 10 * np.sin(step / 30.0), 2)
            bearing = np.round(20 * np.cos(step / 40.0), 2)
            for i in range(n):
                writer.writerow([f"{step[i] * 0.3:.1f}", step[i], *["" if np.isnan(v) else v for v in us[i]], *ir[i],
                                 compass[i], bearing[i], *map(int, us_valid[i]), *map(int, ir_valid[i]), "", ""])


def run_replay(log: Path, out: Path, controller: str) -> tuple[float, float, float, str]:
    """(wall s, CPU s, peak RSS MiB, last output line) of `ugv-replay` on `log` in a child process. CPU time
    (user + system) is the figure to compare on a shared machine, where wall time depends on the load."""
    code = ("import resource, sys; from ugv_avoid.replay import main; status = main(sys.argv[1:]); "
            "print('peak_kib', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr); sys.exit(status)")
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    start = time.perf_counter()
    result = subprocess.run([sys.executable, "-c", code, str(log), "--controller", controller, "--out", str(out)],
                            capture_output=True, text=True)
    wall = time.perf_counter() - start
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = after.ru_utime + after.ru_stime - before.ru_utime - before.ru_stime
    if result.returncode != 0:
        raise SystemExit(f"ugv-replay failed ({result.returncode}): {result.stderr.strip()}")
    peak = next(int(line.split()[1]) for line in result.stderr.splitlines() if line.startswith("peak_kib"))
    return wall, cpu, peak / 1024, result.stdout.strip().splitlines()[-1]


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--rows", type=int, nargs="+", default=[100_000, 1_000_000], help="log lengths to time (rows)")
    parser.add_argument("--controller", default="fnn-table2", help="controller spec to replay with (default fnn-table2)")
    args = parser.parse_args(argv)
    print(f"ugv-replay, synthetic logs, k = {SAMPLES_PER_STEP}, --controller {args.controller}, one process each")
    print(f"{'rows':>10} {'steps':>9} {'log MB':>8} {'wall s':>8} {'CPU s':>8} {'rows/CPU s':>11} {'peak RSS MiB':>13}")
    with tempfile.TemporaryDirectory() as tmp:
        for rows in args.rows:
            log = Path(tmp) / f"log_{rows}.csv"
            write_log(log, rows)
            wall, cpu, peak, _ = run_replay(log, Path(tmp) / f"out_{rows}", args.controller)
            print(f"{rows:>10,} {rows // SAMPLES_PER_STEP:>9,} {log.stat().st_size / 1e6:>8.1f} {wall:>8.1f} {cpu:>8.1f} "
                  f"{rows / cpu:>11,.0f} {peak:>13.0f}")
            log.unlink()
    print(f"(this process: {resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024:.0f} MiB peak)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
