"""The benchmark's plan refuses what it would otherwise replace silently, and lets controllers sit out a
group they cannot drive; a user's factory that raises is a one-line error; --force reuses a folder that an
earlier --tensorboard run wrote."""

import pytest

from ugv_avoid.benchmark import plan_benchmark
from ugv_avoid.benchmark.report import is_output
from ugv_avoid.cli import UsageError
from ugv_avoid.controllers import instantiate
from ugv_avoid.output_folder import claim_output_folder
from ugv_gym.env_config import load_env_config


def test_the_default_controllers_that_need_a_goal_point_sit_out_a_heading_only_run():
    plan = plan_benchmark(None, "heading", episodes=1)
    assert {"expert", "expert-sensed"} <= set(plan.skipped) and "goal point" in plan.skipped["expert"]
    assert not {"expert", "expert-sensed"} & set(plan.controllers) and "fuzzy" in plan.controllers


def test_a_labelled_spec_is_judged_by_its_spec_in_the_heading_group():
    plan = plan_benchmark("mine=fuzzy,e=expert", "paper,heading", episodes=1)
    paper, heading = plan.scenarios
    assert plan.controllers_for(paper) == ("mine", "e")
    assert plan.controllers_for(heading) == ("mine",)


@pytest.mark.parametrize("setting, flag", [({"scenario": "random"}, "--scenarios"), ({"faults": "mild"}, "--faults"),
                                           ({"observation": "memory"}, "observation it was trained on")])
def test_env_settings_that_the_benchmark_sets_itself_are_refused(setting, flag):
    with pytest.raises(UsageError, match=f"the env config sets {next(iter(setting))}=.*{flag}"):
        plan_benchmark("fuzzy", "random:1", episodes=1, env=load_env_config(None, **setting))


def test_a_factory_that_raises_is_one_clear_error():
    class NeedsNoEnv:
        def __init__(self):  # takes no env: called as a factory f(env), it raises TypeError
            self.steps = 0

        def predict(self, observation, state=None, episode_start=None, deterministic=True):
            return observation[:1], state

    with pytest.raises(ValueError, match=r"^mine: calling it with the env failed \(TypeError: .*f\(env\)"):
        instantiate(NeedsNoEnv, None, "mine")


def test_force_reuses_a_folder_with_the_tensorboard_events_and_keeps_foreign_pictures(tmp_path):
    out = tmp_path / "run"
    (out / "tensorboard").mkdir(parents=True)
    (out / "tensorboard" / "events.out").write_text("x")
    (out / "results.csv").write_text("x")
    (out / "trajectories_paper.png").write_bytes(b"x")
    with claim_output_folder(out, True, is_output) as claimed:
        assert claimed == out
    assert sorted(p.name for p in out.iterdir()) == [".lock"]
    (out / "photo.png").write_bytes(b"mine")
    with pytest.raises(UsageError, match="photo.png is not one"):
        with claim_output_folder(out, True, is_output):
            raise AssertionError("a folder holding a foreign file was claimed")
    assert (out / "photo.png").read_bytes() == b"mine"


def test_a_ppo_model_is_fed_the_observation_it_was_trained_on(tmp_path):
    import json
    import shutil

    from ugv_avoid.controllers import SHIPPED
    from ugv_avoid.evaluation import observation_of
    from ugv_avoid.ppo import PPOController

    model = tmp_path / "ppo"
    shutil.copytree(SHIPPED["ppo"], model)
    meta = json.loads((model / "controller.json").read_text())
    assert observation_of(PPOController(model)) == meta["env"]["observation"] == "route"  # the shipped ppo's
    for observation in ("memory", "standard"):
        meta["env"]["observation"] = observation
        (model / "controller.json").write_text(json.dumps(meta))
        assert observation_of(PPOController(model)) == observation
