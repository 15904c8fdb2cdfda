"""tune-ppo / tune-fnn: a study on SQLite storage runs its trials (on Ray workers too), prunes on validation
success, and resumes from the same storage after its process was killed mid-trial."""

import subprocess
import sys
import time

import optuna  # the dev extra installs it
import pytest

from ugv_avoid.tuning import fnn as tune_fnn
from ugv_avoid.tuning import ppo as tune_ppo

# The smallest PPO trial that trains and validates: 64 steps, two evaluations on one validation field.
TINY_PPO = ["--timesteps", "64", "--evaluations", "2", "--set", "n_envs=1", "--set", "n_steps=32", "--set", "eval_episodes=1",
            "--set", "progress_bar=false"]


def load(storage, name):
    return optuna.load_study(study_name=name, storage=storage)


def states(study):
    return sorted(t.state.name for t in study.get_trials(deepcopy=False))


@pytest.mark.slow  # about a minute; the default run keeps the local resume test below and the Ray equality tests
def test_tune_ppo_on_ray_workers_completes_and_resumes_from_its_storage(local_ray, tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    common = ["--storage", storage, "--study-name", "s", "--out", str(tmp_path / "trials"), *TINY_PPO]
    assert tune_ppo.main(["--trials", "2", "--backend", "ray", *common]) == 0
    study = load(storage, "s")
    finished = [t for t in study.trials if t.state.name in ("COMPLETE", "PRUNED")]
    assert len(finished) >= 2
    for trial in finished:  # each reported its validation success at the evaluation steps
        assert set(trial.intermediate_values) and all(0.0 <= v <= 1.0 for v in trial.intermediate_values.values())
        assert (tmp_path / "trials" / f"trial-{trial.number}" / "config.yaml").exists()
    # The same command with a larger target continues the study (in this process now).
    assert tune_ppo.main(["--trials", "3", *common]) == 0
    assert len([t for t in load(storage, "s").trials if t.state.name in ("COMPLETE", "PRUNED")]) == max(3, len(finished))


@pytest.mark.slow  # two fresh processes and three trials: about a minute and a half on 2 shared cores
def test_a_study_killed_mid_trial_resumes_from_the_same_storage(tmp_path):
    storage = f"sqlite:///{tmp_path / 'study.db'}"
    command = [sys.executable, "-m", "ugv_avoid.tuning.ppo", "--trials", "3", "--storage", storage, "--study-name", "k",
               "--grace-period", "3", "--out", str(tmp_path / "trials"), *TINY_PPO]
    process = subprocess.Popen(command, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline:  # kill it while its second trial runs
            time.sleep(0.5)
            try:
                current = states(load(storage, "k"))
            except (KeyError, optuna.exceptions.StorageInternalError):  # not created yet
                continue
            if current.count("COMPLETE") + current.count("PRUNED") >= 1 and "RUNNING" in current:
                break
        process.kill()
        process.wait()
    finally:
        if process.poll() is None:
            process.kill()
    assert "RUNNING" in states(load(storage, "k"))
    assert subprocess.run(command, capture_output=True, timeout=400).returncode == 0
    final = states(load(storage, "k"))
    # The killed trial was marked failed once its heartbeat went stale; three others finished.
    assert final.count("FAIL") == 1 and final.count("COMPLETE") + final.count("PRUNED") == 3 and "RUNNING" not in final


def test_tune_fnn_reports_every_validation_round(tmp_path):
    storage = f"sqlite:///{tmp_path / 'fnn.db'}"
    args = ["--trials", "1", "--storage", storage, "--study-name", "f", "--out", str(tmp_path / "trials"),
            "--set", "train_fields=1", "--set", "dagger_rounds=1", "--set", "dagger_fields=1", "--set", "validation_fields=1",
            "--set", "test_fields=1", "--set", "fit.epochs=1"]
    assert tune_fnn.main(args) == 0
    trials = load(storage, "f").trials
    assert [t.state.name for t in trials] == ["COMPLETE"]
    assert all(sorted(t.intermediate_values) == [0, 1] for t in trials)  # one report per round
    assert all(0.0 <= t.value <= 1.0 for t in trials)


def test_tuning_refuses_bad_arguments_in_one_line(tmp_path, capsys):
    assert tune_ppo.main(["--trials", "0", "--storage", str(tmp_path / "x.db")]) == 2
    assert "--trials: must be >= 1" in capsys.readouterr().err
    assert tune_fnn.main(["--storage", str(tmp_path / "y.db"), "--set", "preset=paper"]) == 2
    assert "tune-fnn prunes on closed-loop validation success" in capsys.readouterr().err


def test_a_pruned_ppo_trial_stops_at_its_first_evaluation(tmp_path):
    from ugv_avoid.cli import load_config
    from ugv_avoid.train_ppo import DEFAULT_CONFIG, PPOTrainConfig

    base = load_config(PPOTrainConfig, DEFAULT_CONFIG, ["n_envs=1", "n_steps=32", "eval_episodes=1", "progress_bar=false"])
    tuning = tune_ppo.PPOTuning(base, timesteps=128, evaluations=4)
    # A pruner that prunes every trial at its first report (no success reaches 1.1).
    study = optuna.create_study(direction="maximize", pruner=optuna.pruners.ThresholdPruner(lower=1.1))
    study.optimize(lambda trial: tune_ppo.objective(trial, tuning, tmp_path / "t"), n_trials=1)
    (trial,) = study.trials
    assert trial.state.name == "PRUNED"
    assert list(trial.intermediate_values) == [32]  # stopped after the first of its four evaluations
