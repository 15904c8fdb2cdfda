"""UGVAvoid-v0: API conformance, determinism, copying and vectorisation."""

import copy
import math
import pickle

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import assert_identical, empty_layout, rollout

import ugv_gym
from ugv_common.config import ConfigError


def test_gymnasium_env_checker_passes_without_warnings():
    from gymnasium.utils.env_checker import check_env

    for scenario in ("paper", "random"):
        env = gym.make("UGVAvoid-v0", scenario=scenario, render_mode="rgb_array")
        check_env(env.unwrapped, skip_render_check=False)  # warnings are errors in this test run
        env.close()


def test_stable_baselines3_env_checker_passes_without_warnings():
    from stable_baselines3.common.env_checker import check_env

    env = gym.make("UGVAvoid-v0", scenario="random")
    check_env(env, warn=True)


def test_make_without_import_uses_module_prefix():
    env = gym.make("ugv_gym:UGVAvoid-v0")
    assert env.spec.max_episode_steps == ugv_gym.MAX_EPISODE_STEPS
    obs, _ = env.reset(seed=0)
    assert env.observation_space.contains(obs)


def test_same_seed_gives_bit_identical_1000_step_rollout():
    records = [rollout(gym.make("UGVAvoid-v0", scenario="random"), seed=7, steps=1000) for _ in range(2)]
    assert len(records[0]) > 1000
    assert_identical(records[0], records[1])
    other = rollout(gym.make("UGVAvoid-v0", scenario="random"), seed=8, steps=50)
    assert not np.array_equal(records[0][0][0], other[0][0]), "different seeds should give different fields"


@pytest.mark.parametrize("copier", [copy.deepcopy, lambda env: pickle.loads(pickle.dumps(env))], ids=["deepcopy", "pickle"])
def test_copy_mid_episode_continues_identically(copier):
    env = gym.make("UGVAvoid-v0", scenario="random", on_collision="continue")
    env.reset(seed=3)
    rng = np.random.default_rng(1)
    for _ in range(40):
        env.step(rng.uniform(-1, 1, 1).astype(np.float32))
    twin = copier(env)
    actions = rng.uniform(-1, 1, (60, 1)).astype(np.float32)
    original = [env.step(a) for a in actions]
    copied = [twin.step(a) for a in actions]
    assert_identical(original, copied)


def _vector_rollout(vector_cls, steps=120):
    envs = vector_cls([lambda: gym.make("UGVAvoid-v0", scenario="random") for _ in range(2)])
    obs, _ = envs.reset(seed=[11, 12])
    rng = np.random.default_rng(5)
    trace = [obs]
    rewards = []
    for _ in range(steps):
        obs, reward, terminated, truncated, _ = envs.step(rng.uniform(-1, 1, (2, 1)).astype(np.float32))
        trace.append(obs)
        rewards.append(reward)
    envs.close()
    return np.array(trace), np.array(rewards)


def test_sync_and_async_vector_envs_agree():
    sync_obs, sync_rewards = _vector_rollout(gym.vector.SyncVectorEnv)
    async_obs, async_rewards = _vector_rollout(gym.vector.AsyncVectorEnv)
    assert np.array_equal(sync_obs, async_obs)
    assert np.array_equal(sync_rewards, async_rewards)


def test_random_action_fuzz_keeps_observations_in_space():
    env = gym.make("UGVAvoid-v0", scenario="random")
    rng = np.random.default_rng(0)
    for seed in range(100):
        obs, _ = env.reset(seed=seed)
        assert env.observation_space.contains(obs)
        for _ in range(30):
            # Include out-of-range actions: they are clipped, not rejected.
            obs, reward, terminated, truncated, info = env.step(rng.uniform(-1.5, 1.5, 1).astype(np.float32))
            assert env.observation_space.contains(obs), (seed, obs)
            assert np.isfinite(reward) and np.all(np.isfinite(obs))
            if terminated or truncated:
                break


@pytest.mark.parametrize("action", [np.array([np.nan], dtype=np.float32), np.array([np.inf], dtype=np.float32), [float("-inf")]])
def test_non_finite_action_raises(action):
    env = gym.make("UGVAvoid-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action: must be finite"):
        env.step(action)


def test_wrong_action_shape_raises():
    env = gym.make("UGVAvoid-v0").unwrapped
    env.reset(seed=0)
    with pytest.raises(ValueError, match="action: expected shape"):
        env.step(np.zeros(2, dtype=np.float32))


def test_out_of_range_action_is_clipped():
    env = gym.make("UGVAvoid-v0").unwrapped
    env.reset(seed=0)
    _, _, _, _, info = env.step(np.array([3.0], dtype=np.float32))
    assert info["deflection_deg"] == pytest.approx(80.0)


def test_info_has_documented_keys_and_reward_terms_sum_to_reward():
    env = gym.make("UGVAvoid-v0", scenario="random")
    env.reset(seed=2)
    _, reward, _, _, info = env.step(np.array([0.0], dtype=np.float32))
    for key in ("pose", "clearance_m", "collision", "reached_goal", "distance_to_goal_m", "path_length_m",
                "ray_distances_m", "sensed_distances_cm", "reward_terms", "contacts", "time_s"):
        assert key in info
    assert tuple(info["reward_terms"]) == ("progress", "goal", "collision", "step", "clearance", "smoothness", "steering")
    assert reward == pytest.approx(sum(info["reward_terms"].values()))
    assert info["path_length_m"] == pytest.approx(0.05)


def test_smoothness_and_steering_terms_price_the_change_of_tg_and_tg_beyond_the_threshold():
    env = gym.make("UGVAvoid-v0", reward={"smoothness": -0.5, "steering": -2.0, "steering_threshold_deg": 10.0})
    env.reset(seed=0, options={"layout": empty_layout(start=(2.0, 2.0, 0.0), goal=(4.5, 4.5))})
    expected = []
    previous = 0.0  # the episode starts from TG = 0
    for action in (0.5, 0.5, -0.25, 0.1):
        _, reward, _, _, info = env.step(np.array([action], dtype=np.float32))
        tg = action * 80.0
        assert info["reward_terms"]["smoothness"] == pytest.approx(-0.5 * abs(tg - previous) / 80.0)
        assert info["reward_terms"]["steering"] == pytest.approx(-2.0 * max(0.0, abs(tg) - 10.0) / 80.0)
        assert reward == pytest.approx(sum(info["reward_terms"].values()))
        expected.append(info["reward_terms"]["smoothness"])
        previous = tg
    assert expected[1] == 0.0 and expected[0] == expected[2] * 40.0 / 60.0  # the same TG twice costs nothing
    env.reset(seed=0, options={"layout": empty_layout(start=(2.0, 2.0, 0.0), goal=(4.5, 4.5))})
    _, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
    assert info["reward_terms"]["smoothness"] == 0.0 and info["reward_terms"]["steering"] == 0.0  # reset forgets the last TG
    with pytest.raises(ValueError, match="steering_threshold_deg"):
        gym.make("UGVAvoid-v0", reward={"steering_threshold_deg": -1.0})


def test_reaching_the_goal_terminates_with_bonus():
    layout = empty_layout(start=(1.0, 1.0, 0.0), goal=(1.5, 1.0))
    env = gym.make("UGVAvoid-v0")
    env.reset(seed=0, options={"layout": layout})
    for step in range(20):
        obs, reward, terminated, truncated, info = env.step(np.array([0.0], dtype=np.float32))
        if terminated:
            break
    assert info["reached_goal"] and not info["collision"]
    assert info["reward_terms"]["goal"] == 10.0
    assert info["distance_to_goal_m"] <= 0.2
    assert step + 1 == 6  # 0.5 m to go, goal radius 0.2 m, 5 cm steps


def test_goal_bearing_sign_negative_means_left():
    # Facing +x with the goal straight up (+y) the goal is to the left: theta = -90.
    env = gym.make("UGVAvoid-v0", sensors="ideal")  # exact bearing: a perfect compass
    obs, _ = env.reset(seed=0, options={"layout": empty_layout(start=(1.0, 1.0, 0.0), goal=(1.0, 4.0))})
    assert obs[5] == pytest.approx(-90.0)
    # The turn is clipped to 80 deg left; after the 5 cm advance the goal is still a little to the left.
    obs, *_ = env.step(np.array([-90.0 / 80.0], dtype=np.float32))
    x, y = 1.0 + 0.05 * math.cos(math.radians(80)), 1.0 + 0.05 * math.sin(math.radians(80))
    expected = 80.0 - math.degrees(math.atan2(4.0 - y, 1.0 - x))
    assert expected < 0 and obs[5] == pytest.approx(expected, abs=1e-4)


def test_continue_mode_counts_contacts_and_keeps_the_body_outside():
    layout = empty_layout(start=(1.0, 1.0, 0.0), goal=(4.5, 4.5),
                          obstacles=[{"type": "rectangle", "center": [1.4, 1.0], "size": [0.2, 1.0]}])
    env = gym.make("UGVAvoid-v0", on_collision="continue")
    env.reset(seed=0, options={"layout": layout})
    collided_steps = 0
    for _ in range(10):
        _, reward, terminated, _, info = env.step(np.array([0.0], dtype=np.float32))
        assert not terminated
        collided_steps += info["collision"]
        assert not env.unwrapped.world.in_contact()
    assert collided_steps >= 5
    assert info["contacts"] == collided_steps
    # The body stops at its last contact-free sub-step, within one sub-step (1 cm) of the face at x = 1.3.
    assert 1.3 - 0.14 - 0.0101 <= info["pose"][0] < 1.3 - 0.14


@pytest.mark.parametrize("cost_clearance_m", [0.0, 0.15])
def test_cost_is_one_on_contact_steps_and_optionally_grows_near_obstacles(cost_clearance_m):
    layout = empty_layout(start=(1.0, 1.0, 0.0), goal=(4.5, 4.5),
                          obstacles=[{"type": "rectangle", "center": [1.6, 1.0], "size": [0.2, 1.0]}])
    env = gym.make("UGVAvoid-v0", on_collision="continue", cost_clearance_m=cost_clearance_m)
    _, info = env.reset(seed=0, options={"layout": layout})
    assert info["cost"] == 0.0
    costs, clearances, contacts = [], [], []
    for _ in range(12):
        _, _, _, _, info = env.step(np.array([0.0], dtype=np.float32))
        costs.append(info["cost"])
        clearances.append(info["clearance_m"])
        contacts.append(info["collision"])
    assert any(contacts) and not all(contacts)
    for cost, clearance, contact in zip(costs, clearances, contacts):
        if contact:
            assert cost == 1.0
        elif cost_clearance_m and clearance < cost_clearance_m:
            assert cost == pytest.approx((cost_clearance_m - clearance) / cost_clearance_m) and 0.0 < cost < 1.0
        else:
            assert cost == 0.0
    # The clearance cost charged steps before the first contact; the contact cost alone did not.
    before_contact = costs[:contacts.index(True)]
    assert (sum(before_contact) > 0) == bool(cost_clearance_m)


def test_terminate_mode_ends_at_first_contact():
    layout = empty_layout(start=(1.0, 1.0, 0.0), obstacles=[{"type": "rectangle", "center": [1.4, 1.0], "size": [0.2, 1.0]}])
    env = gym.make("UGVAvoid-v0")
    env.reset(seed=0, options={"layout": layout})
    for _ in range(10):
        _, reward, terminated, _, info = env.step(np.array([0.0], dtype=np.float32))
        if terminated:
            break
    assert info["collision"] and terminated and not info["reached_goal"]
    assert info["clearance_m"] == 0.0
    assert info["reward_terms"]["collision"] == -10.0


def test_heading_goal_mode_succeeds_on_the_far_side():
    env = gym.make("UGVAvoid-v0", goal_mode="heading", goal_heading_deg=90.0, sensors="ideal")  # exact bearing
    obs, _ = env.reset(seed=0, options={"layout": empty_layout(width=3.0, height=3.0, start=(1.5, 0.5, 45.0), goal=(1.5, 2.5))})
    assert obs[5] == pytest.approx(-45.0)  # the goal heading (up) is 45 deg to the left
    env.step(np.array([-45.0 / 80.0], dtype=np.float32))
    for _ in range(100):
        obs, _, terminated, _, info = env.step(np.array([0.0], dtype=np.float32))
        if terminated:
            break
    assert info["reached_goal"]
    assert info["pose"][1] >= 3.0 - 0.5


def test_layout_file_scenario_and_reset_option(tmp_path):
    path = tmp_path / "corridor.yaml"
    import yaml

    path.write_text(yaml.safe_dump(empty_layout(obstacles=[{"type": "circle", "center": [2.5, 2.5], "radius": 0.4}])))
    before = path.read_bytes()
    env = gym.make("UGVAvoid-v0", scenario=str(path))
    _, info = env.reset(seed=0)
    assert info["scenario"] == "corridor"
    assert env.unwrapped.layout.obstacles[0].radius == 0.4
    assert path.read_bytes() == before  # the file is never modified
    _, info = env.reset(options={"layout": empty_layout()})
    assert env.unwrapped.layout.obstacles == ()
    _, info = env.reset()
    assert info["scenario"] == "corridor"  # the option applies to one episode only


def test_unknown_reset_option_is_rejected():
    env = gym.make("UGVAvoid-v0").unwrapped
    with pytest.raises(ValueError, match="reset options"):
        env.reset(options={"layuot": {}})


def test_rgb_array_rendering_and_record_video(tmp_path):
    from gymnasium.wrappers import RecordVideo

    env = gym.make("UGVAvoid-v0", scenario="random", render_mode="rgb_array")
    env.reset(seed=0)
    frame = env.render()
    assert frame.shape == (600, 600, 3) and frame.dtype == np.uint8
    assert len(np.unique(frame.reshape(-1, 3), axis=0)) > 3
    video = RecordVideo(env, str(tmp_path / "videos"), episode_trigger=lambda episode: True, disable_logger=True)
    video.reset(seed=0)
    for _ in range(5):
        video.step(np.array([0.1], dtype=np.float32))
    video.close()
    assert list((tmp_path / "videos").glob("*.mp4"))


def test_make_kwargs_override_and_unknown_keys_are_rejected():
    env = gym.make("UGVAvoid-v0", step_length_m=0.1, reward={"goal": 5.0})
    assert env.unwrapped.config.step_length_m == 0.1
    assert env.unwrapped.config.reward.goal == 5.0
    assert env.unwrapped.config.reward.collision == -10.0  # nested overrides merge key by key
    with pytest.raises(ConfigError, match="unknown config key 'step_lenght_m' \\(did you mean 'step_length_m'\\?\\)"):
        gym.make("UGVAvoid-v0", step_lenght_m=0.1)
    with pytest.raises(ConfigError, match="reward.goall"):
        gym.make("UGVAvoid-v0", reward={"goall": 1.0})
    with pytest.raises(ConfigError, match="on_collision: unknown value 'continu' \\(did you mean 'continue'\\?\\)"):
        gym.make("UGVAvoid-v0", on_collision="continu")
    with pytest.raises(ConfigError, match=r"step_length_m: must be in \[0.001, 1.0\], got -1.0"):
        gym.make("UGVAvoid-v0", step_length_m=-1.0)
    with pytest.raises(ConfigError, match="scenario"):
        gym.make("UGVAvoid-v0", scenario="radnom")


def test_config_presets_load_and_default_yaml_matches_dataclass():
    from ugv_common.config import load_yaml, to_dict
    from ugv_common.resources import config_path

    assert load_yaml(config_path("env", "default.yaml")) == to_dict(ugv_gym.EnvConfig())
    assert ugv_gym.load_env_config("random").scenario == "random"
    assert ugv_gym.load_env_config("heading").goal_mode == "heading"
    with pytest.raises(ConfigError, match="unknown env preset 'nope'"):
        ugv_gym.load_env_config("nope")


def test_optional_step_length_action():
    env = gym.make("UGVAvoid-v0", sensors="ideal", step_length_action=True, step_length_range_m=[0.02, 0.10])
    assert env.action_space.shape == (2,)
    env.reset(seed=0, options={"layout": empty_layout(start=(1.0, 1.0, 0.0))})
    _, _, _, _, info = env.step(np.array([0.0, -1.0], dtype=np.float32))
    assert info["path_length_m"] == pytest.approx(0.02)
    _, _, _, _, info = env.step(np.array([0.0, 1.0], dtype=np.float32))
    assert info["path_length_m"] == pytest.approx(0.12)
    with pytest.raises(ValueError, match="expected shape \\(2,\\)"):
        env.step(np.array([0.0], dtype=np.float32))
    from stable_baselines3.common.env_checker import check_env

    check_env(gym.make("UGVAvoid-v0", scenario="random", step_length_action=True), warn=True)
