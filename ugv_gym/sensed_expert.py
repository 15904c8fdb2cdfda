"""The sensed-map teacher: a planner that knows only what the robot's own readings have returned.

The true-map expert (`ugv_gym.expert`) is the upper bound; its labels depend on obstacles that five beams
have not seen, so equal observations get contradictory labels and imitation averages them. This teacher
plans on a `SensedMap` (the hits of the robot's fused readings so far, placed by the true pose or by
odometry; unknown space free; the field walls known) and replans at every step, so a learner that carries
a memory of its readings can know what the teacher knew.

Each step:

1. **Map**: add the step's readings (`SensedMap.add_readings`: hits, joined surfaces, beam arcs).
2. **Cost-to-go** (`ugv_gym.sensed_route.SensedRoute`, which `observation="route"` shares): Dijkstra (scipy)
   from the goal over an 8-connected grid whose cell cost grows as the clearance to the nearest hit or wall
   falls below `circumradius + margin_m` and is prohibitive below `lethal_m`, recomputed only when the map
   changed.
3. **Pure pursuit** along the cost-to-go's route from the robot's cell: TG faces the route point
   `lookahead_m` ahead (as the true-map expert does), clipped to +/- max_turn_deg.
4. **Safety filter**, the proper way out: the motion of that TG (the turn in place, sampled every 10 deg,
   then the advance and one step beyond) is checked against the hit points near the robot with the body
   rectangle grown by `safety_m`, and against the walls. When it touches, the safe TG nearest to it (5 deg
   steps) is taken instead; when none is safe with the margin, the margin is dropped; when none is safe at
   all, the pursuit TG is kept.

With `score_candidates=True` the teacher also scores every candidate TG of that 5 deg grid
(`candidate_scores`): the cost-to-go at the end of its motion (the turn, then two steps) and whether the
motion is clear with and without the margin. That is what cost-sensitive imitation learns from: the cost
of every choice, not only the teacher's one, so that a learner that cannot tell which side the teacher's
route takes is still told that both sides are good and straight ahead is not.

Units: metres, radians for poses (counter-clockwise from +x), TG in degrees, negative = turn left.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

import numpy as np
from numba import njit

from ugv_common.config import check_choice, check_positive
from ugv_gym.hits import Odometry, hit_mask
from ugv_gym.kinematics import Pose, paper_deg_to_ccw_rad
from ugv_gym.sensed_map import SensedMap
from ugv_gym.sensed_route import LETHAL_COST, SensedRoute

POSE_SOURCES = ("true", "odometry")
CANDIDATE_STEP_DEG = 5.0  # the candidate TGs of the safety filter and the scores, this far apart
_TURN_SAMPLE_DEG = 10.0
#: `last_choice` by `_first_clear`'s choice: the pursuit TG, a safe grid TG, or none clear (the pursuit TG kept).
_CHOICES = ("pursuit", "safety", "blocked")
#: Steps along a candidate's heading at whose end its cost-to-go is read (the horizon of the safety check).
_SCORE_STEPS = 2
#: Within this many cm the two sides of the obstacle memory count as equally free (`coached_deflection_deg`).
COACH_TIE_CM = 5.0
#: Coaching applies to turns of at least this much [deg] with an obstacle ahead (d2..d4) nearer than `COACH_NEAR_CM`.
COACH_MIN_TURN_DEG = 20.0
COACH_NEAR_CM = 50.0
#: A steering memory within this of straight [deg] turns to neither side (`memory_side`): a memory of one 5 deg
#: turn (1.25 deg) does not commit a manoeuvre, nor do four in a row (3.4 deg); one 25 deg turn (6.25 deg) does.
COACH_MEMORY_TIE_DEG = 5.0


def candidate_grid_deg(max_turn_deg: float) -> np.ndarray:
    """The candidate TGs [deg]: -max_turn_deg, then every `CANDIDATE_STEP_DEG` up to max_turn_deg."""
    return np.arange(-max_turn_deg, max_turn_deg + 1e-9, CANDIDATE_STEP_DEG)


def coached_deflection_deg(observations: np.ndarray, deflection_deg: np.ndarray, cost_to_go_m: np.ndarray,
                           clear_with_margin: np.ndarray, margin_m: float, tie_cm: float = COACH_TIE_CM,
                           min_turn_deg: float = COACH_MIN_TURN_DEG, near_cm: float = COACH_NEAR_CM,
                           side: np.ndarray | None = None) -> np.ndarray:
    """(n,) the teacher's TGs [deg] coached toward the side the learner's own six inputs favour.

    Imitation by coaching (He, Daume and Eisner, 2012): among the candidates the teacher rates about as good
    as its own choice, take the one the learner can represent. The side of the teacher's turns comes from
    its map and route, which d1..d5 and the goal bearing do not carry, so equal inputs get turns to both
    sides and squared-error imitation averages them to straight on. The rule, on the inputs alone: the
    freer side is the one whose two distances are larger on average (left d1, d2; right d4, d5) by more
    than `tie_cm` [cm]; within `tie_cm`, the goal bearing's side. Where the teacher turns by at least
    `min_turn_deg` toward the other side with an obstacle ahead (the smallest of d2..d4 below `near_cm`),
    and some candidate on the freer side is clear with the safety margin and costs at most `margin_m`
    [m of path] more than the teacher's own choice (the cost of the grid candidate nearest its TG), the TG
    becomes the cheapest of those (ties: the smaller turn). Mild turns and turns with nothing near ahead
    stay the teacher's: coaching those toward open space (measured) makes the learner wander and time out.

    Args:
        observations: (n, 6) d1..d5 [cm] and the goal bearing [deg, negative = left].
        deflection_deg: (n,) the teacher's TGs.
        cost_to_go_m, clear_with_margin: (n, K) the candidates' scores (`CandidateScores`), over
            `candidate_grid_deg` of some max turn (K odd, `CANDIDATE_STEP_DEG` apart).
        margin_m: how much more than its own choice the teacher may pay for the learner's side.
        tie_cm, min_turn_deg, near_cm: see above.
        side: (n,) the side to coach toward instead of the inputs' freer side (-1 left, 1 right, 0: none, the
            teacher's TG stays), e.g. the learner's own steering memory's (`memory_side`).
    """
    check_positive("margin_m", margin_m, allow_zero=True)
    check_positive("tie_cm", tie_cm, allow_zero=True)
    observations = np.atleast_2d(np.asarray(observations, dtype=np.float64))
    labels = np.atleast_1d(np.asarray(deflection_deg, dtype=np.float64))
    cost = np.atleast_2d(np.asarray(cost_to_go_m, dtype=np.float64))
    count, candidates = cost.shape
    max_turn = CANDIDATE_STEP_DEG * (candidates - 1) / 2
    grid = candidate_grid_deg(max_turn)
    left, right = observations[:, :2].mean(axis=1), observations[:, 3:5].mean(axis=1)
    if side is None:
        side = np.where(right > left + tie_cm, 1.0, np.where(left > right + tie_cm, -1.0, np.sign(observations[:, 5])))
    else:
        side = np.asarray(side, dtype=np.float64).reshape(count)
    nearest = np.clip(np.rint((labels + max_turn) / CANDIDATE_STEP_DEG).astype(int), 0, candidates - 1)
    own = cost[np.arange(count), nearest]
    eligible = np.atleast_2d(clear_with_margin) & (cost <= own[:, None] + margin_m) & (np.sign(grid)[None, :] == side[:, None])
    ahead = observations[:, 1:4].min(axis=1) < near_cm
    coach = ((np.abs(labels) >= max(min_turn_deg, CANDIDATE_STEP_DEG)) & ahead & (np.sign(labels) != side) & (side != 0)
             & eligible.any(axis=1))
    ranked = np.where(eligible, cost + 1e-9 * np.abs(grid)[None, :], np.inf)
    return np.where(coach, grid[np.argmin(ranked, axis=1)], labels)


def memory_side(memory_deg: np.ndarray, tie_deg: float = COACH_MEMORY_TIE_DEG) -> np.ndarray:
    """(n,) the side a steering memory m [deg] is turning to: -1 left, 1 right, 0 within `tie_deg` of straight."""
    memory = np.asarray(memory_deg, dtype=np.float64)
    return np.where(memory > tie_deg, 1.0, np.where(memory < -tie_deg, -1.0, 0.0))


@dataclass(frozen=True)
class CandidateScores:
    """The teacher's view of every candidate TG at one state (arrays over the candidates, 5 deg apart).

    Attributes:
        deflection_deg: (K,) the candidate TGs [deg], -max_turn_deg .. max_turn_deg.
        cost_to_go_m: (K,) the cost-to-go [m of clearance-weighted path] at the end of the candidate's turn and
            two steps, from the teacher's Dijkstra on the sensed map (bilinear between cell centres).
        clear_with_margin: (K,) the motion keeps the body grown by `safety_m` off every sensed point and wall.
        clear: (K,) the motion keeps the bare body off them.
    """

    deflection_deg: np.ndarray
    cost_to_go_m: np.ndarray
    clear_with_margin: np.ndarray
    clear: np.ndarray


@dataclass(frozen=True)
class SensedExpertConfig:
    """Settings of the sensed-map teacher (lengths in metres, angles in degrees).

    Attributes:
        pose_source: "true" (hits placed by the true pose) or "odometry" (dead reckoning with the compass,
            `ugv_gym.hits.Odometry`: the env's compass noise and bias enter the map and the pursuit).
        cell_m: grid spacing of the cost-to-go.
        margin_m: clearance beyond the circumradius below which a cell starts to cost more. 0.115 m:
            measured on validation fields for the learner on the route observation (README, "A better
            teacher"): wider margins raise the teacher's success and lengthen the paths (SPL).
        lethal_m: clearance below which a cell is prohibitive: the circumradius, inside which the turn in
            place can sweep a corner into the hit.
        clearance_weight: how steeply the cost grows inside the margin (cost 1 + weight at `lethal_m`).
        lookahead_m: pure-pursuit look-ahead along the route.
        safety_m: growth of the body rectangle in the safety filter.
        extend_m: the map's surface extensions (`SensedMap`): a surface one beam followed over two steps is
            continued this far past the newest hit, for the safety filter only (0: off).
        max_range_cm, join_m, arc_half_angle_deg: the map's (`SensedMap`).
        coach_margin_m: None (off), or `predict` coaches its TG toward the side the learner's inputs (the
            observation it is given) favour, paying at most this much more [m of path]
            (`coached_deflection_deg`; the candidates are scored for it).
    """

    pose_source: str = "true"
    cell_m: float = 0.05
    margin_m: float = 0.115
    lethal_m: float = 0.19
    clearance_weight: float = 100.0
    lookahead_m: float = 0.25
    safety_m: float = 0.03
    extend_m: float = 0.0
    max_range_cm: float = 150.0
    join_m: float = 0.2
    arc_half_angle_deg: float = 0.0
    coach_margin_m: float | None = None

    def __post_init__(self) -> None:
        check_choice("pose_source", self.pose_source, POSE_SOURCES)
        if self.coach_margin_m is not None:
            check_positive("coach_margin_m", self.coach_margin_m, allow_zero=True)
        for name in ("cell_m", "lethal_m", "lookahead_m", "max_range_cm"):
            check_positive(name, getattr(self, name))
        for name in ("margin_m", "clearance_weight", "safety_m", "extend_m", "join_m", "arc_half_angle_deg"):
            check_positive(name, getattr(self, name), allow_zero=True)


@njit(cache=True)
def _motion_clear(x0: float, y0: float, heading: float, turn: float, fractions: np.ndarray, advances: np.ndarray,
                  points: np.ndarray, half_l: float, half_w: float, width: float, height: float) -> bool:
    """Whether the turn [rad] (sampled at `fractions` of it), then each of `advances` [m] along the final heading,
    keep the body rectangle (half sizes [m]) off every point (k, 2) and inside the field."""
    final = heading + turn
    cos_final, sin_final = np.cos(final), np.sin(final)
    for s in range(len(fractions) + len(advances)):
        if s < len(fractions):
            theta, x, y = heading + turn * fractions[s], x0, y0
        else:
            theta = final
            x, y = x0 + cos_final * advances[s - len(fractions)], y0 + sin_final * advances[s - len(fractions)]
        cos, sin = np.cos(theta), np.sin(theta)
        corner_x = abs(cos) * half_l + abs(sin) * half_w
        corner_y = abs(sin) * half_l + abs(cos) * half_w
        if not (x - corner_x >= 0 and x + corner_x <= width and y - corner_y >= 0 and y + corner_y <= height):
            return False
        for k in range(points.shape[0]):
            dx, dy = points[k, 0] - x, points[k, 1] - y
            if abs(dx * cos + dy * sin) <= half_l and abs(-dx * sin + dy * cos) <= half_w:
                return False
    return True


@njit(cache=True)
def _clear_motions(x0: float, y0: float, heading: float, turns: np.ndarray, fractions: np.ndarray, advances: np.ndarray,
                   points: np.ndarray, half_l: float, half_w: float, width: float, height: float) -> np.ndarray:
    """(c,) `_motion_clear` of each turn [rad]."""
    out = np.empty(len(turns), dtype=np.bool_)
    for c in range(len(turns)):
        out[c] = _motion_clear(x0, y0, heading, turns[c], fractions, advances, points, half_l, half_w, width, height)
    return out


@njit(cache=True)
def _first_clear(x0: float, y0: float, heading: float, pursuit_deg: float, pursuit_turn: float, grid_deg: np.ndarray,
                 grid_turns: np.ndarray, fractions: np.ndarray, advances: np.ndarray, near: np.ndarray, half_l: float,
                 half_w: float, margins: np.ndarray, width: float, height: float) -> tuple[int, float]:
    """The safety filter's choice: (0 the pursuit, 1 a grid candidate, 2 none clear) and its TG [deg].

    The candidates are the pursuit TG (turn `pursuit_turn` [rad]), then the grid's (`grid_deg`, turns
    `grid_turns` [rad]) nearest it first (a stable order: ties keep the grid's); the first whose motion is clear
    of the map's points near the robot (`near`, from `SensedMap.points_near`) with the body grown by each of
    `margins` in turn [m] is taken. None clear: the pursuit TG. The same choice as `_clear_motions` over every
    candidate, which this stops at the first clear one."""
    order = np.argsort(np.abs(grid_deg - pursuit_deg), kind="mergesort")
    for margin in margins:
        if _motion_clear(x0, y0, heading, pursuit_turn, fractions, advances, near, half_l + margin, half_w + margin,
                         width, height):
            return 0, pursuit_deg
        for c in order:
            if _motion_clear(x0, y0, heading, grid_turns[c], fractions, advances, near, half_l + margin, half_w + margin,
                             width, height):
                return 1, grid_deg[c]
    return 2, pursuit_deg


@njit(cache=True)
def _bilinear_cost(fx: np.ndarray, fy: np.ndarray, cost_to_go: np.ndarray, rows: int, cols: int, cell_m: float,
                   unreachable: float) -> np.ndarray:
    """(c,) the cost-to-go [m] at grid coordinates (fx, fy) [cells, 0 at the first cell's centre], bilinear
    between the four cell centres around each (clipped to the grid); `cost_to_go` (rows * cols,) is in cells,
    and an unreachable (infinite) cell counts `unreachable` [m]."""
    out = np.empty(len(fx))
    for c in range(len(fx)):
        x0 = min(max(int(np.floor(fx[c])), 0), cols - 2)
        y0 = min(max(int(np.floor(fy[c])), 0), rows - 2)
        tx, ty = min(max(fx[c] - x0, 0.0), 1.0), min(max(fy[c] - y0, 0.0), 1.0)
        corners = np.empty(4)
        for k, index in enumerate((y0 * cols + x0, y0 * cols + x0 + 1, (y0 + 1) * cols + x0, (y0 + 1) * cols + x0 + 1)):
            value = cost_to_go[index] * cell_m
            corners[k] = value if np.isfinite(value) else unreachable
        out[c] = (1 - ty) * ((1 - tx) * corners[0] + tx * corners[1]) + ty * ((1 - tx) * corners[2] + tx * corners[3])
    return out


class SensedExpertController:
    """The sensed-map teacher with the common `predict()`, bound to one env whose readings it collects.

    Call `predict` (or `deflection_deg`) once per step: each call first adds the current step's readings
    (once per env step) and starts a fresh map at a new episode. The env's true layout is read only for its
    field size, start and goal.

    Args:
        env: a `UGVAvoid-v0` env (wrapped or not) in goal mode "point", or a vector env's robot
            (`ugv_gym.vector_env.UGVAvoidVectorEnv.robot`).
        config: a `SensedExpertConfig`; keyword overrides are its fields.
        score_candidates: also score every candidate TG at each decision (`candidate_scores`).
    """

    def __init__(self, env: Any, config: SensedExpertConfig | None = None, score_candidates: bool = False, **overrides: Any):
        self.env = env.unwrapped
        if getattr(self.env, "config", None) is None or self.env.config.goal_mode != "point":
            raise ValueError("env: the sensed-map teacher needs a UGVAvoid-v0 env in goal mode 'point'")
        if config is None:
            config = SensedExpertConfig(**overrides)
        elif overrides:
            from dataclasses import replace

            config = replace(config, **overrides)
        self.config = config
        body = self.env.body
        self.half_length, self.half_width = body.length_m / 2, body.width_m / 2
        self.circumradius = body.circumradius_m
        self.max_turn_deg = float(self.env.config.max_turn_deg)
        self.step_length_m = float(self.env.config.step_length_m)
        self.planner: SensedRoute | None = None
        self._layout = None
        self._step = -1
        self._pursuit_deg = 0.0  # the pursuit bearing at the readings of step `_step` (`observe`)
        self._odometry = Odometry(1)
        self._replans_before = 0
        self.last_choice = "pursuit"
        self.score_candidates = bool(score_candidates) or config.coach_margin_m is not None
        self.candidates_deg = candidate_grid_deg(self.max_turn_deg)
        self._candidate_turns = np.asarray(paper_deg_to_ccw_rad(self.candidates_deg), dtype=float)
        self._margins = np.array([config.safety_m, 0.0])  # the safety filter's, in turn: with the margin, then without
        self._scores: CandidateScores | None = None
        self._advances = np.array([0.5, 1.0, 2.0]) * self.step_length_m  # the advance, sampled, and one step beyond
        self._turn_fractions = np.linspace(0.0, 1.0, max(2, math.ceil(self.max_turn_deg / _TURN_SAMPLE_DEG) + 1))  # of the turn, sampled

    def __repr__(self) -> str:
        return f"SensedExpertController({self.config})"

    # -- episode and readings -------------------------------------------------------------------------
    def reset(self) -> None:
        """Forget every reading: a fresh map of the env's current field."""
        env, c = self.env, self.config
        layout = env.layout
        if self.planner is not None:
            self._replans_before += self.planner.replans
        # Scoring reads the whole cost-to-go at every decision: its replans solve every cell at once.
        self.planner = SensedRoute(layout.width, layout.height, layout.goal, env.body, c, solve_whole=self.score_candidates)
        self._layout = layout
        self._step = -1
        self._scores = None
        start = np.array([[layout.start.x, layout.start.y, 0.0]])
        self._odometry.reset(slice(None), start, np.array([env.measurement.heading_rad]))

    def pose(self) -> Pose:
        """The pose the teacher believes: the true one, or the odometry estimate."""
        if self.config.pose_source == "true":
            return self.env.world.pose
        x, y, heading = self._odometry.poses[0]
        return Pose(float(x), float(y), float(heading))

    def observe(self) -> None:
        """Add the env's current readings to the map (once per env step; a new episode starts a new map)."""
        env = self.env
        if env.world is None:
            raise RuntimeError("env: call reset() before predict()")
        if env.layout is not self._layout or env.steps < self._step or (env.steps == 0 and self._step > 0):
            self.reset()
        if env.steps == self._step:
            return
        measurement = env.measurement
        if self.config.pose_source == "odometry" and env.steps > 0:
            self._odometry.advance(self.step_length_m * (env.steps - max(self._step, 0)), np.array([measurement.heading_rad]))
        self._step = env.steps
        # The readings and the pursuit bearing in one step of the route (one compiled call where it is
        # `batchable`): the same map and bearing as `add_readings` then `pursuit_bearing_deg` (tested).
        x, y, heading = self.pose()
        distance_cm = np.asarray(measurement.distances_cm, dtype=float).reshape(5)
        no_reading = measurement.details.get("fusion_no_reading")
        hits = hit_mask(distance_cm, None if no_reading is None else np.asarray(no_reading).reshape(5), self.config.max_range_cm)
        angle = np.array([heading])
        self._pursuit_deg = self.planner.step_bearing_deg(x, y, heading, float(np.cos(angle)[0]), float(np.sin(angle)[0]),
                                                          distance_cm, hits)

    @property
    def map(self) -> SensedMap | None:
        """The sensed map of the current episode (None before the first reset)."""
        return None if self.planner is None else self.planner.map

    @property
    def replans(self) -> int:
        """Dijkstra runs of this teacher so far, over all its episodes."""
        return self._replans_before + (0 if self.planner is None else self.planner.replans)

    # -- planning -------------------------------------------------------------------------------------
    def deflection_deg(self) -> float:
        """The teacher's TG [deg] at the env's current state (adds the current readings first)."""
        self.observe()
        pursuit = min(max(self._pursuit_deg, -self.max_turn_deg), self.max_turn_deg)
        return self._safe_deflection(self.pose(), pursuit)

    def _safe_deflection(self, pose: Pose, pursuit_deg: float) -> float:
        """The pursuit TG if its motion is clear of the sensed hits, else the nearest clear TG (`_first_clear`)."""
        sensed, margins, layout = self.map, self._margins, self.env.layout
        reach = self.circumradius + 2 * self.step_length_m + self.config.safety_m
        points = sensed.points_near(pose.x, pose.y, reach, extensions=True)  # the decision's and the scores'
        choice, deflection = _first_clear(pose.x, pose.y, pose.heading, pursuit_deg, paper_deg_to_ccw_rad(pursuit_deg),
                                          self.candidates_deg, self._candidate_turns, self._turn_fractions, self._advances,
                                          points, self.half_length, self.half_width, margins, float(layout.width),
                                          float(layout.height))
        self.last_choice = _CHOICES[choice]
        if self.score_candidates:
            grid = self.candidates_deg
            flags = [self._clear(pose, points, margin) for margin in margins]
            self._scores = CandidateScores(grid, self._cost_to_go_after(pose), flags[0], flags[1])
        return float(deflection)

    def candidate_scores(self) -> CandidateScores:
        """The scores of every candidate TG at the last decision (`score_candidates=True`)."""
        if self._scores is None:
            raise RuntimeError("candidate_scores: build the teacher with score_candidates=True and call deflection_deg first")
        return self._scores

    def _cost_to_go_after(self, pose: Pose) -> np.ndarray:
        """(K,) the cost-to-go [m] at the end of each grid candidate's turn and `_SCORE_STEPS` steps, bilinear
        between the cell centres of the last Dijkstra (unreachable cells: the lethal cost over the field's
        diagonal)."""
        sensed = self.map
        self.planner.ensure_planned(pose)
        headings = pose.heading + self._candidate_turns
        reach = _SCORE_STEPS * self.step_length_m
        fx = (pose.x + reach * np.cos(headings)) / sensed.cell_m - 0.5  # numpy's cosine and sine, as ever
        fy = (pose.y + reach * np.sin(headings)) / sensed.cell_m - 0.5
        return _bilinear_cost(fx, fy, self.planner.cost_to_go, *sensed.shape, sensed.cell_m,
                              LETHAL_COST * math.hypot(sensed.width_m, sensed.height_m))

    def _clear(self, pose: Pose, points: np.ndarray, margin: float) -> np.ndarray:
        """(K,) whether each grid candidate's turn (sampled every `_TURN_SAMPLE_DEG` of the largest), advance and
        one step beyond keep the body grown by `margin` [m] off every point and inside the field."""
        layout = self.env.layout
        return _clear_motions(pose.x, pose.y, pose.heading, self._candidate_turns, self._turn_fractions, self._advances,
                              points, self.half_length + margin, self.half_width + margin, float(layout.width),
                              float(layout.height))

    # -- the common call ------------------------------------------------------------------------------
    def predict(self, observation: np.ndarray, state: Any = None, episode_start: Any = None,
                deterministic: bool = True) -> tuple[np.ndarray, Any]:
        """The action for the bound env's current state (see `ExpertController.predict`)."""
        shape = np.shape(observation)
        if shape != (6,):
            raise ValueError(f"observation: expected shape (6,), got {shape}; the teacher reads the one env it is bound to")
        if self.env.world is None:
            raise RuntimeError("env: call reset() before predict()")
        if bool(np.any(episode_start)) and self._step != self.env.steps:
            self.reset()
        deflection = self.deflection_deg()
        if self.config.coach_margin_m is not None:
            scores = self.candidate_scores()
            deflection = float(coached_deflection_deg(observation, np.array([deflection]), scores.cost_to_go_m[None],
                                                      scores.clear_with_margin[None], self.config.coach_margin_m)[0])
        return np.array([deflection / self.max_turn_deg], dtype=np.float32).clip(-1.0, 1.0), state
