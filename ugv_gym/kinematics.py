"""Eq. 1 of the paper and the project's angle conventions, as pure functions: the one home of both.

Frames: the world is in metres, origin lower-left, x right, y up; headings are radians (or degrees where the
name says so) counter-clockwise from +x. The paper measures deflections and bearings the other way round:
its TG is negative for a left turn, which is counter-clockwise. :func:`paper_deg_to_ccw_rad` and
:func:`ccw_rad_to_paper_deg` make that sign flip, and nothing else in the project does.

The env's action is the deflection as a fraction of the env's `max_turn_deg`:
:func:`action_to_deflection_deg` and :func:`deflection_to_action` are the only conversions between the two;
code that needs the deflection an action produced reads `info["deflection_deg"]`. fnn_torch, which may not
import the env, scales its controllers' actions by their own output range, and the two scales are checked
against each other where a controller meets an env (docs/design.md 7).
"""

from __future__ import annotations

import math
from typing import NamedTuple

import numpy as np


class Pose(NamedTuple):
    """Robot pose: centre of the body [m] and heading [rad], counter-clockwise from +x."""

    x: float
    y: float
    heading: float


def eq1_step(pose: Pose, v: float, omega: float, dt: float) -> Pose:
    """One step of Eq. 1: x += v cos(theta) dt, y += v sin(theta) dt, theta += omega dt.

    Args:
        pose: pose at step k.
        v: linear velocity along the heading [m/s].
        omega: angular velocity, counter-clockwise positive [rad/s].
        dt: sampling time [s].

    Returns:
        The pose at step k + 1 (heading not wrapped).
    """
    return Pose(
        pose.x + v * math.cos(pose.heading) * dt,
        pose.y + v * math.sin(pose.heading) * dt,
        pose.heading + omega * dt,
    )


def turn_then_advance(pose: Pose, deflection_deg: float, step_length_m: float) -> Pose:
    """The paper's motion primitive in closed form: turn in place by TG, then advance one step.

    This is Eq. 1 applied twice (v = 0 while turning, omega = 0 while advancing); the environment
    simulates the same motion in pymunk sub-steps so that contacts during either phase are caught.

    Args:
        pose: pose before the step.
        deflection_deg: TG [deg], negative = turn left (counter-clockwise), as in the paper.
        step_length_m: distance advanced after the turn [m].
    """
    turned = eq1_step(pose, 0.0, paper_deg_to_ccw_rad(deflection_deg), 1.0)
    return eq1_step(turned, step_length_m, 0.0, 1.0)


def paper_deg_to_ccw_rad(angle_deg: float | np.ndarray) -> float | np.ndarray:
    """A paper angle (deflection TG or sensor bearing, negative = left) [deg] as a counter-clockwise angle [rad]
    (arrays for arrays: the vector env converts all its robots' deflections at once)."""
    return -np.radians(angle_deg) if isinstance(angle_deg, np.ndarray) else -math.radians(angle_deg)


def ccw_rad_to_paper_deg(angle_rad: float | np.ndarray) -> float | np.ndarray:
    """A counter-clockwise angle [rad] in the paper's sign (negative = left) [deg]; inverse of paper_deg_to_ccw_rad."""
    return -np.degrees(angle_rad) if isinstance(angle_rad, np.ndarray) else -math.degrees(angle_rad)


def action_to_deflection_deg(action: float | np.ndarray, max_turn_deg: float) -> float | np.ndarray:
    """The deflection TG [deg] an action component stands for: the action clipped to [-1, 1], times `max_turn_deg`.

    Args:
        action: the env's action component (finite; the env rejects NaN and inf before calling this), or an
            array of them (one per robot of the vector env).
        max_turn_deg: the env's `max_turn_deg` [deg].
    """
    if isinstance(action, np.ndarray):
        return np.clip(action, -1.0, 1.0) * max_turn_deg
    return min(max(float(action), -1.0), 1.0) * max_turn_deg


def deflection_to_action(deflection_deg: float | np.ndarray, max_turn_deg: float) -> float | np.ndarray:
    """The action component that asks the env for the deflection TG [deg]: TG / `max_turn_deg`, clipped to [-1, 1]
    (element-wise for an array, one per robot of the vector env)."""
    if isinstance(deflection_deg, np.ndarray):
        return np.clip(deflection_deg / max_turn_deg, -1.0, 1.0)
    return min(max(float(deflection_deg) / max_turn_deg, -1.0), 1.0)


def wrap_angle_deg(angle_deg: float | np.ndarray) -> float | np.ndarray:
    """Wrap an angle (or an array of them) to [-180, 180) degrees."""
    return (angle_deg + 180.0) % 360.0 - 180.0


def relative_bearing_deg(heading_rad: float | np.ndarray, target_direction_rad: float | np.ndarray) -> float | np.ndarray:
    """Bearing of a direction relative to the heading, in the paper's sign: negative = to the left.

    Args:
        heading_rad: robot heading, counter-clockwise from +x [rad].
        target_direction_rad: world direction of the target, counter-clockwise from +x [rad].

    Returns:
        Angle in [-180, 180) degrees; the robot must deflect by this TG to face the target (arrays for arrays).
    """
    return wrap_angle_deg(ccw_rad_to_paper_deg(target_direction_rad - heading_rad))
