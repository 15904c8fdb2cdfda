"""The controller registry: a name (or name:PATH, or name@RULES) -> a controller with the common `predict()`.

| spec | controller |
|---|---|
| `fuzzy` | the paper's Mamdani fuzzy controller, Table 2, centroid defuzzification |
| `fnn-table2` | the paper's FNN, untrained (Table 2): same rules, weighted-average defuzzifier |
| `fnn-table3` | the paper's FNN with the paper's trained values (Table 3, verbatim) |
| `fnn-paper` | the paper's 26-parameter FNN trained by the paper's procedure (shipped) |
| `fnn` / `fnn:PATH` | the shipped learned FNN (the grown FNN from Table 2, trained by DAgger against the sensed-map teacher, on the route observation: the obstacle memory and the bearing of the route over the robot's own sensed map) or any FNN checkpoint |
| `fnn-memory` | the same structure and training on the obstacle memory alone (goal bearing, no route planner beside it: the previous `fnn`) |
| `fnn-design` | the behaviour-fusion FNN: the hand design, tuned by anchored imitation (the comparison controller) |
| `ppo` / `ppo:PATH` | the shipped PPO baseline, or a train-ppo run / model directory |
| `expert` | the planner + pure-pursuit expert with the true map and pose (reference upper bound) |
| `expert-sensed` | the sensed-map teacher: plans only on what the robot's readings returned (the ceiling of this sensor suite) |
| `sb3:PATH` | any stable-baselines3 / sb3-contrib model zip (PPO, A2C, SAC, TD3, RecurrentPPO), read as data (`sb3_models`) |
| `module:attr` | your own: `attr` of an importable module, a controller object or a factory `f(env) -> controller` |

Any spec may carry a label, `LABEL=SPEC` (`mine=my_pkg.ctrl:make`), the name it gets in results and figures;
without one the spec itself is the label. A controller is anything with the stable-baselines3 call
`predict(obs, state=None, episode_start=None, deterministic=True) -> (action, state)`; `episode_start[0]`
is true on the first call of each episode, where a controller with memory resets it.

`fuzzy`, `fnn-table2` and `fnn-table3` take `@RULES`, a rule base for the 145 rules the paper does not print
(a name of `fnn_torch.rules.RULE_BASE_FILES`, e.g. `fuzzy@free_side`, or a rule CSV path); without it they
use the default `nearest_free` table. Trained models keep the rule base they were trained with.
"""

from __future__ import annotations

import functools
import importlib
import os
import re
import sys
from pathlib import Path
from typing import Any, NamedTuple

from ugv_common.config import unknown
from ugv_avoid.evaluation import check_action_scale
from ugv_common.resources import model_path

MODELS_DIR = model_path()
SHIPPED = {
    "fnn": MODELS_DIR / "fnn" / "model.pt",
    "fnn-memory": MODELS_DIR / "fnn_memory" / "model.pt",
    "fnn-design": MODELS_DIR / "fnn_design" / "model.pt",
    "fnn-paper": MODELS_DIR / "fnn_paper" / "model.pt",
    "ppo": MODELS_DIR / "ppo",
}
NAMES = ("fuzzy", "fnn-table2", "fnn-table3", "fnn-paper", "fnn", "fnn-memory", "fnn-design", "ppo", "expert", "expert-sensed")
WITH_PATH = ("fnn", "ppo", "sb3")
PATH_ONLY = ("sb3",)
WITH_RULES = ("fuzzy", "fnn-table2", "fnn-table3")
PYTHON = "python"
_PYTHON_TARGET = re.compile(r"[A-Za-z_]\w*(\.[A-Za-z_]\w*)*:[A-Za-z_]\w*(\.[A-Za-z_]\w*)*")
_LABEL = re.compile(r"[A-Za-z0-9_.+@-]+")


class Spec(NamedTuple):
    """A parsed controller spec: `name[:PATH]`, `name[@RULES]`, `sb3:PATH`, or `module:attr` (name PYTHON)."""

    name: str
    argument: str | None  # the PATH, or for PYTHON the `module:attr` target
    rules: str | None = None

    @property
    def path(self) -> Path | None:
        return Path(self.argument) if self.argument is not None and self.name != PYTHON else None


def check_label(label: str) -> str:
    """`label` when it can name a controller in results and figures, else ValueError."""
    if not isinstance(label, str) or not _LABEL.fullmatch(label):
        raise ValueError(f"controller label {label!r}: use letters, digits and _ . + @ - only")
    return label


def split_label(item: str) -> tuple[str, str]:
    """`LABEL=SPEC` -> (LABEL, SPEC); a bare SPEC is its own label. Raises ValueError for a malformed label."""
    label, sep, spec = item.partition("=")
    if not sep:
        return item, item
    check_label(label)
    if not spec:
        raise ValueError(f"controller {item!r}: nothing after {label}=")
    return label, spec


def parse_spec(spec: str) -> Spec:
    """Parse a spec (see the module table); nothing is loaded here.

    Raises:
        ValueError: an unknown name or rule base, a path or rule base where none is taken, or a missing path.
    """
    head, rules = spec, None
    if ":" not in spec and "@" in spec:  # a path may hold an "@"; a rule base comes only after a bare name
        head, _, rules = spec.partition("@")
    name, sep, path = head.partition(":")
    if name not in NAMES and name not in PATH_ONLY:
        if _PYTHON_TARGET.fullmatch(spec):
            return Spec(PYTHON, spec)
        raise ValueError(unknown("controller", name, NAMES + PATH_ONLY) + " (with :PATH), or module:attr (your own controller)")
    if sep and name not in WITH_PATH:
        raise ValueError(f"controller {name!r} takes no path (only {list(WITH_PATH)} do)")
    if sep and not path or name in PATH_ONLY and not sep:
        raise ValueError(f"controller {spec!r}: empty path")
    if rules is not None:
        if name not in WITH_RULES:
            raise ValueError(f"controller {name!r} takes no @RULES (only {list(WITH_RULES)} do; a trained model "
                             "keeps the rule base it was trained with)")
        from fnn_torch.rules import rule_base_path

        if not rule_base_path(rules).is_file():  # an unknown name raises here, with a suggestion
            raise ValueError(f"controller {spec!r}: no rule table {rules}")
    return Spec(name, path if sep else None, rules)


def _is_factory(target: Any) -> bool:
    return isinstance(target, type) or (callable(target) and not callable(getattr(target, "predict", None)))


def instantiate(target: Any, env, what: str):
    """`target` itself when it has `predict()`, else `target(env)` (a factory, or a class taking the env).

    Raises:
        ValueError: neither, or a factory that returns something without `predict()`.
    """
    if _is_factory(target):
        try:
            controller = target(env)
        except Exception as error:  # a user's code: report it in one line, as any bad controller
            raise ValueError(f"{what}: calling it with the env failed ({type(error).__name__}: {error}); a factory or "
                             "class is called as f(env)") from None
    else:
        controller = target
    if not callable(getattr(controller, "predict", None)):
        made = f" (what {what}(env) returned)" if controller is not target else ""
        raise ValueError(f"{what}: {type(controller).__name__}{made} has no predict(observation, state, episode_start, "
                         "deterministic) method")
    return controller


def load_python_controller(target: str, env):
    """`module:attr` -> the controller: `attr` (dots walk into it) of the module, imported by name.

    The working directory is put on the import path first (as `python -m` and uvicorn do), so a module next
    to the command is found.
    """
    module_name, _, attribute = target.partition(":")
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        value: Any = importlib.import_module(module_name)
    except ImportError as error:
        raise ValueError(f"{target}: cannot import {module_name!r} ({error})") from None
    for part in attribute.split("."):
        try:
            value = getattr(value, part)
        except AttributeError:
            raise ValueError(f"{target}: {module_name} has no attribute {attribute!r}") from None
    return instantiate(value, env, target)


def build_controller(source: Any, env):
    """A controller from a spec string (`make_controller`) or from a Python object / factory (the Python API)."""
    if isinstance(source, str):
        return make_controller(source, env)
    name = getattr(source, "__name__", type(source).__name__)
    controller = instantiate(source, env, name)
    if env is not None:
        check_action_scale(controller, env.unwrapped.config.max_turn_deg, name)
    return controller


def load_fnn(path: str | Path):
    """Load an FNN checkpoint of any kind (the paper's FNN, the grown FNN or the behaviour-fusion FNN)."""
    from fnn_torch.behaviour import FORMAT as BEHAVIOUR_FORMAT
    from fnn_torch.behaviour import BehaviourFusionFNN
    from fnn_torch.checkpoint import load_torch_file
    from fnn_torch.fnn import FuzzyNeuralNetwork
    from fnn_torch.grid_fnn import FORMAT as GRID_FORMAT
    from fnn_torch.grid_fnn import GridFNN

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such FNN checkpoint")
    checkpoint = load_torch_file(path, "FNN checkpoint")
    if isinstance(checkpoint, dict) and checkpoint.get("format") == BEHAVIOUR_FORMAT:
        return BehaviourFusionFNN.load(path)
    if isinstance(checkpoint, dict) and checkpoint.get("format") == GRID_FORMAT:
        return GridFNN.load(path)
    return FuzzyNeuralNetwork.load(path)


@functools.lru_cache(maxsize=32)  # a benchmark plan asks once per episode of a heading-mode group
def fnn_reads_route(spec: Spec) -> bool:
    """Whether the FNN of an `fnn[:PATH]` spec reads `observation="route"` (so it needs a goal point); False
    for a checkpoint that cannot be read (loading it later gives the one-line error)."""
    path = spec.path or SHIPPED["fnn"]
    try:
        return getattr(load_fnn(path), "observation", "standard") == "route"
    except ValueError:
        return False


def make_controller(spec: str, env):
    """Build the controller `spec` (see the module table) for `env`.

    Raises:
        ValueError: unknown name, a missing / corrupt model file (naming it, and the command that makes it), or
            a controller scaled for another `max_turn_deg` than `env`'s.
    """
    controller = _build(spec, env)
    if env is not None:
        check_action_scale(controller, env.unwrapped.config.max_turn_deg, spec)
    return controller


def _build(spec: str, env):
    parsed = parse_spec(spec)
    name, argument, rules, path = parsed.name, parsed.argument, parsed.rules, parsed.path
    if name == PYTHON:
        return load_python_controller(argument, env)
    if name == "sb3":
        from ugv_avoid.sb3_models import SB3Controller

        return SB3Controller(path, env)
    if name in WITH_RULES:
        from fnn_torch import FuzzyController, FuzzyParameters, RuleBase
        from fnn_torch.fnn import FuzzyNeuralNetwork

        rule_base = RuleBase.load(rules)
        if name == "fuzzy":
            return FuzzyController(FuzzyParameters.table2(), rule_base)
        return FuzzyNeuralNetwork(FuzzyParameters.load(name.removeprefix("fnn-")), rule_base)
    if name == "expert":
        from ugv_gym.expert import ExpertController

        return ExpertController(env)
    if name == "expert-sensed":
        from ugv_gym.sensed_expert import SensedExpertController

        return SensedExpertController(env)
    shipped = SHIPPED[name]
    target = path if path is not None else shipped
    if path is None and not shipped.exists():
        raise ValueError(f"shipped model {shipped} is missing; see README 'Reproducing the shipped models'")
    if name in ("fnn", "fnn-memory", "fnn-design", "fnn-paper"):
        return load_fnn(target)
    from ugv_avoid.ppo import PPOController

    return PPOController(target, env=env)
