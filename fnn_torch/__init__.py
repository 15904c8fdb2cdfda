"""fnn_torch: the paper's fuzzy controller and fuzzy neural network (sections 3.2-3.3) as a library.

Numpy-only parts import eagerly; the torch parts (:class:`FuzzyNeuralNetwork`, :func:`fit`) import on
first use, so ``from fnn_torch import FuzzyController`` never loads torch.

Modules, by the paper's equations: ``membership`` (Eqs. 8-10), ``rules`` (the 160 rules, Table 1),
``parameters`` (Tables 2-3), ``inference`` (Eqs. 11-13), ``fuzzy`` (Mamdani controller), ``fnn`` (the FNN
``nn.Module``), ``training`` (Eqs. 14-16, ``fit``), ``policy`` (the common ``predict``).
"""

from fnn_torch.fuzzy import FuzzyController
from fnn_torch.parameters import PARAMETER_NAMES, FuzzyParameters
from fnn_torch.rules import Rule, RuleBase, load_rule_base
from ugv_common import __version__

_LAZY = {
    "FuzzyNeuralNetwork": "fnn_torch.fnn",
    "fit": "fnn_torch.training",
    "FitResult": "fnn_torch.training",
    "FitState": "fnn_torch.training",
    "TrainingConfig": "fnn_torch.training",
}

__all__ = ["__version__", "FuzzyController", "FuzzyParameters", "PARAMETER_NAMES", "Rule", "RuleBase", "load_rule_base", *_LAZY]


def __getattr__(name: str):
    if name in _LAZY:
        import importlib

        return getattr(importlib.import_module(_LAZY[name]), name)
    raise AttributeError(f"module 'fnn_torch' has no attribute {name!r}")
