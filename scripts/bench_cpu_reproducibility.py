"""Which controllers' actions depend on the CPU's instruction set, and does MKL_CBWR=COMPATIBLE remove it?

    python scripts/bench_cpu_reproducibility.py [--observations 4000]

Other CPUs are emulated on this one with the libraries' own switches, each setting in a fresh process (they
are read when a library starts): MKL_ENABLE_INSTRUCTIONS limits MKL to an older instruction set (a CPU
without AVX-512), ATEN_CPU_CAPABILITY limits torch's own kernels, NPY_DISABLE_CPU_FEATURES turns off numpy's
AVX-512 code. The shipped PPO and FNN act on the same random observations; their actions, and a few numpy
functions, are compared bit for bit with the first setting. Prints a Markdown table (README "Reproducible
across machines").
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys

NUMPY_AVX512 = "AVX512F AVX512CD AVX512_SKX AVX512_CLX AVX512_CNL AVX512_ICL"
SETTINGS = [
    ("default: MKL picks its kernel", {}),
    ("MKL_ENABLE_INSTRUCTIONS=AVX2 (a CPU without AVX-512)", {"MKL_ENABLE_INSTRUCTIONS": "AVX2"}),
    ("ATEN_CPU_CAPABILITY=default (torch's own kernels)", {"ATEN_CPU_CAPABILITY": "default"}),
    ("NPY_DISABLE_CPU_FEATURES=AVX512... (numpy without AVX-512)", {"NPY_DISABLE_CPU_FEATURES": NUMPY_AVX512}),
    ("MKL_CBWR=COMPATIBLE (what the benchmark sets)", {"MKL_CBWR": "COMPATIBLE"}),
    ("MKL_CBWR=COMPATIBLE, MKL limited to AVX2", {"MKL_CBWR": "COMPATIBLE", "MKL_ENABLE_INSTRUCTIONS": "AVX2"}),
    ("MKL_CBWR=COMPATIBLE, MKL limited to SSE4.2", {"MKL_CBWR": "COMPATIBLE", "MKL_ENABLE_INSTRUCTIONS": "SSE4_2"}),
]


def actions(count: int) -> dict:
    """This process's actions of the shipped PPO and FNN, and numpy math, on seeded inputs (as lists)."""
    import numpy as np
    import torch

    torch.set_num_threads(1)
    from ugv_avoid.controllers import SHIPPED, load_fnn
    from ugv_avoid.ppo import PPOController

    rng = np.random.default_rng(0)
    observations = np.concatenate([rng.uniform(0, 100, (count, 5)), rng.uniform(-180, 180, (count, 1))], 1).astype(np.float32)
    ppo = PPOController(SHIPPED["ppo"])
    fnn = load_fnn(SHIPPED["fnn"])
    state, fnn_actions = None, []
    for i, observation in enumerate(observations):
        action, state = fnn.predict(observation, state=state, episode_start=np.array([i % 50 == 0]))
        fnn_actions.append(float(np.asarray(action).reshape(-1)[0]))
    x = np.linspace(-50.0, 50.0, 100_001)
    return {"ppo": [float(ppo.predict(o)[0][0]) for o in observations], "fnn": fnn_actions,
            "numpy": (np.exp(np.sin(x)) + np.log1p(np.abs(x)) + np.arctan2(x, 3.0)).tolist()}


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--observations", type=int, default=4000, help="random observations (default: 4000)")
    parser.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.child:
        json.dump(actions(args.observations), sys.stdout)
        return 0
    results = []
    for label, variables in SETTINGS:
        environment = {k: v for k, v in os.environ.items() if k not in ("MKL_CBWR", "MKL_ENABLE_INSTRUCTIONS")}
        out = subprocess.run([sys.executable, __file__, "--child", "--observations", str(args.observations)],
                             env={**environment, **variables}, capture_output=True, text=True, check=True).stdout
        results.append((label, json.loads(out)))
    import numpy as np

    reference = {k: np.array(v) for k, v in results[0][1].items()}
    compatible = {k: np.array(v) for k, v in results[4][1].items()}
    print(f"| setting | PPO actions differing from the default (of {args.observations:,}) | ... from MKL_CBWR=COMPATIBLE "
          "| FNN actions differing | numpy math differing |")
    print("|---|---|---|---|---|")
    for label, values in results:
        values = {k: np.array(v) for k, v in values.items()}
        ppo = int(np.sum(values["ppo"] != reference["ppo"]))
        largest = float(np.max(np.abs(values["ppo"] - reference["ppo"])))
        print(f"| {label} | {ppo}" + (f" (by up to {largest:.1e})" if ppo else "") + f" | {int(np.sum(values['ppo'] != compatible['ppo']))} "
              f"| {int(np.sum(values['fnn'] != reference['fnn']))} | {int(np.sum(values['numpy'] != reference['numpy']))} of "
              f"{len(values['numpy']):,} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
