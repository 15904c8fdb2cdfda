"""The expert: follow the planner's shortest safe route by pure pursuit, with the true map and pose.

The expert is the reference upper bound of the benchmark and the teacher of the imitation datasets, not a
contender: it reads the true layout and pose from the env instead of the six observation values.

Pure pursuit with the paper's motion primitive: the robot turns in place and then drives straight, so the
arc of classic pure pursuit degenerates to "face the look-ahead point": TG is the bearing of the point
`lookahead_m` further along the route than the robot's projection onto it (Eq. 1 then moves the centre
straight at it), clipped to the env's +/- `max_turn_deg`. Aiming at a point on the route cuts its corners
by at most about lookahead^2 / (8 R) for a bend of radius R (under 2 cm for the default 0.2 m around the
tightest inflated corner, R = 0.29 m), well inside the 0.10 m planning margin; the turn in place sweeps
only the circumradius disc that the margin was planned for. Measured on 200 seeded random fields, the
body's clearance never fell below 0.119 m.

Conventions: metres, radians for poses (counter-clockwise from +x), degrees for TG with the paper's sign
(negative = turn left).
"""

from __future__ import annotations

import bisect
import math
from collections import OrderedDict
from typing import Any

import numpy as np

from ugv_common.config import check_positive, check_range
from ugv_gym.kinematics import Pose, deflection_to_action, relative_bearing_deg
from ugv_gym.layout import Layout
from ugv_gym.planner import DEFAULT_CIRCLE_SEGMENTS, DEFAULT_MARGIN_M, Plan, RoutePlanner, body_straight_margin_m, check_circle_segments

DEFAULT_LOOKAHEAD_M = 0.20
# Replan once the centre is this far from the route: half the planning margin, so that a disturbed robot
# (or the first step of a new episode, which is far from the old route) is back on a fresh route long
# before the margin is used up.
DEFAULT_STRAY_THRESHOLD_M = 0.05
DEFAULT_MAX_TURN_DEG = 80.0
# The projection onto the route is searched from a little behind the last one to a little past the
# look-ahead point, so a route that passes close to itself cannot make the robot skip a stretch.
_PROJECTION_BEHIND_M = 0.05
_PROJECTION_AHEAD_M = 0.50


class PathFollower:
    """Pure pursuit along one route, keeping track of how far along the robot is.

    Args:
        waypoints: (n, 2) route corners [m], n >= 2.
        lookahead_m: distance [m] along the route from the robot's projection to the point it steers at.
        max_turn_deg: TG limit [deg] (the env's `max_turn_deg`).
    """

    def __init__(self, waypoints: np.ndarray, lookahead_m: float = DEFAULT_LOOKAHEAD_M, max_turn_deg: float = DEFAULT_MAX_TURN_DEG):
        waypoints = np.asarray(waypoints, dtype=float)
        if waypoints.ndim != 2 or waypoints.shape[1] != 2 or len(waypoints) < 2:
            raise ValueError(f"waypoints: expected shape (n >= 2, 2), got {waypoints.shape}")
        check_positive("lookahead_m", lookahead_m)
        check_positive("max_turn_deg", max_turn_deg)
        self.waypoints = waypoints
        self.lookahead_m = float(lookahead_m)
        self.max_turn_deg = float(max_turn_deg)
        directions = np.diff(waypoints, axis=0)
        lengths = np.linalg.norm(directions, axis=1)
        arc_at = np.concatenate([[0.0], np.cumsum(lengths)])
        # Python floats, walked in Python: a route has a few legs, and numpy's per-call cost on arrays this
        # small was most of the expert's decision. Each leg: start x, y, direction x, y, length [m].
        self._legs = [tuple(float(v) for v in leg) for leg in np.column_stack([waypoints[:-1], directions, lengths])]
        self._leg_starts_m = [float(a) for a in arc_at[:-1]]
        self._leg_ends_m = [float(a) for a in arc_at[1:]]
        self.length_m = float(arc_at[-1])
        self.progress_m = 0.0

    def track(self, x: float, y: float) -> float:
        """Project the centre (x, y) [m] onto the route near the last projection, advance `progress_m`
        to it, and return the cross-track distance [m] (the distance from the route)."""
        low, high = self.progress_m - _PROJECTION_BEHIND_M, self.progress_m + self.lookahead_m + _PROJECTION_AHEAD_M
        best_distance, best_arc = math.inf, 0.0
        # The legs that overlap [low, high] in arc length are contiguous (arc length only grows along the route).
        for index in range(bisect.bisect_left(self._leg_ends_m, low), len(self._legs)):
            if self._leg_starts_m[index] > high:
                break
            start_x, start_y, direction_x, direction_y, length = self._legs[index]
            relative_x, relative_y = x - start_x, y - start_y
            t = min(max((relative_x * direction_x + relative_y * direction_y) / max(length * length, 1e-300), 0.0), 1.0)
            off_x, off_y = relative_x - t * direction_x, relative_y - t * direction_y
            distance = math.sqrt(off_x * off_x + off_y * off_y)
            if distance < best_distance:  # the first of equal distances, as argmin
                best_distance, best_arc = distance, self._leg_starts_m[index] + t * length
        # Progress never runs backwards: after a cut corner the nearest route point can lie on the leg
        # before it, and pulling the look-ahead point back would make the robot turn back and forth.
        self.progress_m = max(self.progress_m, best_arc)
        return best_distance

    def point_at(self, arc_m: float) -> tuple[float, float]:
        """The route point [m] at arc length `arc_m` [m] (clamped to the route's ends)."""
        arc_m = min(max(arc_m, 0.0), self.length_m)
        index = min(bisect.bisect_right(self._leg_starts_m, arc_m) - 1, len(self._legs) - 1)
        start_x, start_y, direction_x, direction_y, length = self._legs[index]
        fraction = (arc_m - self._leg_starts_m[index]) / length if length > 0 else 0.0
        return start_x + fraction * direction_x, start_y + fraction * direction_y

    def deflection_deg(self, pose: Pose) -> float:
        """TG [deg] that faces the look-ahead point from `pose`, clipped to +/- max_turn_deg (negative =
        left). Call `track` first so that the look-ahead point moves with the robot."""
        target_x, target_y = self.point_at(self.progress_m + self.lookahead_m)
        dx, dy = target_x - pose.x, target_y - pose.y
        if math.hypot(dx, dy) < 1e-9:
            return 0.0  # on the goal itself: no direction to face
        bearing = relative_bearing_deg(pose.heading, math.atan2(dy, dx))
        return min(max(bearing, -self.max_turn_deg), self.max_turn_deg)


def expert_deflection_deg(planner: RoutePlanner, pose: Pose, lookahead_m: float = DEFAULT_LOOKAHEAD_M,
                          max_turn_deg: float = DEFAULT_MAX_TURN_DEG) -> float:
    """The expert's TG [deg] at an arbitrary pose: replan from the pose, then one pure-pursuit step.

    This is the label of a state another controller visited (DAgger); it does not depend on any earlier
    state. Pass the same `planner` for every pose of one layout: its free space and search graph are
    built once.

    Raises:
        PlanningError: the goal cannot be reached from the pose with any margin.
    """
    follower = PathFollower(planner.plan((pose.x, pose.y)).waypoints, lookahead_m, max_turn_deg)
    return follower.deflection_deg(pose)


class ExpertController:
    """The planning expert with the common `predict()`, bound to one env whose true layout and pose it reads.

    It plans the shortest safe route (`RoutePlanner`) and follows it by pure pursuit. It replans when the
    env's layout object changes (a new episode of a random scenario), at `episode_start`, and when the
    robot is more than `stray_threshold_m` from its route (which also covers a new episode on the same
    fixed layout: the robot is back at the start, far from where it was on the route).

    Args:
        env: a `UGVAvoid-v0` env (wrapped or not), in goal mode "point".
        margin_m: planning clearance beyond the body's circumradius [m].
        lookahead_m: pure-pursuit look-ahead distance [m].
        stray_threshold_m: cross-track distance [m] beyond which the route is replanned.
        circle_segments: polygon edges that stand for a circle in the planner.
        min_margin_m: the smallest margin [m] the planner falls back to (`RoutePlanner`); default
            `body_straight_margin_m(body)`, so that states another controller reached through a gap
            narrower than the turning circle still get a label (the expert's own runs on a feasible layout
            never need less than 0).
        cache_size: planners kept, one per layout (for `deflection_deg` over several layouts).

    Raises:
        ValueError: bad arguments, or an env in goal mode "heading" (it has no goal point to plan to).
    """

    def __init__(self, env: Any, margin_m: float = DEFAULT_MARGIN_M, lookahead_m: float = DEFAULT_LOOKAHEAD_M,
                 stray_threshold_m: float = DEFAULT_STRAY_THRESHOLD_M, circle_segments: int = DEFAULT_CIRCLE_SEGMENTS,
                 min_margin_m: float | None = None, cache_size: int = 8):
        self.env = env.unwrapped
        config = getattr(self.env, "config", None)
        if config is None or not hasattr(self.env, "body"):
            raise ValueError(f"env: expected a UGVAvoid-v0 env, got {type(self.env).__name__}")
        if config.goal_mode != "point":
            raise ValueError(f"env: the expert plans to a goal point; goal_mode={config.goal_mode!r} has none (use 'point')")
        # Checked here rather than at the first planned step.
        check_positive("margin_m", margin_m, allow_zero=True)
        check_positive("lookahead_m", lookahead_m)
        check_positive("stray_threshold_m", stray_threshold_m)
        check_circle_segments(circle_segments)
        body = self.env.body
        min_margin_m = body_straight_margin_m(body) if min_margin_m is None else min_margin_m
        check_range("min_margin_m", min_margin_m, -body.circumradius_m, 0.0)
        if isinstance(cache_size, bool) or not isinstance(cache_size, int) or cache_size < 1:
            raise ValueError(f"cache_size: must be an integer >= 1, got {cache_size!r}")
        self.margin_m = margin_m
        self.lookahead_m = lookahead_m
        self.stray_threshold_m = stray_threshold_m
        self.circle_segments = circle_segments
        self.min_margin_m = float(min_margin_m)
        self.max_turn_deg = float(config.max_turn_deg)
        self.cache_size = cache_size
        # Keyed by id(layout); the layout itself is kept in the value so the id cannot be reused.
        self._planners: OrderedDict[int, tuple[Layout, RoutePlanner]] = OrderedDict()
        self._layout: Layout | None = None
        self._follower: PathFollower | None = None
        self.plan: Plan | None = None
        self.replans = 0

    def __repr__(self) -> str:
        return (f"ExpertController(margin_m={self.margin_m}, lookahead_m={self.lookahead_m}, "
                f"stray_threshold_m={self.stray_threshold_m})")

    def planner_for(self, layout: Layout) -> RoutePlanner:
        """The cached planner of `layout` (built on first use)."""
        key = id(layout)
        if key in self._planners:
            self._planners.move_to_end(key)
            return self._planners[key][1]
        planner = RoutePlanner(layout, self.env.body, self.margin_m, circle_segments=self.circle_segments,
                               min_margin_m=self.min_margin_m)
        self._planners[key] = (layout, planner)
        while len(self._planners) > self.cache_size:
            self._planners.popitem(last=False)
        return planner

    def deflection_deg(self, layout: Layout, pose: Pose) -> float:
        """The expert's TG [deg] at any pose on any layout (a fresh route from the pose; for labelling)."""
        return expert_deflection_deg(self.planner_for(layout), pose, self.lookahead_m, self.max_turn_deg)

    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The action for the bound env's current pose.

        Args:
            observation: (6,) observation; only its shape is checked, since the expert reads the true pose.
            state: passed through unchanged (the expert keeps its route itself).
            episode_start: True (or an array holding True) forces a replan.
            deterministic: ignored; the expert is deterministic.

        Returns:
            action: (1,) float32, TG / max_turn_deg in [-1, 1].
            state: `state`, unchanged.

        Raises:
            ValueError: a batched or malformed observation (the expert steers the one env it reads).
            RuntimeError: the env has not been reset.
            PlanningError: no route from the current pose.
        """
        shape = np.shape(observation)
        if shape != (6,):
            raise ValueError(
                f"observation: expected shape (6,), got {shape}; the expert reads the pose of the one env it is "
                "bound to, so batched observations have no meaning: make one ExpertController per env"
            )
        layout = getattr(self.env, "layout", None)
        if layout is None or self.env.world is None:
            raise RuntimeError("env: call reset() before predict()")
        pose = self.env.world.pose
        if layout is not self._layout or self._follower is None or bool(np.any(episode_start)):
            self._replan(layout, pose)
        elif self._follower.track(pose.x, pose.y) > self.stray_threshold_m:
            self._replan(layout, pose)
        deflection = self._follower.deflection_deg(pose)
        return np.array([deflection_to_action(deflection, self.max_turn_deg)], dtype=np.float32), state

    def _replan(self, layout: Layout, pose: Pose) -> None:
        self.plan = self.planner_for(layout).plan((pose.x, pose.y))
        self._layout = layout
        self._follower = PathFollower(self.plan.waypoints, self.lookahead_m, self.max_turn_deg)
        self._follower.track(pose.x, pose.y)
        self.replans += 1
