"""What a benchmark run runs: the scenario groups, fault settings and controllers, parsed from their specs.

Every spec is checked here, before any episode starts (a layout file is read and validated, a fault file
key by key), so a bad argument fails in one line naming it.
"""

from __future__ import annotations

import re
from dataclasses import dataclass, replace
from pathlib import Path

from ugv_avoid import seeds
from ugv_avoid.cli import UsageError
from ugv_avoid.controllers import NAMES, SHIPPED, parse_spec
from ugv_common.config import suggest
from ugv_gym.faults import check_fault_spec, fault_presets, resolve_faults
from ugv_gym.geometry import RobotBody
from ugv_gym.scenarios import resolve_layout

PROG = "ugv-benchmark"
DEFAULT_SCENARIOS = "paper,random:20"
DEFAULT_EPISODES = 5
FULL_RANDOM_FIELDS = 200
# faults.py has no numeric severity scale, so "sweep" is the presets ordered by severity.
FAULT_SWEEP = ("none", "mild", "harsh")
BASELINE_FAULTS = "none"
LAYOUT_SUFFIXES = (".yaml", ".yml", ".json")


@dataclass(frozen=True)
class Scenario:
    """One scenario group.

    Attributes:
        label: its name in the results: "paper", "random" or the layout file's stem.
        source: the env's `scenario=`: "paper", "random" or the layout file's path.
        seeds: the reset seed of each episode (held-out TEST seeds).
    """

    label: str
    source: str
    seeds: tuple[int, ...]

    @property
    def is_random(self) -> bool:
        return self.source == "random"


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
    controllers: tuple[str, ...]
    skipped: dict[str, str]
    scenarios: tuple[Scenario, ...]
    faults: tuple[FaultSetting, ...]
    episodes: int
    seed: int
    workers: int

    def tasks(self) -> list[Task]:
        items = [(f, s, seed) for f in self.faults for s in self.scenarios for seed in s.seeds]
        return [Task(i, f, s, seed, self.controllers) for i, (f, s, seed) in enumerate(items)]


def parse_controllers(text: str | None) -> tuple[tuple[str, ...], dict[str, str]]:
    """The controller specs to run and the default ones skipped for a missing shipped model (name -> why)."""
    skipped: dict[str, str] = {}
    if text is None:
        specs = []
        for name in NAMES:
            if name in SHIPPED and not SHIPPED[name].exists():
                skipped[name] = f"shipped model {SHIPPED[name]} is missing"
            else:
                specs.append(name)
        return tuple(specs), skipped
    specs = [item.strip() for item in text.split(",") if item.strip()]
    if not specs:
        raise UsageError(f"--controllers: no controller given; choose from {list(NAMES)}")
    for spec in specs:
        try:
            parse_spec(spec)
        except ValueError as err:
            raise UsageError(f"--controllers: {err}") from None
    duplicates = sorted({s for s in specs if specs.count(s) > 1})
    if duplicates:
        raise UsageError(f"--controllers: {duplicates[0]!r} is given twice")
    return tuple(specs), skipped


def _layout_files(item: str) -> list[Path]:
    path = Path(item)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in LAYOUT_SUFFIXES)
        if not files:
            raise UsageError(f"--scenarios: {item}: directory holds no layout files ({', '.join(LAYOUT_SUFFIXES)})")
        return files
    if path.is_file():
        return [path]
    hint = suggest(item, ["paper", "random:N"])
    raise UsageError(f"--scenarios: {item!r}: no such layout file or directory{hint} "
                     "(scenarios are paper, random:N, layout files or directories of them)")


def parse_scenarios(text: str | None, full: bool, episodes: int, seed: int, body: RobotBody | None = None) -> tuple[Scenario, ...]:
    """The scenario groups, the paper field first; every layout file is read and checked now.

    Raises:
        UsageError: a malformed item, a missing path, two layouts with the same stem, too few held-out seeds.
        LayoutError: a layout file that cannot be read or is invalid (naming the file and the field).
    """
    items = [item.strip() for item in (DEFAULT_SCENARIOS if text is None else text).split(",") if item.strip()]
    if not items:
        raise UsageError("--scenarios: no scenario given (paper, random:N, layout files or directories)")
    fixed_seeds = tuple(seeds.take(seeds.TEST, episodes, offset=seed))
    scenarios: list[Scenario] = []
    random_fields = None
    for item in items:
        if item == "paper":
            scenarios.append(Scenario("paper", "paper", fixed_seeds))
        elif item.startswith("random"):
            match = re.fullmatch(r"random:(\d+)", item)
            if not match or int(match.group(1)) < 1:
                raise UsageError(f"--scenarios: expected random:N with N >= 1 random fields, got {item!r}")
            if random_fields is not None:
                raise UsageError(f"--scenarios: random fields are given twice ({item!r})")
            random_fields = int(match.group(1))
            scenarios.append(Scenario("random", "random", ()))
        else:
            for path in _layout_files(item):
                resolve_layout(str(path), body or RobotBody())  # raises LayoutError naming the file and field
                scenarios.append(Scenario(path.stem, str(path), fixed_seeds))
    if full:
        random_fields = FULL_RANDOM_FIELDS
        if not any(s.is_random for s in scenarios):
            scenarios.append(Scenario("random", "random", ()))
    if random_fields is not None:
        if seed + random_fields > len(seeds.TEST):
            raise UsageError(f"--seed {seed} + {random_fields} random fields exceeds the {len(seeds.TEST):,} held-out seeds")
        random_seeds = tuple(seeds.take(seeds.TEST, random_fields, offset=seed))
        scenarios = [replace(s, seeds=random_seeds) if s.is_random else s for s in scenarios]
    labels = [s.label for s in scenarios]
    for label in labels:
        if labels.count(label) > 1:
            sources = [s.source for s in scenarios if s.label == label]
            raise UsageError(f"--scenarios: scenario {label!r} is given twice ({', '.join(sources)}); "
                             "layout files must have distinct stems, other than 'paper' and 'random'")
    # The paper field first, as in the paper's Figs. 7-8.
    return tuple(sorted(scenarios, key=lambda s: s.label != "paper"))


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
