"""Where a result was computed: the CPU and the versions of the libraries that produce the numbers.

Recorded with every benchmark row, because a policy's float32 arithmetic may round differently on another
CPU or library build, and a closed loop amplifies the last bit into a different path (README "Reproducible
across machines").
"""

from __future__ import annotations

import functools
import os
import platform
from importlib import metadata
from pathlib import Path

# The distributions whose code computes an episode: physics, geometry, arithmetic, the policies.
RESULT_LIBRARIES = ("numpy", "torch", "pymunk", "shapely", "scipy", "gymnasium", "stable-baselines3", "sb3-contrib")


@functools.lru_cache(maxsize=None)
def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo; elsewhere what the platform module says)."""
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return line.split(":", 1)[1].strip()
    except OSError:
        pass  # no /proc (not Linux): fall back to the platform module
    return platform.processor() or platform.machine() or "unknown CPU"


@functools.lru_cache(maxsize=None)
def library_versions() -> str:
    """`python=3.11.7 numpy=1.26.4 torch=2.13.0 ... mkl_cbwr=COMPATIBLE`: Python, every installed
    RESULT_LIBRARIES distribution, and MKL's reproducibility mode (`ugv_avoid.parallel.reproducible_torch`)."""
    parts = [f"python={platform.python_version()}"]
    for name in RESULT_LIBRARIES:
        try:
            parts.append(f"{name}={metadata.version(name)}")
        except metadata.PackageNotFoundError:
            continue  # an optional library (sb3-contrib) that is not installed computes nothing here
    parts.append(f"mkl_cbwr={os.environ.get('MKL_CBWR', 'AUTO')}")
    return " ".join(parts)


def machine_description() -> str:
    """CPU model, logical CPUs, OS and Python, for the record of where a run was measured."""
    return f"{cpu_model()}, {os.cpu_count()} logical CPUs, {platform.system()} {platform.release()}, Python {platform.python_version()}"
