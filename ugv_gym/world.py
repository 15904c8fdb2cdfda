"""The pymunk world: field walls, static obstacles and the UGV body; motion in sub-steps, contacts, rays.

The body is a kinematic pymunk body: the paper's robot turns in place and then drives straight, so its
velocities are commanded, not the result of forces. pymunk integrates them (Eq. 1, sub-step by sub-step)
and after every sub-step a shape query asks whether the body (a box, or a circle for `CircleBody`)
overlaps a wall or an obstacle, so a corner that touches during the turn or the advance is caught. Sub-steps are sized so that no point of the
body moves more than `max_substep_displacement_m` between two checks, which bounds how deep an unseen
overlap can be (no tunnelling through walls thicker than that).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Sequence

import numpy as np
import pymunk

from ugv_gym.geometry import Body, Circle
from ugv_gym.kinematics import Pose
from ugv_gym.layout import Layout

_ROBOT_CATEGORY = 0b10
# Rays see everything except the robot's own body (sensors sit on its contour).
RAY_FILTER = pymunk.ShapeFilter(mask=pymunk.ShapeFilter.ALL_MASKS() ^ _ROBOT_CATEGORY)


@dataclass(frozen=True)
class MotionResult:
    """Outcome of one turn-then-advance command.

    Attributes:
        collided: the body touched a wall or an obstacle during the motion.
        time_s: simulated time the motion took [s] (up to the contact, if any).
        distance_m: distance the centre travelled [m].
        substeps: pymunk steps taken (each followed by a contact query).
    """

    collided: bool
    time_s: float
    distance_m: float
    substeps: int


class World:
    """A pymunk space holding one scenario and the robot.

    Args:
        layout: the field, obstacles and start pose.
        body: the robot body (`RobotBody` rectangle or `CircleBody` disc).
    """

    def __init__(self, layout: Layout, body: Body):
        self.layout = layout
        self.body_geometry = body
        self.space = pymunk.Space()
        # Contacts are detected by shape queries, never resolved, so the slop only needs to be tiny.
        self.space.collision_slop = 1e-9
        static = self.space.static_body
        w, h = layout.width, layout.height
        walls = [pymunk.Segment(static, a, b, 0.0) for a, b in [((0, 0), (w, 0)), ((w, 0), (w, h)), ((w, h), (0, h)), ((0, h), (0, 0))]]
        self.space.add(*walls)
        for obstacle in layout.obstacles:
            if isinstance(obstacle, Circle):
                shape = pymunk.Circle(static, obstacle.radius, obstacle.center)
            else:
                shape = pymunk.Poly(static, obstacle.vertices, radius=0.0)
            self.space.add(shape)
        self.robot = pymunk.Body(body_type=pymunk.Body.KINEMATIC)
        if body.shape == "circle":
            self.robot_shape = pymunk.Circle(self.robot, body.radius_m)
        else:
            self.robot_shape = pymunk.Poly.create_box(self.robot, (body.length_m, body.width_m), radius=0.0)
        self.robot_shape.filter = pymunk.ShapeFilter(categories=_ROBOT_CATEGORY)
        self.space.add(self.robot, self.robot_shape)
        self.set_pose(Pose(layout.start.x, layout.start.y, math.radians(layout.start.heading_deg)))

    @property
    def pose(self) -> Pose:
        x, y = self.robot.position
        return Pose(x, y, self.robot.angle)

    def set_pose(self, pose: Pose) -> None:
        """Place the robot (teleport, no contact check)."""
        self.robot.position = (pose.x, pose.y)
        self.robot.angle = pose.heading
        self.space.reindex_shapes_for_body(self.robot)

    def in_contact(self) -> bool:
        """True when the body overlaps or touches a wall or an obstacle."""
        return bool(self.space.shape_query(self.robot_shape))

    def move(self, turn_rad: float, advance_m: float, turn_rate_rad_s: float, speed_m_s: float,
             max_substep_displacement_m: float, stop_before_contact: bool, clearance_m: float = 0.0) -> MotionResult:
        """Turn in place by `turn_rad` (counter-clockwise positive), then advance `advance_m` [m].

        Args:
            turn_rate_rad_s: angular speed of the turn [rad/s].
            speed_m_s: linear speed of the advance [m/s].
            max_substep_displacement_m: largest distance any body point moves between contact checks [m].
            stop_before_contact: on contact, put the body back at the last contact-free sub-step (the
                "continue" mode); otherwise leave it where the contact was detected.
            clearance_m: known clearance of the body at the current pose [m] (0 if unknown). No body point
                moves farther than the turn's arc at the circumradius plus the advance, so when the clearance
                exceeds that bound no contact can occur and each phase runs as a single pymunk step
                (conservative advancement); otherwise the phases are sub-stepped finely.
        """
        circumradius = self.body_geometry.circumradius_m
        sweep_bound = abs(turn_rad) * circumradius + abs(advance_m)
        substep_length = max_substep_displacement_m if clearance_m <= sweep_bound else math.inf
        phases = []
        if turn_rad:
            substeps = max(1, math.ceil(abs(turn_rad) * circumradius / substep_length))
            phases.append(((0.0, 0.0), math.copysign(turn_rate_rad_s, turn_rad), abs(turn_rad) / turn_rate_rad_s, substeps))
        if advance_m:
            heading = self.robot.angle + turn_rad
            velocity = (math.cos(heading) * speed_m_s, math.sin(heading) * speed_m_s)
            substeps = max(1, math.ceil(advance_m / substep_length))
            phases.append((velocity, 0.0, advance_m / speed_m_s, substeps))
        start_position = self.robot.position
        elapsed = 0.0
        taken = 0
        robot, space, shape = self.robot, self.space, self.robot_shape
        for velocity, angular_velocity, duration, substeps in phases:
            robot.velocity = velocity
            robot.angular_velocity = angular_velocity
            dt = duration / substeps
            for _ in range(substeps):
                before = (robot.position, robot.angle)
                space.step(dt)
                elapsed += dt
                taken += 1
                if space.shape_query(shape):
                    if stop_before_contact:
                        robot.position, robot.angle = before
                        space.reindex_shapes_for_body(robot)
                    return self._stop(True, elapsed, start_position, taken)
        return self._stop(False, elapsed, start_position, taken)

    def _stop(self, collided: bool, elapsed: float, start_position: pymunk.Vec2d, substeps: int) -> MotionResult:
        self.robot.velocity = (0.0, 0.0)
        self.robot.angular_velocity = 0.0
        return MotionResult(collided, elapsed, float(abs(self.robot.position - start_position)), substeps)

    def cast_rays(self, origins: Sequence[tuple[float, float]], directions: Sequence[tuple[float, float]],
                  max_range_m: float) -> tuple[np.ndarray, np.ndarray]:
        """Cast rays with pymunk segment queries.

        Args:
            origins: n ray start points (x, y) [m], world frame.
            directions: n unit direction vectors (x, y).
            max_range_m: ray length [m].

        Returns:
            distances: (n,) distance to the first hit [m], `max_range_m` where nothing is hit.
            normals: (n, 2) surface normal at the hit (pointing out of the surface), zeros where nothing is hit.
        """
        count = len(origins)
        distances = [max_range_m] * count
        normals = [(0.0, 0.0)] * count
        query = self.space.segment_query_first
        for i, ((ox, oy), (dx, dy)) in enumerate(zip(origins, directions)):
            hit = query((ox, oy), (ox + dx * max_range_m, oy + dy * max_range_m), 0.0, RAY_FILTER)
            if hit is not None:
                distances[i] = hit.alpha * max_range_m
                normals[i] = (hit.normal.x, hit.normal.y)
        return np.array(distances), np.array(normals).reshape(count, 2)
