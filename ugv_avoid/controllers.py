"""The controller registry: a name (or name:PATH, or name@RULES) -> a controller with the common `predict()`.

| spec | controller |
|---|---|
| `fuzzy` | the paper's Mamdani fuzzy controller, Table 2, centroid defuzzification |
| `fnn-table2` | the paper's FNN, untrained (Table 2): same rules, weighted-average defuzzifier |
| `fnn-table3` | the paper's FNN with the paper's trained values (Table 3, verbatim) |
| `fnn-paper` | the paper's 26-parameter FNN trained by the paper's procedure (shipped) |
| `fnn` / `fnn:PATH` | the shipped learned FNN (the grown FNN from Table 2, trained by DAgger against the sensed-map teacher, on the obstacle memory) or any FNN checkpoint |
| `fnn-design` | the behaviour-fusion FNN: the hand design, tuned by anchored imitation (the comparison controller) |
| `ppo` / `ppo:PATH` | the shipped PPO baseline, or a train-ppo run / model directory |
| `expert` | the planner + pure-pursuit expert with the true map and pose (reference upper bound) |
| `expert-sensed` | the sensed-map teacher: plans only on what the robot's readings returned (the ceiling of this sensor suite) |

`fuzzy`, `fnn-table2` and `fnn-table3` take `@RULES`, a rule base for the 145 rules the paper does not print
(a name of `fnn_torch.rules.RULE_BASE_FILES`, e.g. `fuzzy@free_side`, or a rule CSV path); without it they
use the default `nearest_free` table. Trained models keep the rule base they were trained with.
"""

from __future__ import annotations

from pathlib import Path
from typing import NamedTuple

import torch

from ugv_common.config import unknown
from ugv_avoid.evaluation import check_action_scale
from ugv_common.resources import model_path

MODELS_DIR = model_path()
SHIPPED = {
    "fnn": MODELS_DIR / "fnn" / "model.pt",
    "fnn-design": MODELS_DIR / "fnn_design" / "model.pt",
    "fnn-paper": MODELS_DIR / "fnn_paper" / "model.pt",
    "ppo": MODELS_DIR / "ppo",
}
NAMES = ("fuzzy", "fnn-table2", "fnn-table3", "fnn-paper", "fnn", "fnn-design", "ppo", "expert", "expert-sensed")
WITH_PATH = ("fnn", "ppo")
WITH_RULES = ("fuzzy", "fnn-table2", "fnn-table3")


class Spec(NamedTuple):
    """A parsed controller spec: `name[:PATH]` or `name[@RULES]`."""

    name: str
    path: Path | None
    rules: str | None


def parse_spec(spec: str) -> Spec:
    """Parse `name[:PATH]` / `name[@RULES]`, raising ValueError for an unknown name or rule base, or a path
    or rule base where none is taken."""
    head, rules = spec, None
    if ":" not in spec and "@" in spec:  # a path may hold an "@"; a rule base comes only after a bare name
        head, _, rules = spec.partition("@")
    name, sep, path = head.partition(":")
    if name not in NAMES:
        raise ValueError(unknown("controller", name, NAMES))
    if sep and name not in WITH_PATH:
        raise ValueError(f"controller {name!r} takes no path (only {list(WITH_PATH)} do)")
    if sep and not path:
        raise ValueError(f"controller {spec!r}: empty path")
    if rules is not None:
        if name not in WITH_RULES:
            raise ValueError(f"controller {name!r} takes no @RULES (only {list(WITH_RULES)} do; a trained model "
                             "keeps the rule base it was trained with)")
        from fnn_torch.rules import rule_base_path

        if not rule_base_path(rules).is_file():  # an unknown name raises here, with a suggestion
            raise ValueError(f"controller {spec!r}: no rule table {rules}")
    return Spec(name, Path(path) if sep else None, rules)


def load_fnn(path: str | Path):
    """Load an FNN checkpoint of any kind (the paper's FNN, the grown FNN or the behaviour-fusion FNN)."""
    from fnn_torch.behaviour import FORMAT as BEHAVIOUR_FORMAT
    from fnn_torch.behaviour import BehaviourFusionFNN
    from fnn_torch.fnn import FuzzyNeuralNetwork
    from fnn_torch.grid_fnn import FORMAT as GRID_FORMAT
    from fnn_torch.grid_fnn import GridFNN

    path = Path(path)
    if not path.is_file():
        raise ValueError(f"{path}: no such FNN checkpoint")
    try:
        checkpoint = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as error:  # torch raises many types for a corrupt file
        raise ValueError(f"{path}: not a readable FNN checkpoint ({type(error).__name__}: {error})") from None
    if isinstance(checkpoint, dict) and checkpoint.get("format") == BEHAVIOUR_FORMAT:
        return BehaviourFusionFNN.load(path)
    if isinstance(checkpoint, dict) and checkpoint.get("format") == GRID_FORMAT:
        return GridFNN.load(path)
    return FuzzyNeuralNetwork.load(path)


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
    name, path, rules = parse_spec(spec)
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
    if name in ("fnn", "fnn-design", "fnn-paper"):
        return load_fnn(target)
    from ugv_avoid.ppo import PPOController

    return PPOController(target, env=env)
