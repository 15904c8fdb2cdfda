"""Convert a PPO model folder of an older ugv-avoid (SB3 `model.zip` + pickled `vecnormalize.pkl`) into the
pickle-free format that `ugv_avoid.ppo.PPOController` reads (see `ugv_avoid/ppo_files.py`).

    python scripts/convert_ppo_model.py DIR [DIR ...] [--unnormalized]

Only `policy.pth` is taken out of `model.zip` (weights only), and `vecnormalize.pkl` is read with an unpickler
that accepts numpy arrays and nothing else, so converting runs no code from the folder either. The two
pickles are removed afterwards. The first release's shipped PPO was converted this way (same actions, tested;
kept as the fixture `tests/ugv_avoid/data/ppo_converted/`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

from ugv_avoid.ppo_files import convert_legacy


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("directories", nargs="+", type=Path, help="older PPO model folders (model.zip, controller.json, vecnormalize.pkl)")
    parser.add_argument("--unnormalized", action="store_true",
                        help="the policy was trained without observation normalisation (no vecnormalize.pkl)")
    args = parser.parse_args(argv)
    for directory in args.directories:
        try:
            convert_legacy(directory, normalized=not args.unnormalized)
        except (OSError, ValueError, KeyError, TypeError) as error:
            print(f"convert_ppo_model: error: {directory}: {type(error).__name__}: {str(error)[:200]}", file=sys.stderr)
            return 1
        print(f"convert_ppo_model: {directory} converted")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
