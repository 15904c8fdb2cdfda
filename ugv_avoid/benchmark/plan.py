"""What a benchmark run runs: the scenario groups, fault settings, env settings and controllers, parsed from
their specs.

Every spec is checked here, before any episode starts (a layout file is read and validated, a fault file
key by key, the env settings as an `EnvConfig`), so a bad argument fails in one line naming it.

Scenario groups: `paper` (the hand-placed field), `random:N` and `paper-random:N` (the first N held-out seeds
of each generator), `heading` (the paper's real-robot run, section 5.2: the paper field in goal mode
"heading", starting and holding `goal_heading_deg`, 90 deg), layout files and directories of them.
"""

from __future__ import annotations

import json
import re
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any, Mapping

from ugv_avoid import seeds
from ugv_avoid.cli import UsageError
from ugv_avoid.controllers import NAMES, SHIPPED, fnn_reads_route, parse_spec, split_label
from ugv_common.config import difference, from_dict, merge, suggest, to_dict
from ugv_gym.env_config import EnvConfig
from ugv_gym.faults import check_fault_spec, fault_presets, resolve_faults
from ugv_gym.geometry import Body, RobotBody
from ugv_gym.scenarios import DRAWN_SCENARIOS, layout_files, resolve_layout

PROG = "ugv-benchmark"
DEFAULT_SCENARIOS = "paper,random:20"
DEFAULT_EPISODES = 5
FULL_RANDOM_FIELDS = 200
# faults.py has no numeric severity scale, so "sweep" is the presets ordered by severity.
FAULT_SWEEP = ("none", "mild", "harsh")
BASELINE_FAULTS = "none"
#: The real-robot run's group: the paper field, steering to hold a heading (configs/env/heading.yaml).
HEADING_GROUP = "heading"
#: Controllers that steer to a goal point, so they sit out groups in goal mode "heading" (so does an FNN on
#: the route observation, whose route leads to the goal point: `fnn_reads_route`).
NEEDS_GOAL_POINT = ("expert", "expert-sensed")


@dataclass(frozen=True)
class Scenario:
    """One scenario group.

    Attributes:
        label: its name in the results: "paper", "random", "paper-random", "heading" or the layout file's stem.
        source: the env's `scenario=`: "paper", "random", "paper-random" or the layout file's path.
        seeds: the reset seed of each episode (held-out TEST seeds).
        env: env settings of this group on top of the run's (the heading group: `goal_mode: heading`).
        start_heading_deg: start the fixed layout with this heading [deg] instead of its own (heading group).
    """

    label: str
    source: str
    seeds: tuple[int, ...]
    env: Mapping[str, Any] = field(default_factory=dict)
    start_heading_deg: float | None = None

    @property
    def is_random(self) -> bool:
        """A new field per seed (random, paper-random), rather than one field with new sensor noise."""
        return self.source in DRAWN_SCENARIOS


@dataclass(frozen=True)
class FaultSetting:
    """A fault setting: its label and the env's `faults=` (None: the env's default, no faults)."""

    label: str
    spec: str | None


@dataclass(frozen=True)
class Task:
    """One scenario instance (fault setting, scenario, seed) on which every controller runs one episode."""

    index: int
    faults: FaultSetting
    scenario: Scenario
    seed: int
    controllers: tuple[str, ...]


@dataclass(frozen=True)
class Plan:
    """What a run runs.

    Attributes:
        controllers: the controller labels, in the order of the tables and legends.
        skipped: default controllers left out (label -> why).
        env: the env config every episode starts from (--config / --set).
        sources: label -> what builds the controller: a spec string (`ugv_avoid.controllers`), or, through the
            Python API, a controller object or a factory `f(env) -> controller`.
    """

    controllers: tuple[str, ...]
    skipped: dict[str, str]
    scenarios: tuple[Scenario, ...]
    faults: tuple[FaultSetting, ...]
    episodes: int
    seed: int
    workers: int
    env: EnvConfig = field(default_factory=EnvConfig)
    sources: Mapping[str, Any] = field(default_factory=dict)

    @property
    def body(self) -> Body:
        """The robot body of the run's env config (for drawing)."""
        return self.env.robot_body

    def controllers_for(self, scenario: Scenario) -> tuple[str, ...]:
        """The controllers that run on a scenario group: all, except those needing a goal point in heading mode."""
        if merge(to_dict(self.env), dict(scenario.env))["goal_mode"] != "heading":
            return self.controllers
        return tuple(label for label in self.controllers if not self._needs_goal_point(label))

    def _needs_goal_point(self, label: str) -> bool:
        source = self.sources.get(label, label)  # a label's spec; an object of the Python API steers as it likes
        if not isinstance(source, str):
            return False
        spec = parse_spec(source)
        return spec.name in NEEDS_GOAL_POINT or (spec.name == "fnn" and fnn_reads_route(spec))

    def tasks(self) -> list[Task]:
        items = [(f, s, seed) for f in self.faults for s in self.scenarios for seed in s.seeds]
        return [Task(i, f, s, seed, self.controllers_for(s)) for i, (f, s, seed) in enumerate(items)]



def parse_controllers(text: str | None) -> tuple[tuple[str, ...], dict[str, str], dict[str, str]]:
    """The controller labels to run, the default ones skipped for a missing shipped model (label -> why), and
    each label's spec (items are `SPEC` or `LABEL=SPEC`; see `ugv_avoid.controllers`)."""
    skipped: dict[str, str] = {}
    if text is None:
        labels = []
        for name in NAMES:
            if name in SHIPPED and not SHIPPED[name].exists():
                skipped[name] = f"shipped model {SHIPPED[name]} is missing"
            else:
                labels.append(name)
        return tuple(labels), skipped, {label: label for label in labels}
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise UsageError(f"--controllers: no controller given; choose from {list(NAMES)}")
    sources: dict[str, str] = {}
    for item in items:
        try:
            label, spec = split_label(item)
            parse_spec(spec)
        except ValueError as err:
            raise UsageError(f"--controllers: {err}") from None
        if label in sources:
            raise UsageError(f"--controllers: {label!r} is given twice")
        sources[label] = spec
    return tuple(sources), skipped, sources


def _layout_files(item: str) -> list[Path]:
    if Path(item).exists():
        return layout_files(item)  # a folder without layout files raises LayoutError naming it
    hint = suggest(item, ["paper", "random:N", "paper-random:N", HEADING_GROUP])
    raise UsageError(f"--scenarios: {item!r}: no such layout file or directory{hint} "
                     f"(scenarios are paper, random:N, paper-random:N, {HEADING_GROUP}, layout files or directories of them)")


def parse_scenarios(text: str | None, full: bool, episodes: int, seed: int, body: Body | None = None,
                    env: EnvConfig | None = None) -> tuple[Scenario, ...]:
    """The scenario groups, the paper field first; every layout file is read and checked now.

    Args:
        body: the robot body, for the layout files' start check (default: the rectangle).
        env: the run's env config, for the heading group's goal heading.

    Raises:
        UsageError: a malformed item, a missing path, two layouts with the same stem, too few held-out seeds.
        LayoutError: a layout file that cannot be read or is invalid (naming the file and the field).
    """
    items = [item.strip() for item in (DEFAULT_SCENARIOS if text is None else text).split(",") if item.strip()]
    if not items:
        raise UsageError(f"--scenarios: no scenario given (paper, random:N, paper-random:N, {HEADING_GROUP}, layout files "
                         "or directories)")
    fixed_seeds = tuple(seeds.take(seeds.TEST, episodes, offset=seed))
    scenarios: list[Scenario] = []
    drawn: dict[str, int] = {}  # random / paper-random -> field count
    for item in items:
        kind = item.partition(":")[0]
        if item == "paper":
            scenarios.append(Scenario("paper", "paper", fixed_seeds))
        elif item == HEADING_GROUP:
            heading = {"goal_mode": "heading"}
            goal_heading = (env or EnvConfig()).goal_heading_deg
            scenarios.append(Scenario(HEADING_GROUP, "paper", fixed_seeds, heading, goal_heading))
        elif kind in DRAWN_SCENARIOS:
            match = re.fullmatch(rf"{kind}:(\d+)", item)
            if not match or int(match.group(1)) < 1:
                raise UsageError(f"--scenarios: expected {kind}:N with N >= 1 fields, got {item!r}")
            if kind in drawn:
                raise UsageError(f"--scenarios: {kind} fields are given twice ({item!r})")
            drawn[kind] = int(match.group(1))
            scenarios.append(Scenario(kind, kind, ()))
        else:
            for path in _layout_files(item):
                resolve_layout(str(path), body or RobotBody())  # raises LayoutError naming the file and field
                scenarios.append(Scenario(path.stem, str(path), fixed_seeds))
    if full:
        drawn["random"] = FULL_RANDOM_FIELDS
        if not any(s.source == "random" for s in scenarios):
            scenarios.append(Scenario("random", "random", ()))
    for kind, count in drawn.items():
        if seed + count > len(seeds.TEST):
            raise UsageError(f"--seed {seed} + {count} {kind} fields exceeds the {len(seeds.TEST):,} held-out seeds")
        field_seeds = tuple(seeds.take(seeds.TEST, count, offset=seed))
        scenarios = [replace(s, seeds=field_seeds) if s.source == kind else s for s in scenarios]
    labels = [s.label for s in scenarios]
    for label in labels:
        if labels.count(label) > 1:
            sources = [s.source for s in scenarios if s.label == label]
            raise UsageError(f"--scenarios: scenario {label!r} is given twice ({', '.join(sources)}); layout files must "
                             f"have distinct stems, other than 'paper', {', '.join(map(repr, DRAWN_SCENARIOS))} and "
                             f"{HEADING_GROUP!r}")
    # The paper field first, as in the paper's Figs. 7-8.
    return tuple(sorted(scenarios, key=lambda s: s.label != "paper"))


def episode_env(plan_env: EnvConfig, scenario: Scenario, faults: FaultSetting) -> dict[str, Any]:
    """The env settings one episode runs with: the run's config, the scenario group's settings, its scenario and
    its fault setting."""
    settings = merge(to_dict(plan_env), dict(scenario.env))
    settings["scenario"] = scenario.source
    if faults.spec is not None:
        settings["faults"] = faults.spec
    return settings


def env_record(settings: Mapping[str, Any]) -> str:
    """The `env` column: the settings (as resolved) that differ from `EnvConfig`'s defaults, as compact JSON
    with sorted keys; `load_env_config(json.loads(record))` rebuilds the episode's config."""
    changed = difference(to_dict(from_dict(EnvConfig, settings)), to_dict(EnvConfig()))
    return json.dumps(changed, sort_keys=True, separators=(",", ":"))


def parse_faults(text: str | None) -> tuple[FaultSetting, ...]:
    """The fault settings in order of severity, the no-fault baseline first."""
    if text is None:
        return (FaultSetting(BASELINE_FAULTS, None),)
    items = [item.strip() for item in text.split(",") if item.strip()]
    if not items:
        raise UsageError(f"--faults: no fault setting given; presets: {fault_presets()}")
    expanded = [name for item in items for name in (FAULT_SWEEP if item == "sweep" else (item,))]
    settings = []
    for item in expanded:
        try:
            check_fault_spec("--faults", item)
            resolve_faults(item)  # a fault file is checked key by key now, not in a worker
        except ValueError as err:
            raise UsageError(str(err)) from None
        label = Path(item).stem if item.lower().endswith((".yaml", ".yml")) else item
        settings.append(FaultSetting(label, item))
    labels = [s.label for s in settings]
    for label in labels:
        if labels.count(label) > 1:
            raise UsageError(f"--faults: fault setting {label!r} is given twice")
    if BASELINE_FAULTS not in labels:
        settings.insert(0, FaultSetting(BASELINE_FAULTS, BASELINE_FAULTS))
    return tuple(settings)
