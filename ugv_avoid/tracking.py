"""Experiment tracking: TensorBoard, an optional extra (`pip install 'ugv-avoid[tensorboard]'`).

train-ppo logs its training to TensorBoard with `tensorboard: true` (through stable-baselines3), and the
benchmark can write its summary as TensorBoard scalars. Without the package either is one clear error
before any work starts, never a silently missing log.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any, Mapping

from ugv_common.optional import MissingDependency, install_hint, is_installed

# The summary entries written as scalars, per (fault setting, scenario group, controller).
SUMMARY_SCALARS = ("success_rate", "collision_rate", "timeout_rate", "mean_spl", "min_clearance_m", "mean_min_clearance_m",
                   "mean_fraction_sensed_above_10cm", "mean_heading_changes", "mean_total_abs_steering_deg", "median_latency_us")


def require_tensorboard(what: str) -> None:
    """Raise MissingDependency (a ConfigError: one line naming `what` and the extra) without TensorBoard."""
    if not is_installed("tensorboard"):
        raise MissingDependency(install_hint("tensorboard", "tensorboard", what))


def summary_scalars(summary: Mapping[str, Any]) -> dict[str, float]:
    """The benchmark summary as TensorBoard tags: `benchmark/<faults>/<scenario>/<controller>/<metric>` -> value."""
    scalars = {}
    for group in summary["groups"]:
        for controller, values in group["controllers"].items():
            for metric in SUMMARY_SCALARS:
                value = values.get(metric)
                if isinstance(value, (int, float)) and value == value:  # a NaN or null mean is not a point
                    scalars[f"benchmark/{group['faults']}/{group['scenario']}/{controller}/{metric}"] = float(value)
    return scalars


def write_summary_scalars(directory: Path, summary: Mapping[str, Any]) -> Path:
    """Write `summary_scalars(summary)` as one TensorBoard event file in `directory` (step 0); returns the directory."""
    require_tensorboard("--tensorboard")
    from torch.utils.tensorboard import SummaryWriter

    writer = SummaryWriter(log_dir=str(directory))
    try:
        for tag, value in summary_scalars(summary).items():
            writer.add_scalar(tag, value, global_step=0)
    finally:
        writer.close()
    return directory
