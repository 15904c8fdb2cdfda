"""The C99 header + source pair of an FNN: the paper's FNN from its equations, the behaviour FNN from its trace.

The C is float32, with no heap, no state except the behaviour FNN's steering memory, and no library call
(``fabsf`` is its only function from ``<math.h>``, and compilers inline it). It is deterministic: the same
model gives the same bytes (no dates, no paths; floats in the shortest decimal that reads back as the same
float32). Extra code for the robot (the pair fusion of ``ugv_gym.fusion_c``) joins the pair as a
:class:`CSection`.
"""

from __future__ import annotations

import re
from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fnn_torch.behaviour import BehaviourFusionFNN
from fnn_torch.export.model_info import (FORMAT, check_model, describe, has_memory, model_fingerprint,
                                         reads_obstacle_memory)
from fnn_torch.export.tracing import BOOLEAN_OPS, INPUT_NAMES, trace_behaviour
from fnn_torch.fnn import FuzzyNeuralNetwork
from fnn_torch.grid_fnn import SET_LABELS, GridFNN
from fnn_torch.membership import BEARING_DOMAIN_DEG, DISTANCE_DOMAIN, DISTANCE_UNITS
from fnn_torch.parameters import (BEARING_CENTRE_NAMES, BEARING_WIDTH_NAME, DISTANCE_WIDTH_NAMES, FAR_CENTRE_NAMES,
                                  NEAR_CENTRE_NAMES, OUTPUT_NAMES)
from fnn_torch.policy import MAX_DEFLECTION_DEG
from fnn_torch.rules import NUM_DISTANCE_COMBINATIONS


@dataclass(frozen=True)
class CSection:
    """More C for the same header + source pair (e.g. the pair fusion); plain text, placed after the FNN.

    Attributes:
        title: one line naming the part, for the banner.
        header: declarations for the header (types, prototypes, documentation comments).
        source: definitions for the source file (may rely on ``<math.h>``, already included).
        libraries: what the part needs beyond the controller's freestanding C (e.g. "libm: cos, sin"), for
            the banner; empty: nothing.
    """

    title: str
    header: str
    source: str
    libraries: str = ""


@dataclass(frozen=True)
class CExport:
    """The generated pair: ``header`` is written to ``<stem>.h``, ``source`` to ``<stem>.c``."""

    stem: str
    header: str
    source: str


def c_float(value: float) -> str:
    """A float32 C literal: the shortest decimal that reads back as the same float32 (so the text is the
    value, and the same value always gives the same text)."""
    single = np.float32(value)
    if not np.isfinite(single):
        raise ValueError(f"export: {value!r} is not a finite float32")
    magnitude = abs(float(single))
    if magnitude != 0.0 and not 1e-4 <= magnitude < 1e7:
        text = np.format_float_scientific(single, unique=True, trim="0")
    else:
        text = np.format_float_positional(single, unique=True, trim="0")
    return text.replace("e+", "e") + "f"


def _identifier(stem: str) -> str:
    return re.sub(r"[^0-9A-Za-z]", "_", stem).upper()


# ------------------------------------------------------------------------------------------ the paper's FNN in C
def _c_list(values: Sequence[float]) -> str:
    return "{ " + ", ".join(c_float(v) for v in values) + " }"


def _paper_fnn_c(model: FuzzyNeuralNetwork) -> tuple[str, str]:
    """(header part, source part) of the paper's FNN."""
    values = model.parameter_values()
    scale = DISTANCE_UNITS[model.distance_unit]
    low, high = DISTANCE_DOMAIN
    bearing_low, bearing_high = BEARING_DOMAIN_DEG
    header = f"""\
/* fnn_steer: the deflection TG [deg] for one observation; stateless and reentrant.
 *   in[0..4]  d1..d5: fused distance of the left (-90 deg), left-front (-45), front (0), right-front (+45)
 *             and right (+90 deg) sensor group [cm]; each is clipped to {low:g}..{high:g} {model.distance_unit}
 *             (the paper: farther than {high:g} reads as {high:g}).
 *   in[5]     theta: bearing of the goal relative to the heading [deg], negative = goal to the left; clipped
 *             to {bearing_low:g}..{bearing_high:g}.
 *   returns   TG [deg], negative = turn left (counter-clockwise); 0 where no rule fires. Inputs must be
 *             finite (a NaN propagates to the output). */
float fnn_steer(const float in[6]);

/* fnn_reset: nothing to reset (this FNN has no memory); kept so firmware can treat both FNN kinds alike. */
void fnn_reset(void);
"""
    consequent_rows = []
    if model.consequents == "shared":
        table_name, table_type = "fnn_rule_consequent", "unsigned char"
        table_values = [str(label) for label in model.rule_base.deflection_index.tolist()]
        rule_output = "fnn_output[fnn_rule_consequent[rule]]"
    else:
        table_name, table_type = "fnn_rule_output", "float"
        table_values = [c_float(v) for v in model.rule_outputs.detach().double().tolist()]
        rule_output = "fnn_rule_output[rule]"
    width = max(len(v) for v in table_values)
    for index, (value, rule) in enumerate(zip(table_values, model.rule_base)):
        consequent_rows.append(f"    {value + ',':<{width + 1}} /* {index:3d}: {rule} */")
    outputs = ""
    if model.consequents == "shared":
        outputs = (f"/* Output singletons w1..w5 of TL, TLF, ST, TRF, TR [deg] (Eq. 13, shared by the rules with the label). */\n"
                   f"static const float fnn_output[5] = {_c_list([values[n] for n in OUTPUT_NAMES])};\n")
        table_comment = "consequent label of each rule (0..4 = TL, TLF, ST, TRF, TR)"
    else:
        table_comment = "output singleton of each rule [deg] (per-rule consequents)"
    if model.triangle == "half_width":
        triangle = "bearing[k] = value > 0.0f ? value : 0.0f;"
        triangle_comment = "Eq. 10 with half-width sigma6: support c +/- sigma6"
    else:
        triangle = "bearing[k] = offset < 0.5f * fnn_bearing_width ? value : 0.0f;"
        triangle_comment = "Eq. 10 read literally: support c +/- sigma6 / 2, a jump from 0.5 to 0 at its edges"
    scaled = "in[i]" if scale == 1.0 else f"in[i] * {c_float(scale)}"
    source = f"""\
/* The paper's parameter names (Tables 2-3) are given beside each array. Distances in {model.distance_unit}
 * (the 0..100 domain), angles in degrees. */
static const float fnn_near_centre[5] = {_c_list([values[n] for n in NEAR_CENTRE_NAMES])}; /* {', '.join(NEAR_CENTRE_NAMES)} */
static const float fnn_far_centre[5] = {_c_list([values[n] for n in FAR_CENTRE_NAMES])}; /* {', '.join(FAR_CENTRE_NAMES)} */
static const float fnn_distance_width[5] = {_c_list([values[n] for n in DISTANCE_WIDTH_NAMES])}; /* {', '.join(DISTANCE_WIDTH_NAMES)} */
static const float fnn_bearing_centre[5] = {_c_list([values[n] for n in BEARING_CENTRE_NAMES])}; /* {', '.join(BEARING_CENTRE_NAMES)}: L, LF, FR, RF, R */
static const float fnn_bearing_width = {c_float(values[BEARING_WIDTH_NAME])}; /* {BEARING_WIDTH_NAME} */
{outputs}
/* The {len(model.rule_base)} rules in grid order (rule base sha256 {model.rule_base.fingerprint[:16]}): rule j = 5 c + k has
 * bearing set k (0..4 = L, LF, FR, RF, R) and the distance labels of the bits of c, d1 the most
 * significant (0 = N, 1 = F). The table holds the {table_comment}. */
static const {table_type} {table_name}[{len(model.rule_base)}] = {{
{chr(10).join(consequent_rows)}
}};

static float fnn_clip(float x, float low, float high)
{{
    return x < low ? low : (x > high ? high : x);
}}

float fnn_steer(const float in[6])
{{
    float degree[5][2]; /* N and F degree of d1..d5 (Eqs. 8-9) */
    float bearing[5];   /* degrees of L, LF, FR, RF, R (Eq. 10) */
    float bearing_sum = 0.0f;
    /* The sum of all {len(model.rule_base)} firing strengths factorises: prod_i (N_i + F_i) * sum_k bearing_k (the grid is full). */
    float denominator = 1.0f;
    float numerator = 0.0f;
    const float theta = fnn_clip(in[5], {c_float(bearing_low)}, {c_float(bearing_high)});
    int i, c, k;

    for (i = 0; i < 5; ++i) {{
        const float x = fnn_clip({scaled}, {c_float(low)}, {c_float(high)});
        const float slope = 1.0f / fnn_distance_width[i];
        degree[i][0] = fnn_clip(1.0f - (x - fnn_near_centre[i]) * slope, 0.0f, 1.0f); /* Eq. 8 */
        degree[i][1] = fnn_clip(1.0f - (fnn_far_centre[i] - x) * slope, 0.0f, 1.0f);  /* Eq. 9 */
        denominator *= degree[i][0] + degree[i][1];
    }}
    for (k = 0; k < 5; ++k) {{
        /* {triangle_comment} */
        const float offset = fabsf(theta - fnn_bearing_centre[k]);
        const float value = 1.0f - offset * (1.0f / fnn_bearing_width);
        {triangle}
        bearing_sum += bearing[k];
    }}
    denominator *= bearing_sum;
    if (denominator == 0.0f) {{
        return 0.0f; /* no rule fires: straight on (as fnn_torch.inference) */
    }}
    /* Eqs. 11-13: strength of combination c (product AND), times the bearing-weighted outputs of its five rules. */
    for (c = 0; c < {NUM_DISTANCE_COMBINATIONS}; ++c) {{
        const float strength = degree[0][(c >> 4) & 1] * degree[1][(c >> 3) & 1] * degree[2][(c >> 2) & 1]
                               * degree[3][(c >> 1) & 1] * degree[4][c & 1];
        float weighted = 0.0f;
        if (strength == 0.0f) {{
            continue; /* most combinations do not fire: a distance is rarely both N and F */
        }}
        for (k = 0; k < 5; ++k) {{
            const int rule = 5 * c + k;
            weighted += bearing[k] * {rule_output};
        }}
        numerator += strength * weighted;
    }}
    return numerator / denominator;
}}

void fnn_reset(void)
{{
}}
"""
    return header, source


# ------------------------------------------------------------------------------------------ the grown FNN in C
def _grid_fnn_c(model: GridFNN) -> tuple[str, str]:
    """(header part, source part) of the grown FNN (`fnn_torch.grid_fnn`): the same five layers over a full grid
    of `sets`^5 x (5 or 9) rules with one singleton each, evaluated as `GridFNN._evaluate` does."""
    values = model.values()
    sets = model.distance_sets
    labels = SET_LABELS[sets]
    combinations = sets**5
    low, high = DISTANCE_DOMAIN
    bearing_low, bearing_high = BEARING_DOMAIN_DEG
    bearing_labels = model.bearing_labels
    bearings = len(bearing_labels)
    if model.behind_set:  # the sets close the circle: theta keeps its range, offsets are taken along the circle
        theta_domain = ("measured along the circle (+/-180 deg is one direction; any\n"
                        " *             finite value is taken modulo 360; NaN or infinite: 0 returned)")
        # Whole turns off without libm (floorf is a library call at -Os on some targets): |theta| < 360 after
        # it, and two corrections each way bring theta - centre into [-180, 180) for any centre within +/-540.
        theta_value = ("in[5] > -1.0e6f && in[5] < 1.0e6f\n"
                       "        ? in[5] - 360.0f * (float)(int)(in[5] * (1.0f / 360.0f)) : in[5]")
        offset = ("const float along = theta - fnn_bearing_centre[k]; /* wrapped into [-180, 180) below */\n"
                  "        const float value = 1.0f - fabsf(fnn_wrap(fnn_wrap(along))) * (1.0f / fnn_bearing_width);")
        wrap = """
static float fnn_wrap(float angle)
{
    return angle >= 180.0f ? angle - 360.0f : (angle < -180.0f ? angle + 360.0f : angle);
}
"""
    else:
        wrap = ""
        theta_domain = f"clipped\n *             to {bearing_low:g}..{bearing_high:g}"
        theta_value = f"fnn_clip(in[5], {c_float(bearing_low)}, {c_float(bearing_high)})"
        offset = "const float value = 1.0f - fabsf(theta - fnn_bearing_centre[k]) * (1.0f / fnn_bearing_width);"
    if reads_obstacle_memory(model):
        distances = (f"""d1..d5: the nearest obstacle in the left (-90 deg), left-front (-45), front (0),
 *             right-front (+45) and right (+90 deg) sector [cm], from the obstacle memory (ugv_memory_observe,
 *             fed the fused readings, the compass and the step advanced; ugv_gym/obstacle_memory.py is the
 *             reference); each is clipped to {low:g}..{high:g} cm.""")
    else:
        distances = (f"""d1..d5: fused distance of the left (-90 deg), left-front (-45), front (0), right-front (+45)
 *             and right (+90 deg) sensor group [cm]; each is clipped to {low:g}..{high:g} cm.""")
    if getattr(model, "observation", "standard") == "route":
        theta = ("""theta: bearing of the point 0.25 m along the cheapest route to the goal over the robot's own
 *             sensed map, relative to the heading [deg], negative = to the left (the route planner runs beside
 *             this file: ugv_gym/sensed_route.py, fed the fused readings at the odometry pose)""")
    else:
        theta = "theta: bearing of the goal relative to the heading [deg], negative = goal to the left"
    header = f"""\
/* fnn_steer: the deflection TG [deg] for one observation; stateless and reentrant.
 *   in[0..4]  {distances}
 *   in[5]     {theta}; {theta_domain}.
 *   returns   TG [deg], negative = turn left (counter-clockwise); 0 where no rule fires; equal to GridFNN.forward,
 *             so not clipped: trained singletons may leave +/-{MAX_DEFLECTION_DEG:g}, and the turn commanded is TG clipped to
 *             +/-{MAX_DEFLECTION_DEG:g} deg (as the env's action). Inputs must be finite (a NaN distance propagates to the output, a NaN bearing gives 0). */
float fnn_steer(const float in[6]);

/* fnn_reset: nothing to reset (the FNN itself has no state); kept so firmware can treat every FNN kind alike. */
void fnn_reset(void);
"""
    outputs = values["rule_outputs"].reshape(combinations, bearings)
    width = max(len(c_float(v)) for v in outputs.ravel())
    rows = []
    for c, row in enumerate(outputs):
        digits = [(c // sets ** (4 - i)) % sets for i in range(5)]
        name = " ".join(f"d{i + 1}={labels[d]}" for i, d in enumerate(digits))
        cells = ", ".join(f"{c_float(v):>{width}}" for v in row)
        rows.append(f"    {{ {cells} }}, /* {c:3d}: {name} */")
    near = labels.index("N")  # the sets' indices: C, N, M, F as far as this model has them
    middle = ""
    middle_degree = ""
    if "C" in labels:
        middle += (f"static const float fnn_close_centre[5] = {_c_list(values['close_centre'])}; /* C centres */\n"
                   f"static const float fnn_close_width[5] = {_c_list(values['close_width'])}; /* C widths (Eq. 8) */\n")
        middle_degree += """
        degree[i][0] = fnn_clip(1.0f - (x - fnn_close_centre[i]) * (1.0f / fnn_close_width[i]), 0.0f, 1.0f); /* C: Eq. 8 */"""
    if "M" in labels:
        middle += (f"static const float fnn_mid_centre[5] = {_c_list(values['mid_centre'])}; /* M centres */\n"
                   f"static const float fnn_mid_width[5] = {_c_list(values['mid_width'])}; /* M half-widths (Eq. 10) */\n")
        middle_degree += f"""
        {{
            const float value = 1.0f - fabsf(x - fnn_mid_centre[i]) * (1.0f / fnn_mid_width[i]);
            degree[i][{near + 1}] = value > 0.0f ? value : 0.0f; /* M: Eq. 10, half-width reading */
        }}"""
    source = f"""\
/* The grown FNN's parameters (fnn_torch/grid_fnn.py): distances in cm (the 0..100 domain), angles in degrees. */
static const float fnn_near_centre[5] = {_c_list(values['near_centre'])}; /* N: c_i1 (Eq. 8) */
static const float fnn_far_centre[5] = {_c_list(values['far_centre'])}; /* F: c_i2 (Eq. 9) */
static const float fnn_distance_width[5] = {_c_list(values['width'])}; /* sigma_i of N and F */
{middle}static const float fnn_bearing_centre[{bearings}] = {_c_list(values['bearing_centre'])}; /* {", ".join(bearing_labels)} */
static const float fnn_bearing_width = {c_float(float(values['bearing_width']))}; /* sigma6 */

/* The {combinations * bearings} rule singletons [deg]: row c is the distance-set combination c = s1 {sets}^4 + s2 {sets}^3 + ... + s5
 * (s_i = 0..{sets - 1} = {", ".join(labels)} of d_i, d1 the most significant); columns are the bearing sets {", ".join(bearing_labels)}. */
static const float fnn_rule_output[{combinations}][{bearings}] = {{
{chr(10).join(rows)}
}};

static float fnn_clip(float x, float low, float high)
{{
    return x < low ? low : (x > high ? high : x);
}}
{wrap}
float fnn_steer(const float in[6])
{{
    float degree[5][{sets}]; /* {", ".join(labels)} degrees of d1..d5 */
    float bearing[{bearings}];   /* degrees of {", ".join(bearing_labels)} (Eq. 10) */
    float bearing_sum = 0.0f;
    /* The sum of all firing strengths factorises: prod_i sum_s degree[i][s] * sum_k bearing_k (the grid is full). */
    float denominator = 1.0f;
    float numerator = 0.0f;
    const float theta = {theta_value};
    int active[5][{sets}]; /* the nonzero sets of each distance */
    int fired[5];
    int a[5];
    int i, k;

    for (i = 0; i < 5; ++i) {{
        const float x = fnn_clip(in[i], {c_float(low)}, {c_float(high)});
        const float slope = 1.0f / fnn_distance_width[i];
        degree[i][{near}] = fnn_clip(1.0f - (x - fnn_near_centre[i]) * slope, 0.0f, 1.0f); /* N: Eq. 8 */
        degree[i][{sets - 1}] = fnn_clip(1.0f - (fnn_far_centre[i] - x) * slope, 0.0f, 1.0f); /* F: Eq. 9 */{middle_degree}
        {{
            float total = 0.0f;
            int s;
            for (s = 0; s < {sets}; ++s) {{
                total += degree[i][s];
            }}
            denominator *= total;
        }}
    }}
    for (k = 0; k < {bearings}; ++k) {{
        {offset}
        bearing[k] = value > 0.0f ? value : 0.0f; /* Eq. 10, half-width reading */
        bearing_sum += bearing[k];
    }}
    denominator *= bearing_sum;
    if (denominator == 0.0f) {{
        return 0.0f; /* no rule fires: straight on (as GridFNN) */
    }}
    /* Eqs. 11-13 over the combinations that fire (only they add to the sum): where neighbouring sets overlap
     * as at the Table 2 start, at most two sets of a distance are nonzero, so at most 2^5 of the {combinations}.
     * Each one's strength (product AND) times the bearing-weighted outputs of its {bearings} rules. */
    for (i = 0; i < 5; ++i) {{
        int s;
        fired[i] = 0;
        for (s = 0; s < {sets}; ++s) {{
            if (degree[i][s] != 0.0f) {{
                active[i][fired[i]++] = s;
            }}
        }}
    }}
    for (a[0] = 0; a[0] < fired[0]; ++a[0]) {{
        for (a[1] = 0; a[1] < fired[1]; ++a[1]) {{
            for (a[2] = 0; a[2] < fired[2]; ++a[2]) {{
                for (a[3] = 0; a[3] < fired[3]; ++a[3]) {{
                    for (a[4] = 0; a[4] < fired[4]; ++a[4]) {{
                        float strength = 1.0f;
                        float weighted = 0.0f;
                        int c = 0;
                        for (i = 0; i < 5; ++i) {{
                            const int s = active[i][a[i]];
                            strength *= degree[i][s];
                            c = c * {sets} + s; /* d1 the most significant */
                        }}
                        for (k = 0; k < {bearings}; ++k) {{
                            weighted += bearing[k] * fnn_rule_output[c][k];
                        }}
                        numerator += strength * weighted;
                    }}
                }}
            }}
        }}
    }}
    return numerator / denominator;
}}

void fnn_reset(void)
{{
}}
"""
    return header, source


# ------------------------------------------------------------------------------------------ the behaviour FNN in C
def _behaviour_c(model: BehaviourFusionFNN) -> tuple[str, str]:
    trace = trace_behaviour(model)
    graph = trace.graph
    names = list(trace.parameters)
    used = graph.used(trace.output)
    expressions: dict[int, str] = {}
    lines: list[str] = []
    used_parameters = sorted({graph.nodes[i].attr for i in used if graph.nodes[i].op == "param"}, key=names.index)
    used_inputs = sorted({graph.nodes[i].attr for i in used if graph.nodes[i].op == "input"})
    temporaries = 0
    helpers: set[str] = set()  # static helpers the code calls (an unused static function is a warning)
    c_ops = {"add": "{0} + {1}", "sub": "{0} - {1}", "mul": "{0} * {1}", "div": "{0} / {1}", "neg": "-{0}",
             "abs": "fabsf({0})", "gt": "{0} > {1}", "lt": "{0} < {1}", "where": "{0} ? {1} : {2}",
             "to_float": "(float){0}"}
    for index in used:
        node = graph.nodes[index]
        if node.op == "input":
            expressions[index] = INPUT_NAMES[node.attr]
            continue
        if node.op == "param":
            expressions[index] = f"p_{node.attr}"
            continue
        if node.op == "const":
            expressions[index] = c_float(node.attr)
            continue
        args = [expressions[arg] for arg in node.args]
        if node.op == "clip":
            low, high = node.attr
            if high is None:
                text = f"fnn_at_least({args[0]}, {c_float(low)})"
                helpers.add("fnn_at_least")
            elif low is None:
                text = f"{args[0]} > {c_float(high)} ? {c_float(high)} : {args[0]}"
            else:
                text = f"fnn_clip({args[0]}, {c_float(low)}, {c_float(high)})"
        else:
            text = c_ops[node.op].format(*args)
        kind = "int" if node.op in BOOLEAN_OPS else "float"
        name = f"t{temporaries}"
        temporaries += 1
        lines.append(f"    const {kind} {name} = {text};")
        expressions[index] = name
    parameter_rows = [f"    {c_float(trace.parameters[name]) + ',':<16} /* [{i:2d}] {name} */" for i, name in enumerate(names)]
    aliases = [f"    const float p_{name} = fnn_param[{names.index(name)}];" for name in used_parameters]
    inputs = [f"    const float {INPUT_NAMES[i]} = in[{i}];" for i in used_inputs]
    design_lines = []
    for behaviour in model.design.behaviours:
        activation = " OR ".join(map(str, behaviour.activation)) if behaviour.activation else "always (the base)"
        design_lines.append(f" *   {behaviour.name}: active when {activation}")
        design_lines += [f" *     {rule}" for rule in behaviour.rules]
    bearing_low, bearing_high = BEARING_DOMAIN_DEG
    low, high = DISTANCE_DOMAIN
    max_turn = c_float(MAX_DEFLECTION_DEG)
    decay = model.design.memory_decay
    rest = 1.0 - decay
    at_least = ("static float fnn_at_least(float x, float low)\n{\n    return x < low ? low : x;\n}\n\n"
                if "fnn_at_least" in helpers else "")
    header = f"""\
/* fnn_steer_with_memory: the deflection TG [deg] for one observation and a steering memory; pure
 * (no state), equal to BehaviourFusionFNN.forward.
 *   in[0..4]  d1..d5: fused distance of the left (-90 deg), left-front (-45), front (0), right-front (+45)
 *             and right (+90 deg) sensor group [cm]; each is clipped to {low:g}..{high:g}.
 *   in[5]     theta: bearing of the goal relative to the heading [deg], negative = goal to the left; clipped
 *             to {bearing_low:g}..{bearing_high:g}.
 *   in[6]     m: the steering memory [deg], m_k = {decay:g} m_(k-1) + {rest:g} TG_(k-1), an exponential average of
 *             the recent deflections (0 at the start); it keeps a manoeuvre turning the way it started.
 *   returns   TG [deg], negative = turn left (counter-clockwise). Inputs must be finite. */
float fnn_steer_with_memory(const float in[7]);

/* fnn_steer: the control-loop call, as BehaviourFusionFNN.predict: keeps the memory m in a static variable
 * (the only state; not reentrant: one controller per program), feeds it as in[6], clips the result TG to
 * +/-{MAX_DEFLECTION_DEG:g} deg, updates m = {decay:g} m + {rest:g} TG and returns TG. in[0..5] as above. */
float fnn_steer(const float in[6]);

/* fnn_reset: start a new run (m = 0); call it before the first fnn_steer of each run. */
void fnn_reset(void);
"""
    source = f"""\
/* The design (configs/fnn/behaviour.yaml), as the rules that the code below evaluates:
{chr(10).join(design_lines)}
 * Memberships are the paper's shoulders (Eqs. 8-9) and triangles (Eq. 10), AND is the product, each
 * behaviour's rules are normalised (Eq. 12; 0 when none fires) and a behaviour blends over what came before
 * it by its activation: y = (1 - a) y_before + a y_behaviour. */

/* The parameters by name (distances in cm, angles and outputs in degrees). */
static const float fnn_param[{len(names)}] = {{
{chr(10).join(parameter_rows)}
}};

static float fnn_clip(float x, float low, float high)
{{
    return x < low ? low : (x > high ? high : x);
}}

{at_least}float fnn_steer_with_memory(const float in[7])
{{
    /* Straight-line code traced from BehaviourFusionFNN._evaluate: t<n> are its intermediate values. */
{chr(10).join(aliases)}
{chr(10).join(inputs)}
{chr(10).join(lines)}
    return {expressions[trace.output]};
}}

static const float fnn_memory_decay = {c_float(decay)}; /* the design's memory_decay */
static float fnn_memory = 0.0f; /* the steering memory m [deg] */

float fnn_steer(const float in[6])
{{
    const float inputs[7] = {{ in[0], in[1], in[2], in[3], in[4], in[5], fnn_memory }};
    const float deflection = fnn_clip(fnn_steer_with_memory(inputs), -{max_turn}, {max_turn});
    fnn_memory = fnn_memory_decay * fnn_memory + (1.0f - fnn_memory_decay) * deflection;
    return deflection;
}}

void fnn_reset(void)
{{
    fnn_memory = 0.0f;
}}
"""
    return header, source


# ------------------------------------------------------------------------------------------ C assembly
def export_c(model, stem: str = "fnn", sections: Sequence[CSection] = ()) -> CExport:
    """The model (and ``sections``) as one C99 header + source pair.

    Args:
        model: a FuzzyNeuralNetwork, GridFNN or BehaviourFusionFNN.
        stem: file name without suffix; the source includes ``<stem>.h``.
        sections: more code for the same pair, placed after the FNN.

    Returns:
        The pair's text; deterministic (the same model and stem give the same bytes).

    Raises:
        ValueError: not an FNN, or a behaviour design that cannot be written in plain C.
    """
    check_model(model)
    if isinstance(model, FuzzyNeuralNetwork):
        fnn_header, fnn_source = _paper_fnn_c(model)
    elif isinstance(model, GridFNN):
        fnn_header, fnn_source = _grid_fnn_c(model)
    else:
        fnn_header, fnn_source = _behaviour_c(model)
    guard = f"{_identifier(Path(stem).name)}_H"
    fingerprint = model_fingerprint(model)
    parts = "".join(f"\n *   - {section.title}" for section in sections)
    needs = "".join(f";\n * except {section.title.split(' (')[0]}, which needs {section.libraries}"
                    for section in sections if section.libraries)
    banner = f"""\
/* Generated by export-fnn ({FORMAT}); do not edit: regenerate from the checkpoint.
 * Model: {describe(model)}
 * Model sha256: {fingerprint}
 * Contents:
 *   - the controller: fnn_steer (and fnn_reset{', fnn_steer_with_memory' if has_memory(model) else ''}){parts}
 * Portable C99, float32, no heap, no library calls (fabsf from <math.h> only, which compilers inline){needs}.
 * Units: distances in cm, angles in degrees; negative angles are to the left, as in the paper. */
"""
    section_headers = "".join(f"\n/* ==== {s.title} ==== */\n{s.header}" for s in sections)
    section_sources = "".join(f"\n/* ==== {s.title} ==== */\n{s.source}" for s in sections)
    header = f"""\
{banner}
#ifndef {guard}
#define {guard}

#ifdef __cplusplus
extern "C" {{
#endif

#define FNN_INPUTS 6 /* fnn_steer's inputs: d1..d5 [cm], theta [deg] */
#define FNN_HAS_MEMORY {1 if has_memory(model) else 0} /* 1: the controller keeps a steering memory (see fnn_steer) */
#define FNN_OBSTACLE_MEMORY {1 if reads_obstacle_memory(model) else 0} /* 1: d1..d5 are the obstacle memory's nearest obstacle per sector */

/* ==== the controller ==== */
{fnn_header}{section_headers}
#ifdef __cplusplus
}}
#endif

#endif /* {guard} */
"""
    source = f"""\
{banner}
#include "{Path(stem).name}.h"

#include <math.h>

/* ==== the controller ==== */
{fnn_source}{section_sources}"""
    return CExport(Path(stem).name, header, source)
