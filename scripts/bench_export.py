"""What the exported C costs on the robot's side: accuracy, instructions and time per call, code and data size.

    python scripts/bench_export.py [--calls N] [--inputs N] [--no-valgrind]

For each controller (the paper's FNN with Table 2, its per-rule variant, the shipped fnn -- the grown FNN on
the obstacle memory -- and the behaviour-fusion FNN) it exports the C pair (with the adaptive pair fusion,
and the obstacle memory for the shipped fnn), compiles it with the machine's compiler and prints:

- the largest difference [deg] of the C and of the ONNX model from the torch module (float64) on random
  inputs across and beyond the domains (d1..d5 in -10..110 cm, theta in -100..100 deg, memory -90..90 deg);
- instructions per call of `fnn_steer`, of `ugv_fuse_pair` (one group, k = 5 realistic samples per
  sensor) and of `ugv_memory_observe` (a full memory: every group a hit each step, turning 20 deg a step),
  counted by valgrind's callgrind (`--toggle-collect`), where valgrind is installed;
- nanoseconds per call from a timing loop on this machine (median of 5 runs; a shared machine is noisy);
- bytes of code (.text), constant data (.rodata), data and bss of the object file, from `size -A`, at -O2
  and -Os, for the controller alone and with the fusion, and each main function's own size (`nm -S`).

Inputs are uniform random, where most of the 32 distance combinations fire; open space (distances at
100 cm) fires fewer and costs less.
"""

from __future__ import annotations

import argparse
import copy
import re
import shutil
import statistics
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
import torch

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from fnn_torch.behaviour import BehaviourFusionFNN  # noqa: E402
from fnn_torch.export import (STRICT_C_FLAGS, compile_c, export_c, export_onnx, find_c_compiler,  # noqa: E402
                              reads_obstacle_memory)
from fnn_torch.fnn import FuzzyNeuralNetwork  # noqa: E402
from fnn_torch.grid_fnn import GridFNN  # noqa: E402
from ugv_avoid.export_cli import fusion_section, memory_section  # noqa: E402

SHIPPED_FNN = Path(__file__).resolve().parent.parent / "models" / "fnn" / "model.pt"

BENCH_C = r"""
#define _POSIX_C_SOURCE 199309L /* clock_gettime */
#include "fnn.h"
#include <stdio.h>
#include <stdlib.h>
#include <time.h>

#define TABLE 4096
static float inputs[TABLE][7];
static ugv_real fusion_samples[64][2][5];
static unsigned char fusion_valid[64][2][5];

static int read_all(const char *path, void *data, size_t bytes)
{
    FILE *file = fopen(path, "rb");
    size_t got;
    if (!file) return -1;
    got = fread(data, 1, bytes, file);
    fclose(file);
    return got == bytes ? 0 : -1;
}

static double now_ns(void)
{
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec * 1e9 + (double)t.tv_nsec;
}

/* bench eval IN OUT N | bench steer N | bench fuse N | bench memory N (files of float32; see bench_export.py) */
int main(int argc, char **argv)
{
    long n, i;
    volatile float sink = 0.0f;
    double start;
    if (argc < 3) return 2;
    if (argv[1][0] == 'e') {
        float in[7], out;
        FILE *source = fopen(argv[2], "rb"), *target = fopen(argv[3], "wb");
        n = atol(argv[4]);
        for (i = 0; i < n; ++i) {
            if (fread(in, sizeof(float), FNN_INPUTS + FNN_HAS_MEMORY, source) != (size_t)(FNN_INPUTS + FNN_HAS_MEMORY)) return 3;
#if FNN_HAS_MEMORY
            out = fnn_steer_with_memory(in);
#else
            out = fnn_steer(in);
#endif
            fwrite(&out, sizeof(float), 1, target);
        }
        fclose(source);
        fclose(target);
        return 0;
    }
    n = atol(argv[2]);
    if (read_all("inputs.bin", inputs, sizeof inputs) || read_all("fusion.bin", fusion_samples, sizeof fusion_samples)
        || read_all("valid.bin", fusion_valid, sizeof fusion_valid)) return 4;
    if (argv[1][0] == 's') {
        fnn_reset();
        start = now_ns();
        for (i = 0; i < n; ++i) sink += fnn_steer(inputs[i % TABLE]);
    } else if (argv[1][0] == 'm') {
#if FNN_OBSTACLE_MEMORY
        static ugv_memory memory;
        ugv_memory_real d[5];
        ugv_memory_reset(&memory, 0.0f, 0.0f, 0.0f);
        start = now_ns();
        for (i = 0; i < n; ++i) {
            ugv_memory_real fused[5];
            int g;
            for (g = 0; g < 5; ++g) fused[g] = (ugv_memory_real)(20.0f + inputs[i % TABLE][g] * 0.5f);
            ugv_memory_observe(&memory, fused, NULL, (ugv_memory_real)(0.35f * (float)(i % 18)), 0.05f, d);
            sink += (float)d[2];
        }
#else
        return 5;
#endif
    } else {
        ugv_pair_state state;
        ugv_pair_result result;
        ugv_pair_reset(&state);
        start = now_ns();
        for (i = 0; i < n; ++i) {
            const long s = i % 64;
            ugv_fuse_pair(&state, fusion_samples[s][0], fusion_valid[s][0], fusion_samples[s][1], fusion_valid[s][1], 5, &result);
            sink += (float)result.distance_cm;
        }
    }
    printf("%.3f\n", (now_ns() - start) / (double)n);
    return 0;
}
"""


def models() -> dict:
    return {"paper FNN, Table 2 (shared)": FuzzyNeuralNetwork.from_table2(),
            "paper FNN, per-rule": FuzzyNeuralNetwork.from_table2(consequents="per_rule"),
            "fnn (grown FNN, 2187 rules; models/fnn)": GridFNN.load(SHIPPED_FNN),
            "behaviour-fusion FNN": BehaviourFusionFNN()}


def random_inputs(count: int, width: int, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    columns = [rng.uniform(-10.0, 110.0, (count, 5)), rng.uniform(-100.0, 100.0, count)]
    if width == 7:
        columns.append(rng.uniform(-90.0, 90.0, count))
    return np.column_stack(columns).astype(np.float32)


def fusion_inputs(directory: Path) -> None:
    """64 control steps of one group: realistic ultrasonic + infrared samples (k = 5) from 5 to 150 cm."""
    from ugv_gym.sensors import InfraredConfig, InfraredSensor, UltrasonicConfig, UltrasonicSensor

    rng = np.random.default_rng(1)
    ultrasonic, infrared = UltrasonicSensor(UltrasonicConfig(), 1), InfraredSensor(InfraredConfig(), 1)
    ultrasonic.reset([rng])
    infrared.reset([rng])
    readings, valid = np.zeros((64, 2, 5), np.float32), np.zeros((64, 2, 5), np.uint8)
    for step, distance in enumerate(np.linspace(5.0, 150.0, 64)):
        us, us_valid = ultrasonic.sample(np.array([[distance]]), np.array([[True]]), 5, [rng])
        ir, ir_valid = infrared.sample(np.array([[distance]]), 5, [rng])
        readings[step], valid[step] = [us[0, 0], ir[0, 0]], [us_valid[0, 0], ir_valid[0, 0]]
    readings.tofile(directory / "fusion.bin")
    valid.tofile(directory / "valid.bin")


def section_sizes(obj: Path) -> dict[str, int]:
    """Bytes per kind of section (`size -A`): text, rodata, data, bss."""
    output = subprocess.run(["size", "-A", str(obj)], capture_output=True, text=True, check=True).stdout
    sizes = dict.fromkeys(("text", "rodata", "data", "bss"), 0)
    for line in output.splitlines():
        parts = line.split()
        if len(parts) >= 2 and parts[1].isdigit():
            for kind in sizes:
                if parts[0] == f".{kind}" or parts[0].startswith(f".{kind}."):
                    sizes[kind] += int(parts[1])
    return sizes


def symbol_sizes(obj: Path, names) -> dict[str, int]:
    output = subprocess.run(["nm", "-S", str(obj)], capture_output=True, text=True, check=True).stdout
    sizes = {}
    for line in output.splitlines():
        parts = line.split()
        if len(parts) == 4 and parts[3] in names:
            sizes[parts[3]] = int(parts[1], 16)
    return sizes


def callgrind_instructions(executable: Path, mode: str, function: str, calls: int) -> float | None:
    """Instructions per call of `function` (inclusive), or None without valgrind."""
    if shutil.which("valgrind") is None:
        return None
    out = executable.parent / f"callgrind.{mode}.out"
    subprocess.run(["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", f"--toggle-collect={function}",
                    str(executable), mode, str(calls)], cwd=executable.parent, capture_output=True, check=True)
    totals = re.search(r"^(?:summary|totals):\s+(\d+)", out.read_text(), re.MULTILINE)
    return int(totals.group(1)) / calls if totals else None


def timed_ns(executable: Path, mode: str, calls: int) -> float:
    runs = [float(subprocess.run([str(executable), mode, str(calls)], cwd=executable.parent, capture_output=True,
                                 text=True, check=True).stdout) for _ in range(5)]
    return statistics.median(runs)


def onnx_error(model, inputs: np.ndarray, expected: np.ndarray) -> float | None:
    try:
        import onnxruntime
    except ImportError:
        return None
    session = onnxruntime.InferenceSession(export_onnx(model), providers=["CPUExecutionProvider"])
    (got,) = session.run(None, {"inputs": inputs})
    return float(np.abs(got.astype(np.float64) - expected).max())


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--calls", type=int, default=200_000, help="calls per timing run (default: 200000)")
    parser.add_argument("--inputs", type=int, default=100_000, help="random inputs for the accuracy check (default: 100000)")
    parser.add_argument("--no-valgrind", action="store_true", help="skip the callgrind instruction counts")
    args = parser.parse_args(argv)
    compiler = find_c_compiler()
    if compiler is None:
        print("bench_export: no C compiler found (set CC, or install gcc or clang)", file=sys.stderr)
        return 2
    version = subprocess.run([compiler, "--version"], capture_output=True, text=True).stdout.splitlines()[0]
    print(f"compiler: {version}; flags: {' '.join(STRICT_C_FLAGS)}")
    print(f"accuracy on {args.inputs:,} random inputs; time per call: median of 5 runs of {args.calls:,} calls\n")
    fusion = fusion_section("default", None)
    memory = memory_section("default")
    rows, sizes = [], []
    memory_ir = memory_ns = None
    for name, model in models().items():
        with tempfile.TemporaryDirectory() as temporary:
            directory = Path(temporary)
            width = 7 if isinstance(model, BehaviourFusionFNN) else 6
            reads_memory = reads_obstacle_memory(model)
            pair = export_c(model, "fnn", [fusion] + ([memory] if reads_memory else []))
            (directory / "fnn.h").write_text(pair.header)
            (directory / "fnn.c").write_text(pair.source)
            (directory / "bench.c").write_text(BENCH_C)
            bench_flags = [f for f in STRICT_C_FLAGS if f not in ("-pedantic", "-Wconversion")]  # the harness uses stdio
            executable = compile_c([directory / "fnn.c", directory / "bench.c"], directory / "bench", flags=bench_flags,
                                   extra=["-g", "-lm"])
            # Accuracy.
            inputs = random_inputs(args.inputs, width)
            inputs.tofile(directory / "eval.bin")
            subprocess.run([str(executable), "eval", "eval.bin", "out.bin", str(len(inputs))], cwd=directory, check=True)
            got = np.fromfile(directory / "out.bin", dtype=np.float32).astype(np.float64)
            with torch.no_grad():
                expected = copy.deepcopy(model).double()(torch.as_tensor(inputs.astype(np.float64))).numpy()
            c_error = float(np.abs(got - expected).max())
            o_error = onnx_error(model, inputs, expected)
            # Cost.
            table = np.zeros((4096, 7), np.float32)
            table[:, :width] = random_inputs(4096, width, seed=2)[:, :width]
            np.ascontiguousarray(table).tofile(directory / "inputs.bin")
            fusion_inputs(directory)
            steer_ir = None if args.no_valgrind else callgrind_instructions(executable, "steer", "fnn_steer", 20_000)
            fuse_ir = None if args.no_valgrind else callgrind_instructions(executable, "fuse", "ugv_fuse_pair", 20_000)
            steer_ns, fuse_ns = timed_ns(executable, "steer", args.calls), timed_ns(executable, "fuse", args.calls)
            if reads_memory:
                memory_ir = None if args.no_valgrind else callgrind_instructions(executable, "memory", "ugv_memory_observe", 20_000)
                memory_ns = timed_ns(executable, "memory", args.calls)
            rows.append((name, c_error, o_error, steer_ir, steer_ns))
            # Size.
            alone = export_c(model, "fnn")
            (directory / "alone.h").write_text(alone.header.replace("fnn.h", "alone.h"))
            (directory / "alone.c").write_text(alone.source.replace('"fnn.h"', '"alone.h"'))
            for level in ("-O2", "-Os"):
                flags = [f if f != "-O2" else level for f in STRICT_C_FLAGS]
                only = compile_c([directory / "alone.c"], directory / f"alone{level}.o", object_only=True, flags=flags)
                both = compile_c([directory / "fnn.c"], directory / f"fnn{level}.o", object_only=True, flags=flags)
                functions = symbol_sizes(both, ("fnn_steer", "fnn_steer_with_memory", "ugv_fuse_pair", "ugv_estimate",
                                                "fnn_param", "fnn_rule_consequent", "fnn_rule_output",
                                                "ugv_memory_observe"))
                sizes.append((name, level, section_sizes(only), section_sizes(both), functions))
    print("| controller | max error C [deg] | max error ONNX [deg] | fnn_steer instructions/call | fnn_steer ns/call |")
    print("|---|---|---|---|---|")
    for name, c_error, o_error, steer_ir, steer_ns in rows:
        onnx_text = "n/a (no onnxruntime)" if o_error is None else f"{o_error:.2e}"
        ir_text = "n/a (no valgrind)" if steer_ir is None else f"{steer_ir:,.0f}"
        print(f"| {name} | {c_error:.2e} | {onnx_text} | {ir_text} | {steer_ns:.0f} |")
    ir_text = "n/a (no valgrind)" if fuse_ir is None else f"{fuse_ir:,.0f}"
    print(f"\nugv_fuse_pair (one group, k = 5): {ir_text} instructions/call, {fuse_ns:.0f} ns/call")
    if memory_ns is not None:
        ir_text = "n/a (no valgrind)" if memory_ir is None else f"{memory_ir:,.0f}"
        print(f"ugv_memory_observe (float, every slot live): {ir_text} instructions/call, {memory_ns:.0f} ns/call")
    print("\nobject file bytes (size -A): controller alone | controller + pair fusion (+ obstacle memory for fnn)")
    print("| controller | opt | text | rodata | data | bss | + fusion: text | rodata | data | bss | function sizes (nm -S) |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for name, level, only, both, functions in sizes:
        listed = ", ".join(f"{k} {v}" for k, v in sorted(functions.items()))
        print(f"| {name} | {level} | {only['text']} | {only['rodata']} | {only['data']} | {only['bss']} | "
              f"{both['text']} | {both['rodata']} | {both['data']} | {both['bss']} | {listed} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
