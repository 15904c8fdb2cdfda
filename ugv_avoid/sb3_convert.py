"""ugv-convert-sb3: SB3's pickled VecNormalize statistics -> `vecnormalize.npz` (arrays only), once.

    ugv-convert-sb3 vecnormalize.pkl [--out model.vecnormalize.npz]

`VecNormalize.save` pickles the whole wrapper, and `VecNormalize.load` unpickles it, which can run any
code; the benchmark therefore reads statistics only from an npz (`ugv_avoid.sb3_models`). This converter
reads the pickle with `DataOnlyUnpickler`: every class the pickle names becomes an inert record of its
arguments and state, and only numpy's array constructors are real, so nothing in the file is called.
Then it writes the observation statistics (mean, var, count, clip_obs, epsilon) as plain arrays.
"""

from __future__ import annotations

import io
import pickle
import sys
from pathlib import Path
from typing import Any

import numpy as np

from ugv_avoid.cli import OneLineParser, UsageError, run_cli
from ugv_avoid.ppo_files import NUMPY_CONSTRUCTORS, ObservationNormalizer, write_normalizer
from ugv_avoid.sb3_models import NORMALIZER_SUFFIX

PROG = "ugv-convert-sb3"
MAX_PICKLE_BYTES = 64 * 2**20


class Record:
    """An inert stand-in for an object of a class the pickle names: its arguments and its state, nothing run."""

    qualified_name = "?"

    def __init__(self, *args: Any, **kwargs: Any):
        self.args, self.state = args, {}

    def __setstate__(self, state: Any) -> None:
        self.state = state if isinstance(state, dict) else {"state": state}

    def get(self, name: str) -> Any:
        return self.state.get(name)


class DataOnlyUnpickler(pickle.Unpickler):
    """Unpickles containers, numbers, strings and numpy arrays; any other global becomes a `Record` class."""

    def find_class(self, module: str, name: str):
        if (module, name) in NUMPY_CONSTRUCTORS:
            return super().find_class(module, name)
        return type(name, (Record,), {"qualified_name": f"{module}.{name}"})

    def persistent_load(self, pid):  # noqa: D401 - pickle API
        raise pickle.UnpicklingError("persistent references are not data")


def read_vecnormalize(path: Path) -> dict[str, Any]:
    """The observation statistics of a `VecNormalize.save` pickle, read as data only.

    Raises:
        ValueError: not such a pickle, or statistics that are not finite arrays, naming the file and field.
    """
    try:
        raw = path.read_bytes()
    except OSError as error:
        raise ValueError(f"{path}: cannot read ({error.strerror or error})") from None
    if len(raw) > MAX_PICKLE_BYTES:
        raise ValueError(f"{path}: {len(raw):,} bytes, larger than any VecNormalize statistics")
    try:
        wrapper = DataOnlyUnpickler(io.BytesIO(raw)).load()
    except Exception as error:  # noqa: BLE001 - a malformed pickle raises many types
        raise ValueError(f"{path}: not a readable pickle ({type(error).__name__}: {str(error)[:120]})") from None
    if not isinstance(wrapper, Record) or not wrapper.qualified_name.endswith("VecNormalize"):
        kind = wrapper.qualified_name if isinstance(wrapper, Record) else type(wrapper).__name__
        raise ValueError(f"{path}: expected VecNormalize statistics (VecNormalize.save), found {kind}")
    if wrapper.get("norm_obs") is False:
        raise ValueError(f"{path}: norm_obs is off: the policy saw raw observations and needs no statistics file")
    rms = wrapper.get("obs_rms")
    if not isinstance(rms, Record):
        raise ValueError(f"{path}: obs_rms: missing (a VecNormalize over a dict observation space is not supported)")
    stats = {"mean": rms.get("mean"), "var": rms.get("var"), "count": rms.get("count"),
             "clip_obs": wrapper.get("clip_obs"), "epsilon": wrapper.get("epsilon")}
    for name, value in stats.items():
        array = np.asarray(value) if isinstance(value, (np.ndarray, float, int, np.floating)) else None
        if array is None or array.dtype.kind not in "fi" or not np.all(np.isfinite(array)):
            raise ValueError(f"{path}: {name}: expected finite numbers, got {str(value)[:60]}")
    if np.shape(stats["mean"]) != np.shape(stats["var"]) or np.ndim(stats["mean"]) != 1:
        raise ValueError(f"{path}: obs_rms: mean and var must be vectors of one size")
    return stats


def build_parser() -> OneLineParser:
    parser = OneLineParser(prog=PROG, description="Convert SB3's pickled VecNormalize statistics (VecNormalize.save) into "
                                                  "vecnormalize.npz, the arrays-only file that sb3:PATH controllers read.")
    parser.add_argument("pickle", metavar="VECNORMALIZE_PKL", help="the statistics pickle, e.g. vecnormalize.pkl")
    parser.add_argument("--out", metavar="NPZ", default=None,
                        help="where to write (default: next to it, vecnormalize.npz; name it <model stem>"
                             f"{NORMALIZER_SUFFIX} when several models share the folder)")
    return parser


def main(argv: list[str] | None = None) -> int:
    """Console entry point `ugv-convert-sb3`; returns the exit status (2 for bad input)."""

    def body() -> int:
        args = build_parser().parse_args(argv)
        source = Path(args.pickle)
        if not source.is_file():
            raise UsageError(f"{source}: no such file")
        out = Path(args.out) if args.out else source.with_name("vecnormalize.npz")
        stats = read_vecnormalize(source)
        write_normalizer(out, ObservationNormalizer(**stats))
        print(f"{PROG}: wrote {out} (observation statistics of {np.size(stats['mean'])} inputs, clip {stats['clip_obs']:g})")
        return 0

    return run_cli(PROG, body)


if __name__ == "__main__":
    sys.exit(main())
