"""The obstacle memory (`ugv_gym.obstacle_memory.ObstacleMemory`) ported to C, for a robot whose controller
reads `observation="memory"` (the shipped `fnn`).

`obstacle_memory_c(config, body)` writes the C of one robot's memory with the settings of `config` and the
sensor mounts of `body` as constants; `export-fnn --format c` puts it in the same header + source pair as
the controller when the model reads the memory. It is a line-by-line port of the two kernels of a step
(`_remember`, `_nearest_per_sector`: the same odometry, ring buffer, age and distance limits, sector rule
and mount distances) for one robot, kept beside the module it ports so that a change there is seen here;
tests/ugv_avoid/test_obstacle_memory_c.py holds the two to each other on long random runs (turns, far readings,
no-reading flags), and tests/ugv_avoid/test_export_cli.py runs the whole exported pair through a simulated episode.

Unlike the FNN and the fusion, the memory needs libm: `cos`/`sin` of the heading once a step, `atan2` and
`sqrt` once per remembered hit (link with -lm). Arithmetic is in `ugv_memory_real`: float, or double where
`UGV_MEMORY_DOUBLE` is defined when compiling (then the C matches Python to rounding).

This module writes text only; it imports neither torch nor fnn_torch (ugv_gym must not).
"""

from __future__ import annotations

import math

import numpy as np

from ugv_gym.geometry import RobotBody
from ugv_gym.hits import NEAR_EVIDENCE_CM, BeamGeometry
from ugv_gym.obstacle_memory import ObstacleMemoryConfig


def _real(value: float) -> str:
    """A constant in the C's `ugv_memory_real`: the double's shortest repr, cast."""
    if not math.isfinite(value):
        raise ValueError(f"memory export: {value!r} is not finite")
    return f"UGV_M({float(value)!r})"


def _rows(array: np.ndarray) -> str:
    return ", ".join("{ " + ", ".join(_real(v) for v in row) + " }" for row in np.asarray(array, dtype=float))


def obstacle_memory_c(config: ObstacleMemoryConfig, body: RobotBody) -> tuple[str, str]:
    """The C of one robot's obstacle memory with `config`'s settings and `body`'s sensor mounts.

    Returns:
        (header text, source text); deterministic.
    """
    beams = BeamGeometry(body)
    groups = len(beams.angles_rad)
    angles = beams.angles_rad
    first, spacing = float(angles[0]), float((angles[-1] - angles[0]) / (groups - 1))
    if not np.allclose(np.diff(angles), spacing):
        raise ValueError("memory export: the sensor directions must be evenly spaced")
    # The sector index rounds (bearing - first) / spacing to the nearest integer; shifting by a whole number
    # large enough that the value is positive for any bearing in [-pi, pi] makes a cast to int a floor.
    shift = math.ceil((math.pi + abs(first)) / abs(spacing)) + 1
    header = f"""\
/* The obstacle memory of one robot (ugv_gym.obstacle_memory.ObstacleMemory, ported): d1..d5 become the
 * nearest obstacle in each sensor's sector, from the current fused readings and the hits of the last
 * {config.max_age_steps} control steps carried along by odometry. Call order each control step, after the fusion:
 *     ugv_memory_observe(&memory, fused_cm, no_reading, compass_rad, advanced_m, d);  then d -> fnn_steer in[0..4].
 *   fused_cm[5]    the fused distance of each group [cm] before any clip (ugv_pair_result.distance_cm).
 *   no_reading[5]  ugv_pair_result.no_reading of each group (nonzero: no valid reading), or NULL (ideal sensors).
 *                  Such a value is a hit only at or below {NEAR_EVIDENCE_CM:g} cm (the infrared's "nearer" evidence).
 *   compass_rad    the compass heading after the step [rad, counter-clockwise from +x; a reading h in degrees
 *                  is h * 0.017453292519943295].
 *   advanced_m     the step length commanded since the last call [m] (0 on the first call of a run).
 *   d[5]           out: the nearest obstacle per sector [cm], the smaller of the reading and the memory.
 * A reading below {config.max_range_cm:g} cm is a hit, placed at its distance along its beam from the mount by the
 * dead-reckoned pose (the commanded step along the compass heading). Hits older than {config.max_age_steps} steps, or
 * farther than {config.max_distance_m:g} m from the body centre, are left out; a hit belongs to the sector of the sensor
 * direction nearest its bearing from the body centre, within +/-{config.sector_half_width_deg:g} deg, and its distance
 * is taken from that sensor's mount. Call ugv_memory_reset at the start of each run.
 * Needs libm (cos/sin once a step, atan2 and sqrt per hit: link with -lm). Arithmetic in ugv_memory_real:
 * float, or double where UGV_MEMORY_DOUBLE is defined when compiling. */
#ifdef UGV_MEMORY_DOUBLE
typedef double ugv_memory_real;
#else
typedef float ugv_memory_real;
#endif

#define UGV_MEMORY_GROUPS {groups}
#define UGV_MEMORY_MAX_AGE {config.max_age_steps} /* control steps a hit is remembered */
#define UGV_MEMORY_CAPACITY (UGV_MEMORY_GROUPS * UGV_MEMORY_MAX_AGE)

typedef struct {{
    ugv_memory_real x[UGV_MEMORY_CAPACITY]; /* remembered hits [m], odometry frame */
    ugv_memory_real y[UGV_MEMORY_CAPACITY];
    long stamp[UGV_MEMORY_CAPACITY];        /* the step each was recorded at */
    unsigned char live[UGV_MEMORY_CAPACITY]; /* 0: an empty slot */
    long steps;                             /* control steps since the reset */
    ugv_memory_real pose[3];                /* dead-reckoned x [m], y [m], heading [rad] */
}} ugv_memory;

/* ugv_memory_reset: forget every hit; odometry starts at (start_x_m, start_y_m) with the compass heading. */
void ugv_memory_reset(ugv_memory *memory, ugv_memory_real start_x_m, ugv_memory_real start_y_m,
                      ugv_memory_real compass_rad);

/* ugv_memory_observe: one control step (see above). */
void ugv_memory_observe(ugv_memory *memory, const ugv_memory_real fused_cm[UGV_MEMORY_GROUPS],
                        const unsigned char *no_reading, ugv_memory_real compass_rad, ugv_memory_real advanced_m,
                        ugv_memory_real d[UGV_MEMORY_GROUPS]);
"""
    source = f"""\
#define UGV_M(x) ((ugv_memory_real)(x))
#ifdef UGV_MEMORY_DOUBLE
#define UGV_COS cos
#define UGV_SIN sin
#define UGV_ATAN2 atan2
#define UGV_SQRT sqrt
#else
#define UGV_COS cosf
#define UGV_SIN sinf
#define UGV_ATAN2 atan2f
#define UGV_SQRT sqrtf
#endif

/* The body's sensor mounts [m] (body frame: x forward, y left) and beam directions, d1..d5. */
static const ugv_memory_real ugv_memory_mount[UGV_MEMORY_GROUPS][2] = {{ {_rows(beams.mounts)} }};
static const ugv_memory_real ugv_memory_direction[UGV_MEMORY_GROUPS][2] = {{ {_rows(beams.directions)} }};
static const ugv_memory_real ugv_memory_angle[UGV_MEMORY_GROUPS] = {{ {", ".join(_real(a) for a in angles)} }}; /* [rad], counter-clockwise */

void ugv_memory_reset(ugv_memory *memory, ugv_memory_real start_x_m, ugv_memory_real start_y_m,
                      ugv_memory_real compass_rad)
{{
    int j;
    for (j = 0; j < UGV_MEMORY_CAPACITY; ++j) {{
        memory->live[j] = 0;
        memory->stamp[j] = 0;
        memory->x[j] = memory->y[j] = UGV_M(0.0);
    }}
    memory->steps = 0;
    memory->pose[0] = start_x_m;
    memory->pose[1] = start_y_m;
    memory->pose[2] = compass_rad;
}}

void ugv_memory_observe(ugv_memory *memory, const ugv_memory_real fused_cm[UGV_MEMORY_GROUPS],
                        const unsigned char *no_reading, ugv_memory_real compass_rad, ugv_memory_real advanced_m,
                        ugv_memory_real d[UGV_MEMORY_GROUPS])
{{
    ugv_memory_real cos_h, sin_h;
    long base;
    int g, j;

    /* _remember: advance the odometry by the commanded step along the compass, store this step's hits. */
    if (advanced_m > UGV_M(0.0)) {{
        memory->steps += 1;
        memory->pose[0] += advanced_m * UGV_COS(compass_rad);
        memory->pose[1] += advanced_m * UGV_SIN(compass_rad);
        memory->pose[2] = compass_rad;
    }}
    cos_h = UGV_COS(memory->pose[2]);
    sin_h = UGV_SIN(memory->pose[2]);
    base = (memory->steps % UGV_MEMORY_MAX_AGE) * UGV_MEMORY_GROUPS;
    for (g = 0; g < UGV_MEMORY_GROUPS; ++g) {{
        const ugv_memory_real reading = fused_cm[g];
        const ugv_memory_real reach_m = (reading < UGV_M(1e6) ? reading : UGV_M(1e6)) / UGV_M(100.0);
        const ugv_memory_real bx = ugv_memory_mount[g][0] + reach_m * ugv_memory_direction[g][0];
        const ugv_memory_real by = ugv_memory_mount[g][1] + reach_m * ugv_memory_direction[g][1];
        const long slot = base + g;
        int hit = reading < {_real(config.max_range_cm)};
        if (no_reading != 0 && no_reading[g] && !(reading <= {_real(NEAR_EVIDENCE_CM)})) {{
            hit = 0;
        }}
        memory->x[slot] = bx * cos_h - by * sin_h + memory->pose[0];
        memory->y[slot] = bx * sin_h + by * cos_h + memory->pose[1];
        memory->stamp[slot] = memory->steps;
        memory->live[slot] = (unsigned char)hit;
    }}

    /* _nearest_per_sector: the nearest live hit in each sector [cm], then the smaller of it and the reading. */
    for (g = 0; g < UGV_MEMORY_GROUPS; ++g) {{
        d[g] = fused_cm[g];
    }}
    for (j = 0; j < UGV_MEMORY_CAPACITY; ++j) {{
        ugv_memory_real dx, dy, along, across, bearing, ex, ey, distance;
        int sector;
        if (!memory->live[j] || memory->steps - memory->stamp[j] > UGV_MEMORY_MAX_AGE - 1) {{
            continue;
        }}
        dx = memory->x[j] - memory->pose[0];
        dy = memory->y[j] - memory->pose[1];
        along = dx * cos_h + dy * sin_h; /* body frame: x forward, y left */
        across = dy * cos_h - dx * sin_h;
        if (along * along + across * across > {_real(config.max_distance_m * config.max_distance_m)}) {{
            continue;
        }}
        bearing = UGV_ATAN2(across, along); /* counter-clockwise from the heading */
        /* the nearest sensor direction: (bearing - first) / spacing rounded, as a floor of a positive value */
        sector = (int)((bearing - {_real(first)}) / {_real(spacing)} + {_real(shift + 0.5)}) - {shift};
        if (sector < 0 || sector >= UGV_MEMORY_GROUPS) {{
            continue;
        }}
        if ((bearing > ugv_memory_angle[sector] ? bearing - ugv_memory_angle[sector] : ugv_memory_angle[sector] - bearing)
            > {_real(math.radians(config.sector_half_width_deg))}) {{
            continue;
        }}
        ex = along - ugv_memory_mount[sector][0];
        ey = across - ugv_memory_mount[sector][1];
        distance = UGV_SQRT(ex * ex + ey * ey) * UGV_M(100.0);
        if (distance < d[sector]) {{
            d[sector] = distance;
        }}
    }}
}}
"""
    return header, source
