#!/usr/bin/env python
"""Every claim of the paper re-measured, one row each: writes docs/paper_claims.md and its figures.

    python scripts/paper_claims.py [--fields 50] [--episodes 10] [--workers 1] [--out docs] [--runs runs/paper_claims]

Each row holds the paper's statement (quoted, with its section), the conditions it was measured under, the
measured figure with its 95% interval, and a verdict: reproduced, not reproduced, or not measurable (with
why). The paper's controllers (`fuzzy`: Mamdani with Table 2; `fnn-table2`; `fnn-table3`: the paper's trained
values; `fnn-paper`: Table 2 trained by the paper's procedure) run under the paper's conditions
(`configs/env/paper_conditions.yaml`: circle body, calculated distances, the paper's fusion) and under the
realistic ones (the env's defaults: the 280 x 260 mm rectangle, noisy ultrasonic + infrared pairs, adaptive
fusion); the project's FNN (`fnn`) runs under both. Simulation claims (Figs. 7-10) are judged under the
paper's conditions, the real-robot claims (Figs. 12-13) under the realistic ones.

What runs (all fields from seeds.TEST, the held-out range; nothing here is tuned):

1. `ugv-benchmark` twice (paper and realistic conditions) on `paper` (the hand-placed field), `paper-random:N`
   (N fields drawn as the paper describes its field) and `heading` (the real-robot run) with the paper's
   controllers, the project's FNN, and `fuzzy`, `fnn-table2`, `fnn-table3` under each rule principle for the
   145 unpublished rules (`@right_tie`, `@free_side`, `@expert_fit`). Raw outputs in `--runs`; a finished run
   is reused when its command and the shipped models it loaded (their sha256) are unchanged.
2. The fusion: the expert drives `--fusion-fields` paper-random fields with realistic sensors, once with each
   fusion; every fused distance is compared with the true distance, next to each sensor alone.
3. The cost: the arithmetic operations of one forward pass, counted by running the FNN's own numpy code
   (`fnn_torch.fuzzy.fuzzify`, `fnn_torch.inference`) on numbers that count what is done to them.
4. Table 3: the result of scripts/paper_training.py (`docs/paper_training.json`, run first when missing).

Intervals: Wilson for rates; paired bootstrap over fields (2000 resamples, seed 0) for differences of means.
"""

from __future__ import annotations

import argparse
import csv
import hashlib
import json
import math
import shutil
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from ugv_avoid import seeds
from ugv_avoid.benchmark import load_traces
from ugv_avoid.benchmark import main as benchmark_main
from ugv_avoid.controllers import SHIPPED
from ugv_avoid.evaluation import wilson_interval
from ugv_avoid.io import write_json, write_text

PAPER_CONTROLLERS = ("fuzzy", "fnn-table2", "fnn-table3", "fnn-paper")
PROJECT_FNN = "fnn"
RULE_CONTROLLERS = ("fuzzy", "fnn-table2", "fnn-table3")
OTHER_PRINCIPLES = ("right_tie", "free_side", "expert_fit")
CONDITIONS = {"paper": ["--env-config", "paper_conditions"], "realistic": []}
CONDITION_NAMES = {"paper": "paper conditions (circle body, calculated distances, paper fusion)",
                   "realistic": "realistic (rectangle body, noisy ultrasonic + infrared, adaptive fusion)"}
BOOTSTRAP_RESAMPLES = 2000


# -- statistics ----------------------------------------------------------------------------------------------
def rate(flags) -> tuple[float, float, float]:
    """Share of True and its 95% Wilson interval."""
    flags = list(flags)
    hits = sum(bool(f) for f in flags)
    low, high = wilson_interval(hits, len(flags))
    return (hits / len(flags) if flags else math.nan), low, high


def mean_interval(values, seed: int = 0) -> tuple[float, float, float]:
    """Mean and its 95% bootstrap interval (percentile) over the given per-field values."""
    values = np.asarray(list(values), dtype=float)
    if values.size == 0:
        return math.nan, math.nan, math.nan
    rng = np.random.default_rng(seed)
    means = values[rng.integers(0, values.size, (BOOTSTRAP_RESAMPLES, values.size))].mean(axis=1)
    return float(values.mean()), float(np.percentile(means, 2.5)), float(np.percentile(means, 97.5))


def fmt_rate(value: tuple[float, float, float]) -> str:
    if math.isnan(value[0]):  # no episodes: e.g. a route FNN sits out the heading group, which has no goal point
        return "not run"
    return f"{100 * value[0]:.0f}% [{100 * value[1]:.0f}-{100 * value[2]:.0f}]"


def fmt_mean(value: tuple[float, float, float], digits: int = 1, unit: str = "") -> str:
    return f"{value[0]:+.{digits}f}{unit} [{value[1]:+.{digits}f}, {value[2]:+.{digits}f}]"


# -- the benchmark runs --------------------------------------------------------------------------------------
def controllers() -> list[str]:
    rule_variants = [f"{name}@{principle}" for principle in OTHER_PRINCIPLES for name in RULE_CONTROLLERS]
    return [*PAPER_CONTROLLERS, PROJECT_FNN, *rule_variants]


def shipped_models() -> dict[str, str]:
    """sha256 of each shipped model file the controllers load: a retrained model does not change the command."""
    return {name: hashlib.sha256(SHIPPED[name].read_bytes()).hexdigest() for name in controllers() if name in SHIPPED}


def run_benchmark(condition: str, fields: int, episodes: int, workers: int, runs: Path) -> list[dict]:
    """The benchmark under one condition; rows of results.csv joined with their traces. Reuses a finished run
    of the same command and shipped models."""
    out = runs / condition
    # --force: the outputs of a stale run are replaced (the benchmark records this argv as its command)
    argv = ["--controllers", ",".join(controllers()), "--scenarios", f"paper,paper-random:{fields},heading",
            "--episodes", str(episodes), "--workers", str(workers), *CONDITIONS[condition], "--out", str(out), "--force"]
    command = " ".join(["ugv-benchmark", *argv])
    summary, models, digests = out / "summary.json", out / "models.json", shipped_models()
    if not (summary.exists() and models.exists() and json.loads(summary.read_text())["command"] == command
            and json.loads(models.read_text()) == digests):
        print(f"paper_claims: {command}", file=sys.stderr)
        if benchmark_main(argv) != 0:
            raise SystemExit(f"paper_claims: the benchmark failed: {command}")
        write_json(models, digests)
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    for row, trace in zip(rows, load_traces(out / "traces.npz")):
        row["trace"] = trace
    return rows


def episodes_of(rows: list[dict], controller: str, scenario: str) -> dict[int, dict]:
    return {int(r["seed"]): r for r in rows if r["controller"] == controller and r["scenario"] == scenario}


def min_sensed(row: dict) -> np.ndarray:
    """The smallest of the five sensed distances before each decision [cm] (Figs. 9-10)."""
    return np.asarray(row["trace"]["sensed"])[:-1].min(axis=1)


def paired(rows, a: str, b: str, scenario: str, metric) -> tuple[float, float, float]:
    """Mean over fields of metric(a) - metric(b), with its paired bootstrap interval."""
    first, second = episodes_of(rows, a, scenario), episodes_of(rows, b, scenario)
    common = sorted(set(first) & set(second))
    return mean_interval(metric(first[s]) - metric(second[s]) for s in common)


def outcome_rate(rows, controller: str, scenario: str, outcome: str) -> tuple[float, float, float]:
    return rate(r["outcome"] == outcome for r in episodes_of(rows, controller, scenario).values())


# -- the fusion ----------------------------------------------------------------------------------------------
def fusion_errors(fields: int) -> dict:
    """The expert drives; per fusion, the error of the fused distance and of each sensor alone [cm], per field."""
    from ugv_avoid.evaluation import make_env
    from ugv_gym.expert import ExpertController

    field_seeds = seeds.take(seeds.TEST, fields)
    per_field: dict[str, list[float]] = {"paper fusion": [], "adaptive fusion": [], "ultrasonic alone": [], "infrared alone": []}
    weight_spread = 0.0
    for fusion in ("paper", "adaptive"):
        env = make_env({"scenario": "paper-random", "fusion": fusion})
        expert = ExpertController(env)
        for seed in field_seeds:
            obs, info = env.reset(seed=seed)
            squares: dict[str, list[np.ndarray]] = {name: [] for name in per_field}
            state, start, done = None, True, False
            while not done:
                truth = np.clip(info["ray_distances_m"] * 100.0, 0.0, 100.0)
                name = f"{fusion} fusion"
                squares[name].append((np.clip(info["fused_distance_cm"], 0.0, 100.0) - truth) ** 2)
                if fusion == "paper":
                    weight_spread = max(weight_spread, float(np.max(np.abs(info["fusion_weights"] - 0.5))))
                    readings = np.clip(info["range_readings_cm"].mean(axis=2), 0.0, 100.0)  # (5, 2) per-sensor means
                    squares["ultrasonic alone"].append((readings[:, 0] - truth) ** 2)
                    squares["infrared alone"].append((readings[:, 1] - truth) ** 2)
                action, state = expert.predict(obs, state=state, episode_start=np.array([start]))
                start = False
                obs, _, terminated, truncated, info = env.step(action)
                done = terminated or truncated
            for key, values in squares.items():
                if values:
                    per_field[key].append(float(np.sqrt(np.mean(values))))
        env.close()
    return {"rmse_per_field": per_field, "paper_weight_max_deviation_from_half": weight_spread, "fields": fields}


# -- the cost ------------------------------------------------------------------------------------------------
TALLY: Counter = Counter()


class Counted:
    """A number that counts the operations done with it (in `TALLY`), for the cost of a forward pass."""

    __slots__ = ("value",)

    def __init__(self, value: float):
        self.value = float(value)

    @staticmethod
    def _plain(other) -> float:
        return other.value if isinstance(other, Counted) else float(other)

    def _count(self, kind: str, value: float) -> "Counted":
        TALLY[kind] += 1
        return Counted(value)

    def __add__(self, other):
        return self._count("additions", self.value + self._plain(other))

    __radd__ = __add__

    def __sub__(self, other):
        return self._count("additions", self.value - self._plain(other))

    def __rsub__(self, other):
        return self._count("additions", self._plain(other) - self.value)

    def __mul__(self, other):
        return self._count("multiplications", self.value * self._plain(other))

    __rmul__ = __mul__

    def __truediv__(self, other):
        return self._count("divisions", self.value / self._plain(other))

    def __rtruediv__(self, other):
        return self._count("divisions", self._plain(other) / self.value)

    def __abs__(self):
        return self._count("absolute values", abs(self.value))

    def __neg__(self):
        return self._count("additions", -self.value)

    def _compare(self, other, result: bool) -> bool:
        TALLY["comparisons"] += 1
        return result

    def __lt__(self, other):
        return self._compare(other, self.value < self._plain(other))

    def __gt__(self, other):
        return self._compare(other, self.value > self._plain(other))

    def __le__(self, other):
        return self._compare(other, self.value <= self._plain(other))

    def __ge__(self, other):
        return self._compare(other, self.value >= self._plain(other))

    def __eq__(self, other):
        return self._compare(other, self.value == self._plain(other))

    __hash__ = None

    def __float__(self) -> float:
        return self.value


def forward_operations() -> dict[str, dict[str, int]]:
    """Operations of one sample through the FNN: the literal Eqs. 8-13 and the project's factorised form."""
    from fnn_torch import FuzzyParameters, RuleBase
    from fnn_torch.fuzzy import fuzzify
    from fnn_torch.inference import factorised_weighted_average, rule_firing_strengths, weighted_average

    parameters, rules = FuzzyParameters.table2(), RuleBase.load()
    observation = np.array([[Counted(v) for v in (30.0, 60.0, 90.0, 45.0, 20.0, -25.0)]], dtype=object)
    outputs = parameters.output_centres[rules.deflection_index]
    counts = {}
    TALLY.clear()
    distance_memberships, bearing_memberships = fuzzify(observation, parameters)
    counts["layer 2 (Eqs. 8-10, 15 memberships)"] = dict(TALLY)
    TALLY.clear()
    strengths = rule_firing_strengths(distance_memberships, bearing_memberships, rules.distance_index, rules.bearing_index)
    counts["layer 3 (Eq. 11, 160 products)"] = dict(TALLY)
    TALLY.clear()
    literal = weighted_average(strengths, outputs)
    counts["layers 4-5 (Eqs. 12-13)"] = dict(TALLY)
    TALLY.clear()
    factorised = factorised_weighted_average(distance_memberships, bearing_memberships, outputs.reshape(32, 5))
    counts["layers 3-5 factorised (the project's forward)"] = dict(TALLY)
    if abs(float(literal[0]) - float(factorised[0])) > 1e-9:
        raise RuntimeError(f"the literal and the factorised forward disagree: {float(literal[0])} vs {float(factorised[0])}")
    return counts


def arithmetic(counts: dict[str, int]) -> int:
    """Additions, multiplications, divisions and absolute values; comparisons (the clipping) are not counted."""
    return sum(v for k, v in counts.items() if k != "comparisons")


# -- the report ----------------------------------------------------------------------------------------------
def verdict_rate(value, threshold: float, claimed_above: bool) -> tuple[str, str]:
    """Reproduced when the interval lies on the claimed side of `threshold`, not reproduced on the other side."""
    _, low, high = value
    if (low > threshold) if claimed_above else (high < threshold):
        return "reproduced", ""
    if (high < threshold) if claimed_above else (low > threshold):
        return "not reproduced", ""
    return "not measurable", f"the interval spans {100 * threshold:.0f}% at this number of fields"


def verdict_difference(value, claimed_positive: bool) -> tuple[str, str]:
    _, low, high = value
    if (low > 0) if claimed_positive else (high < 0):
        return "reproduced", ""
    if (high < 0) if claimed_positive else (low > 0):
        return "not reproduced", "the difference has the opposite sign"
    return "not reproduced", "no difference: the interval includes 0"


def build_rows(runs: dict[str, list[dict]], fusion: dict, operations: dict, training: dict, fields: int, episodes: int) -> list[dict]:
    """One dict per claim: section, statement, conditions, measured (per condition), verdict, why."""
    paper, realistic = runs["paper"], runs["realistic"]
    table3 = "fnn-table3"
    group = "paper-random"
    claims = []

    def add(section, statement, conditions, measured, verdict, why=""):
        claims.append({"section": section, "statement": statement, "conditions": conditions, "measured": measured,
                       "verdict": verdict[0], "why": "; ".join(part for part in (verdict[1], why) if part)})

    def both(metric) -> str:
        return "; ".join(f"{label}: {metric(rows)}" for label, rows in (("paper cond.", paper), ("realistic", realistic)))

    where = f"{fields} paper-random fields"
    fuzzy_collides = outcome_rate(paper, "fuzzy", group, "collision")
    add("4, Fig. 7", "\"the obstacle avoidance motion of the robot under the navigation of the fuzzy control algorithm "
        "cannot completely avoid all obstacles and reach the target position safely\"",
        f"fuzzy; {where}; reproduced if it collides on some fields (interval above 0%)",
        "collision rate: " + both(lambda rows: fmt_rate(outcome_rate(rows, "fuzzy", group, "collision")))
        + f"; project's FNN: " + both(lambda rows: fmt_rate(outcome_rate(rows, PROJECT_FNN, group, "collision"))),
        verdict_rate(fuzzy_collides, 0.0, True), "")
    table3_success = outcome_rate(paper, table3, group, "success")
    add("4, Fig. 8", "\"the robot can maintain a certain distance from the surrounding obstacles and reach the target "
        "point smoothly\" (the FNN with Table 3)", f"fnn-table3; {where}; reproduced if success > 50%",
        "success rate: " + both(lambda rows: fmt_rate(outcome_rate(rows, table3, group, "success")))
        + "; fnn-paper: " + both(lambda rows: fmt_rate(outcome_rate(rows, "fnn-paper", group, "success")))
        + "; project's FNN: " + both(lambda rows: fmt_rate(outcome_rate(rows, PROJECT_FNN, group, "success"))),
        verdict_rate(table3_success, 0.5, True))
    superiority = paired(paper, table3, "fuzzy", group, lambda r: float(r["outcome"] == "success"))
    add("Abstract, 4, 6", "\"the superiority of the proposed fuzzy neural network algorithm was verified\"",
        f"fnn-table3 minus fuzzy, success per field; {where}",
        "success difference: " + both(lambda rows: fmt_mean(paired(rows, table3, "fuzzy", group,
                                                                      lambda r: float(r["outcome"] == "success")), 2)),
        verdict_difference(superiority, True))

    def changes_per_step(row):
        return int(row["heading_changes"]) / max(1, int(row["steps"]))

    smoother = paired(paper, table3, "fuzzy", group, changes_per_step)
    add("4, Figs. 7-8", "\"the obstacle avoidance movement path of the robot in Figure 8 is smoother\"",
        f"heading changes (abs(TG) > 10 deg) per step, fnn-table3 minus fuzzy; {where}",
        "difference: " + both(lambda rows: fmt_mean(paired(rows, table3, "fuzzy", group, changes_per_step), 3)),
        verdict_difference(smoother, False))

    def mean_distance(row):
        return float(min_sensed(row).mean())

    farther = paired(paper, table3, "fuzzy", group, mean_distance)
    add("4, Fig. 9", "\"the distance between the robot and the obstacle under the control of the FNN algorithm is larger "
        "than that of the fuzzy controller\"", f"mean over steps of the smallest sensed distance, fnn-table3 minus fuzzy; {where}",
        "difference: " + both(lambda rows: fmt_mean(paired(rows, table3, "fuzzy", group, mean_distance), 1, " cm")),
        verdict_difference(farther, True))

    def all_above_10(rows, controller):
        return rate(bool(np.all(min_sensed(r) > 10.0)) for r in episodes_of(rows, controller, group).values())

    above = all_above_10(paper, table3)
    add("4, Fig. 10", "\"the distances between the robot and the obstacle under the FNN navigation are all greater than "
        "10cm\"", f"share of episodes whose every sensed minimum exceeds 10 cm, fnn-table3; {where}",
        "share: " + both(lambda rows: fmt_rate(all_above_10(rows, table3)))
        + "; project's FNN: " + both(lambda rows: fmt_rate(all_above_10(rows, PROJECT_FNN))),
        ("reproduced", "") if above[0] == 1.0 else ("not reproduced", "some episodes come within 10 cm"))

    def share_far(row):
        return float(np.mean(min_sensed(row) >= 50.0))

    wider = paired(paper, table3, "fuzzy", group, share_far)
    add("4, Fig. 10", "\"the distance controlled by the FNN algorithm is more distributed in a larger interval\"",
        f"share of steps whose smallest sensed distance is >= 50 cm, fnn-table3 minus fuzzy; {where}",
        "difference: " + both(lambda rows: fmt_mean(paired(rows, table3, "fuzzy", group, share_far), 3)),
        verdict_difference(wider, True))

    heading_collides = outcome_rate(realistic, "fuzzy", "heading", "collision")
    add("5.2, Fig. 12", "\"the robot collided with the obstacles twice\" (fuzzy controller, repeated real runs)",
        f"fuzzy; the heading group (paper field, start and hold 90 deg), {episodes} repeated runs (new sensor noise "
        "each); reproduced if it collides in some runs (interval above 0%)",
        "collision rate: " + both(lambda rows: fmt_rate(outcome_rate(rows, "fuzzy", "heading", "collision"))),
        verdict_rate(heading_collides, 0.0, True), "judged under realistic conditions (a real robot)")
    heading_success = outcome_rate(realistic, table3, "heading", "success")
    add("5.2, Fig. 13", "\"the UGV can smoothly avoid obstacles and keep a proper distance from the obstacle in this complex "
        "environment\" (FNN)", f"fnn-table3; the heading group, {episodes} repeated runs; reproduced if success > 50%",
        "success rate: " + both(lambda rows: fmt_rate(outcome_rate(rows, table3, "heading", "success")))
        + "; project's FNN: " + both(lambda rows: fmt_rate(outcome_rate(rows, PROJECT_FNN, "heading", "success"))),
        verdict_rate(heading_success, 0.5, True), "judged under realistic conditions (a real robot)")
    fewer = paired(realistic, table3, "fuzzy", "heading", lambda r: float(r["heading_changes"]))
    add("5.2, Figs. 12(h), 13(f)", "\"the number of movement direction changes of UGV is significantly less\" under the FNN",
        f"heading changes per run, fnn-table3 minus fuzzy; the heading group, {episodes} runs",
        "difference: " + both(lambda rows: fmt_mean(paired(rows, table3, "fuzzy", "heading", lambda r: float(r["heading_changes"])), 1)),
        verdict_difference(fewer, False), "judged under realistic conditions (a real robot)")

    nearest = training["nearest"]
    distance = training["rows"][nearest]["distance"]
    add("4, Table 3", "\"The network weights after training adjustment (retaining two decimal places) are shown in Table 3\" "
        "(gradient descent, learning rate 0.001, stop at error 0.001 or 3000 times)",
        f"the paper's procedure from Table 2 on expert paths, each reading of the undefined error "
        f"(scripts/paper_training.py, {training['data']['samples']} samples)",
        f"nearest reading: {nearest}, largest difference {distance['max_abs_to_table3']:.2f}, RMS "
        f"{distance['rms_to_table3']:.2f} (without sigma1, sigma5: {distance['max_abs_to_table3_without_typos']:.2f} / "
        f"{distance['rms_to_table3_without_typos']:.2f}); Table 2 itself is {training['rows']['Table 2 (the start)']['distance']['rms_to_table3_without_typos']:.2f} RMS away",
        ("not reproduced", "") if distance["max_abs_to_table3"] > 0.005 else ("reproduced", ""),
        "no reading lands on Table 3 to two decimals; deterministic, so no interval")

    errors = fusion["rmse_per_field"]
    best_single = min(("ultrasonic alone", "infrared alone"), key=lambda k: np.mean(errors[k]))
    fused_gain = mean_interval(np.array(errors["paper fusion"]) - np.array(errors[best_single]))
    add("3.1", "\"The multi-sensor information fusion algorithm can ... reduce the impact of environmental noise and "
        "sensor measurement errors on the data\"",
        f"realistic sensors, the expert driving {fusion['fields']} paper-random fields; RMS error of the 0-100 cm "
        "distance the controllers see, per field",
        "RMS error [cm]: " + ", ".join(f"{k} {np.mean(v):.2f}" for k, v in errors.items())
        + f"; paper fusion minus {best_single}: {fmt_mean(fused_gain, 2, ' cm')}",
        verdict_difference(fused_gain, False))
    add("3.1, Eqs. 4, 6-7", "\"The phi_i obtained by Equation (4) is the most suitable weight that minimizes the data "
        "fusion error\", with the variances estimated by Eqs. 6-7",
        "realistic sensors, paper fusion, every step of the runs above",
        f"largest abs(weight - 0.5) over all steps: {fusion['paper_weight_max_deviation_from_half']:.3g}",
        ("not reproduced", "with two sensors per group Eq. 7 gives both the same variance, so the weights are always "
         "0.5/0.5: the estimator cannot adapt; the adaptive fusion row above is the project's estimator"))

    literal = sum(arithmetic(v) for k, v in operations.items() if not k.endswith("forward)"))
    factorised = arithmetic(operations["layer 2 (Eqs. 8-10, 15 memberships)"]) + arithmetic(
        operations["layers 3-5 factorised (the project's forward)"])
    add("3.3.1", "\"If we only have one training sample, the time complexity is 15 + 160 + 160 + 160 + 1 = 496\"",
        "one sample through the FNN's own numpy code, on numbers that count their operations",
        f"literal Eqs. 8-13: {literal} arithmetic operations; the project's factorised forward: {factorised}; neurons "
        "per layer: 15 + 160 + 160 + 160 + 1 = 496",
        ("not reproduced", "496 counts neurons, not operations: layer 3 alone multiplies 160 x 5 times; exact count, "
         "no interval"))
    add("3.3.1", "\"the number of parameters that need to be optimized is 26\"", "the FNN module",
        f"{training['parameter_count']} trainable parameters (15 centres, 6 widths, 5 output weights)",
        ("reproduced", "") if training["parameter_count"] == 26 else ("not reproduced", ""), "exact count")
    return claims


def rule_table(runs: dict[str, list[dict]]) -> list[str]:
    lines = ["| controller | rule base | success, paper conditions | collision, paper conditions | success, realistic "
             "| collision, realistic | paper field: steps to the end (paper cond.) |", "|---|---|---|---|---|---|---|"]
    for name in RULE_CONTROLLERS:
        for principle in ("nearest_free", *OTHER_PRINCIPLES):
            spec = name if principle == "nearest_free" else f"{name}@{principle}"
            cells = []
            for condition in ("paper", "realistic"):
                rows = runs[condition]
                cells += [fmt_rate(outcome_rate(rows, spec, "paper-random", "success")),
                          fmt_rate(outcome_rate(rows, spec, "paper-random", "collision"))]
            steps = [int(r["steps"]) for r in episodes_of(runs["paper"], spec, "paper").values()]
            lines.append(f"| {name} | {principle} | {' | '.join(cells)} | {np.mean(steps):.0f} |")
    return lines


def controller_table(runs: dict[str, list[dict]], scenario: str) -> list[str]:
    lines = ["| controller | conditions | episodes | success | collision | timeout | mean smallest sensed distance [cm] "
             "| heading changes per run |", "|---|---|---|---|---|---|---|---|"]
    for spec in (*PAPER_CONTROLLERS, PROJECT_FNN):
        for condition, rows in runs.items():
            chosen = list(episodes_of(rows, spec, scenario).values())
            if not chosen:
                continue
            rates = [fmt_rate(rate(r["outcome"] == o for r in chosen)) for o in ("success", "collision", "timeout")]
            distance = np.mean([min_sensed(r).mean() for r in chosen])
            changes = np.mean([int(r["heading_changes"]) for r in chosen])
            lines.append(f"| {spec} | {condition} | {len(chosen)} | {' | '.join(rates)} | {distance:.1f} | {changes:.1f} |")
    return lines


def markdown(claims, runs, fusion, operations, fields, episodes, command) -> str:
    lines = [
        "# The paper's claims, re-measured",
        "",
        "Written by `" + command + "`. Every figure below comes from that run; the fields are held-out test seeds "
        f"(seeds.TEST), {fields} paper-random fields (nine obstacles of three shapes at random, start lower left, goal upper "
        f"right, as the paper describes its field), the hand-placed `paper` field and the `heading` group (the real-robot "
        f"run: the paper field, holding 90 deg to the far side) with {episodes} runs each.",
        "",
        f"Conditions: **paper** = {CONDITION_NAMES['paper']}; **realistic** = {CONDITION_NAMES['realistic']}. Simulation "
        "claims (section 4) are judged under the paper's conditions, the real-robot claims (section 5) under the "
        "realistic ones; both are shown. Controllers: `fuzzy` (Mamdani, Table 2), `fnn-table2`, `fnn-table3` (the paper's "
        "trained values), `fnn-paper` (Table 2 trained by the paper's procedure), and the project's FNN `fnn`.",
        "",
        "Verdicts: a rate claim is reproduced when its 95% Wilson interval lies on the claimed side of the threshold "
        "given; a comparison when the 95% paired-bootstrap interval of the difference lies on the claimed side of 0.",
        "",
        "| # | section | the paper says | conditions | measured [95% interval] | verdict |",
        "|---|---|---|---|---|---|",
    ]
    for k, claim in enumerate(claims, start=1):
        verdict = f"**{claim['verdict']}**" + (f": {claim['why']}" if claim["why"] else "")
        lines.append(f"| {k} | {claim['section']} | {claim['statement']} | {claim['conditions']} | {claim['measured']} | {verdict} |")
    lines += ["", "## The controllers on the paper-random fields", ""] + controller_table(runs, "paper-random")
    lines += ["", "## The hand-placed paper field", ""] + controller_table(runs, "paper")
    lines += ["", "## The real-robot run (heading group)", ""] + controller_table(runs, "heading")
    lines += ["", "## The paper's controllers under each rule principle", "",
              "The paper prints 15 of its 160 rules; the other 145 come from a principle "
              "(`scripts/generate_rule_base.py`): `nearest_free` (the default), `right_tie`, `free_side`, `expert_fit`. "
              "Every table holds Table 1 verbatim. On the paper-random fields:", ""] + rule_table(runs)
    lines += ["", "## The fusion, measured", "", "| estimate | RMS error per field [cm], mean [95% interval] |", "|---|---|"]
    for name, values in fusion["rmse_per_field"].items():
        lines.append(f"| {name} | {fmt_mean(mean_interval(values), 2)} |")
    lines += ["", "## The cost of one forward pass, counted", "", "| part | operations |", "|---|---|"]
    for part, counts in operations.items():
        lines.append(f"| {part} | {', '.join(f'{v} {k}' for k, v in sorted(counts.items()))} |")
    lines += ["", "## Figures", "",
              "Paper conditions, the hand-placed field (Figs. 7-8):", "", "![paper field](figures/claims_trajectories_paper.png)", "",
              "Paper conditions, paper-random fields:", "", "![paper-random](figures/claims_trajectories_paper-random.png)", "",
              "Paper conditions, smallest sensed distance per step (Fig. 9) and its distribution (Fig. 10):", "",
              "![Fig. 9](figures/claims_min_distance_vs_step.png)", "", "![Fig. 10](figures/claims_min_distance_histogram.png)", "",
              "Realistic conditions, the real-robot run (Figs. 12-13):", "", "![heading](figures/claims_trajectories_heading.png)", "",
              "The paper's training under each reading of its error (Table 3):", "",
              "![training](figures/paper_training_parameters.png)", ""]
    return "\n".join(lines)


def copy_figures(runs_dir: Path, out: Path) -> None:
    figures = out / "figures"
    figures.mkdir(parents=True, exist_ok=True)
    for condition, name in (("paper", "trajectories_paper.png"), ("paper", "trajectories_paper-random.png"),
                            ("paper", "min_distance_vs_step.png"), ("paper", "min_distance_histogram.png"),
                            ("realistic", "trajectories_heading.png")):
        shutil.copyfile(runs_dir / condition / name, figures / f"claims_{name}")


def training_report(out: Path) -> dict:
    """scripts/paper_training.py's result (run now if docs/paper_training.json is missing)."""
    path = out / "paper_training.json"
    if not path.exists():
        sys.path.insert(0, str(Path(__file__).resolve().parent))
        import paper_training

        paper_training.main(["--out", str(out)])
    report = json.loads(path.read_text())
    from fnn_torch.fnn import FuzzyNeuralNetwork

    report["parameter_count"] = sum(p.numel() for p in FuzzyNeuralNetwork.from_table2().parameters())
    return report


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    parser.add_argument("--fields", type=int, default=50, help="paper-random fields from seeds.TEST (default 50)")
    parser.add_argument("--episodes", type=int, default=10, help="runs on the paper field and the heading group (default 10)")
    parser.add_argument("--fusion-fields", type=int, default=20, help="fields of the fusion measurement (default 20)")
    parser.add_argument("--workers", type=int, default=1, help="benchmark worker processes (default 1)")
    parser.add_argument("--out", default="docs", help="where paper_claims.md and figures/ go (default docs/)")
    parser.add_argument("--runs", default="runs/paper_claims", help="raw benchmark outputs (default runs/paper_claims)")
    args = parser.parse_args(argv)
    if min(args.fields, args.episodes, args.fusion_fields, args.workers) < 1:
        parser.error("--fields, --episodes, --fusion-fields and --workers must be >= 1")
    import torch

    torch.set_num_threads(1)
    out, runs_dir = Path(args.out), Path(args.runs)
    command = " ".join(["python scripts/paper_claims.py", *(sys.argv[1:] if argv is None else argv)])
    training = training_report(out)
    runs = {condition: run_benchmark(condition, args.fields, args.episodes, args.workers, runs_dir) for condition in CONDITIONS}
    print("paper_claims: fusion ...", file=sys.stderr)
    fusion = fusion_errors(args.fusion_fields)
    operations = forward_operations()
    claims = build_rows(runs, fusion, operations, training, args.fields, args.episodes)
    copy_figures(runs_dir, out)
    text = markdown(claims, runs, fusion, operations, args.fields, args.episodes, command)
    write_text(out / "paper_claims.md", text)
    print(text)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
