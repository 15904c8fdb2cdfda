"""Package boundaries (docs/design.md 3): fnn_torch knows nothing of the env and its numpy parts need no torch;
ugv_gym never imports torch; ugv_common imports nothing of the project."""

import subprocess
import sys

MODULES = ["fnn_torch", "fnn_torch.membership", "fnn_torch.rules", "fnn_torch.parameters", "fnn_torch.inference",
           "fnn_torch.fuzzy", "fnn_torch.policy", "fnn_torch.fnn", "fnn_torch.training", "fnn_torch.atomic"]


def imported_after(code: str) -> set[str]:
    probe = f"import sys; {code}; print(' '.join(sorted(sys.modules)))"
    result = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stderr
    return set(result.stdout.split())


def test_fnn_torch_does_not_import_the_env_stack():
    modules = imported_after("; ".join(f"import {name}" for name in MODULES))
    assert not {"pymunk", "gymnasium", "ugv_gym"} & modules


def test_the_numpy_side_does_not_import_torch():
    modules = imported_after("import fnn_torch, fnn_torch.fuzzy, fnn_torch.membership, fnn_torch.inference")
    assert "torch" not in modules and "numpy" in modules


def test_ugv_gym_never_imports_torch_or_the_controllers():
    modules = imported_after("import gymnasium as gym, ugv_gym, ugv_gym.expert, ugv_gym.sensing, ugv_gym.fusion_c, "
                             "ugv_gym.sensor_log; gym.make('UGVAvoid-v0').reset(seed=0)")
    assert not {"torch", "fnn_torch", "ugv_avoid"} & modules


def test_ugv_common_imports_nothing_of_the_project():
    modules = imported_after("import ugv_common, ugv_common.config, ugv_common.resources, ugv_common.optional")
    assert not {"ugv_gym", "fnn_torch", "ugv_avoid", "numpy", "torch"} & modules
