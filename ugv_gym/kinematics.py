"""Eq. 1 of the paper: the discrete kinematics of the differential-drive UGV, as pure functions.

Conventions: world frame in metres, origin lower-left, x right, y up; headings in radians (or degrees where
the name says so) counter-clockwise from +x. The paper's deflection angle TG is negative for a left turn,
so a deflection lowers... no: a *left* turn is counter-clockwise, i.e. heading += -TG.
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
    turned = eq1_step(pose, 0.0, -math.radians(deflection_deg), 1.0)
    return eq1_step(turned, step_length_m, 0.0, 1.0)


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
    return wrap_angle_deg(-np.degrees(target_direction_rad - heading_rad))
