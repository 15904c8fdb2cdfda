"""The native vector env against the pymunk env: same motion, contacts, rays, rewards (ideal sensors), the same
noise statistics (realistic sensors), the same rollout whatever N and slot, and clear refusals."""

import math

import gymnasium as gym
import numpy as np
import pytest
from env_helpers import assert_identical, empty_layout

import ugv_gym
from ugv_gym.vector_env import UGVAvoidVectorEnv, VectorEnvError


def make_vec(count, **kwargs):
    return gym.make_vec("UGVAvoid-v0", num_envs=count, vectorization_mode="vector_entry_point", **kwargs)


def first_episodes(count: int, seed: int, **settings) -> dict[str, float]:
    """Run `count` random-action episodes (robot i: seed + i) in the vector env and in the pymunk env side by
    side, each to its end; returns the worst differences and how often the step of the first contact agrees."""
    vector = make_vec(count, **settings)
    singles = [gym.make("UGVAvoid-v0", **settings) for _ in range(count)]
    observations, _ = vector.reset(seed=seed)
    single_obs = [env.reset(seed=seed + i)[0] for i, env in enumerate(singles)]
    worst = {"pose": 0.0, "rays": 0.0, "clearance": 0.0, "reward": 0.0, "observation": 0.0, "cost": 0.0}
    worst["observation"] = float(max(np.abs(observations[i] - single_obs[i]).max() for i in range(count)))
    rng = np.random.default_rng(seed)
    running = np.ones(count, dtype=bool)
    contact_vector = [None] * count
    contact_single = [None] * count
    end_vector = [None] * count
    end_single = [None] * count
    step = 0
    while running.any():
        step += 1
        actions = rng.uniform(-1, 1, (count,) + vector.single_action_space.shape).astype(np.float32)
        observations, rewards, terminated, truncated, info = vector.step(actions)
        for i in np.flatnonzero(running):
            obs, reward, s_terminated, s_truncated, s_info = singles[i].step(actions[i])
            worst["pose"] = max(worst["pose"], float(np.abs(np.subtract(s_info["pose"], info["pose"][i])).max()))
            worst["rays"] = max(worst["rays"], float(np.abs(s_info["ray_distances_m"] - info["ray_distances_m"][i]).max()))
            worst["clearance"] = max(worst["clearance"], abs(s_info["clearance_m"] - info["clearance_m"][i]))
            worst["reward"] = max(worst["reward"], abs(reward - rewards[i]))
            worst["cost"] = max(worst["cost"], abs(s_info["cost"] - info["cost"][i]))
            worst["observation"] = max(worst["observation"], float(np.abs(obs - observations[i]).max()))
            if s_info["contacts"] and contact_single[i] is None:
                contact_single[i] = step
            if info["contacts"][i] and contact_vector[i] is None:
                contact_vector[i] = step
            vector_done = bool(terminated[i] or truncated[i])
            single_done = bool(s_terminated or s_truncated)
            if vector_done:
                end_vector[i] = step
            if single_done:
                end_single[i] = step
            if vector_done or single_done:
                running[i] = False
    agree = np.mean([a == b and c == d for a, b, c, d in zip(contact_vector, contact_single, end_vector, end_single)])
    contacts = sum(c is not None for c in contact_single)
    return {**worst, "contact_agreement": float(agree), "episodes_with_contact": contacts}


@pytest.mark.parametrize("scenario", ["random", "paper"])
def test_ideal_sensors_give_the_pymunk_envs_poses_distances_and_first_contact(scenario):
    result = first_episodes(40, seed=500, scenario=scenario, sensors="ideal")
    assert result["pose"] < 1e-6 and result["rays"] < 1e-6 and result["clearance"] < 1e-6, result
    assert result["reward"] < 1e-6 and result["observation"] < 1e-4, result
    assert result["episodes_with_contact"] >= 20  # random actions do hit things
    assert result["contact_agreement"] >= 0.95, result


@pytest.mark.slow
def test_first_contact_agrees_in_at_least_995_of_1000_random_action_episodes():
    results = [first_episodes(100, seed=10_000 + 100 * k, scenario="random", sensors="ideal") for k in range(10)]
    agreement = np.mean([r["contact_agreement"] for r in results])
    assert max(r["pose"] for r in results) < 1e-6 and max(r["rays"] for r in results) < 1e-6
    assert agreement >= 0.995, agreement


@pytest.mark.parametrize("settings", [
    {"on_collision": "continue", "step_length_action": True},
    {"goal_mode": "heading"},
    {"reward": {"progress_metric": "geodesic", "clearance": -2.0, "smoothness": -0.3, "steering": -0.2}},
    {"on_collision": "continue", "cost_clearance_m": 0.15},  # the safe-RL cost, graded near obstacles
])
def test_other_settings_agree_too(settings):
    result = first_episodes(8, seed=7, scenario="random", sensors="ideal", **settings)
    assert result["pose"] < 1e-6 and result["rays"] < 1e-6 and result["reward"] < 1e-6, result
    assert result["cost"] < 1e-6, result
    assert result["contact_agreement"] == 1.0, result


@pytest.mark.parametrize("scenario, settings", [
    ("random", {"body": "circle", "body_radius_m": 0.12}),
    ("paper-random", {"body": "circle"}),  # the default radius, the rectangle's turning circle
])
def test_the_circle_body_and_paper_random_fields_agree_too(scenario, settings):
    result = first_episodes(12, seed=11, scenario=scenario, sensors="ideal", **settings)
    assert result["pose"] < 1e-6 and result["rays"] < 1e-6 and result["clearance"] < 1e-6, result
    assert result["reward"] < 1e-6 and result["episodes_with_contact"] >= 6, result
    assert result["contact_agreement"] >= 11 / 12, result


@pytest.mark.parametrize("sensors", ["ideal", "realistic"])
def test_the_obstacle_memory_observes_as_in_the_single_env(sensors):
    """observation="memory" in the vector env: the single env's observations, step for step, and not the
    standard ones (the memory does hold hits the current readings miss)."""
    result = first_episodes(12, seed=30, scenario="random", sensors=sensors, observation="memory")
    assert result["observation"] < 1e-4 and result["pose"] < 1e-6, result
    standard, memory = make_vec(4, scenario="random", sensors=sensors), make_vec(4, scenario="random", sensors=sensors,
                                                                            observation="memory")
    standard.reset(seed=30)
    memory.reset(seed=30)
    differs = False
    for _ in range(40):
        actions = np.full((4, 1), 0.5, dtype=np.float32)  # turning: earlier hits leave the beams
        a, b = standard.step(actions)[0], memory.step(actions)[0]
        assert np.all(b[:, :5] <= a[:, :5] + 1e-6)  # the memory only adds obstacles
        differs |= bool(np.any(b[:, :5] < a[:, :5] - 1.0))
    assert differs


def test_the_route_observes_as_in_the_single_env():
    """observation="route" in the vector env: the single env's observations (route bearing included), step for step."""
    result = first_episodes(8, seed=30, scenario="random", sensors="realistic", observation="route")
    assert result["observation"] < 1e-4 and result["pose"] < 1e-6, result


@pytest.mark.parametrize("observation", ["standard", "memory", "route"])
def test_same_seed_same_rollout_bit_for_bit_whatever_n_and_slot(observation):
    settings = dict(scenario="random", faults="harsh", observation=observation)

    def rollout(count, seeds, slot, steps=120):
        env = make_vec(count, **settings)
        observations, info = env.reset(seed=seeds)
        records = [(observations[slot], env.unwrapped.robot_info(info, slot))]
        rng = np.random.default_rng(3)
        for _ in range(steps):
            actions = rng.uniform(-1, 1, (1, 1)).astype(np.float32).repeat(count, axis=0)
            observations, rewards, terminated, truncated, info = env.step(actions)
            records.append((observations[slot], rewards[slot], terminated[slot], truncated[slot], env.unwrapped.robot_info(info, slot)))
        return records

    alone = rollout(1, [42], 0)
    among = rollout(5, [7, 8, 9, 42, 11], 3)
    assert_identical(alone, among)
    assert any(r[2] or r[3] for r in alone[1:])  # the rollout went through an auto-reset


def test_realistic_sensors_have_the_single_envs_noise_statistics():
    """Front readings of a robot facing a wall 50 cm ahead, over many episodes (fresh per-episode biases):
    mean and standard deviation agree with the pymunk env's within their confidence intervals."""
    layout = empty_layout(start=(1.0, 2.5, 0.0), goal=(4.5, 4.5),
                          obstacles=[{"type": "rectangle", "center": [1.0 + 0.14 + 0.5 + 0.05, 2.5], "size": [0.1, 2.0]}])
    episodes = 300
    vector = make_vec(episodes, scenario="random")
    _, info = vector.reset(seed=0, options={"layouts": [layout] * episodes})
    vector_front = info["range_readings_cm"][:, 2].reshape(episodes, 2, -1)
    env = gym.make("UGVAvoid-v0")
    single_front = []
    for seed in range(100_000, 100_000 + episodes):
        _, s_info = env.reset(seed=seed, options={"layout": layout})
        single_front.append(s_info["range_readings_cm"][2])
    single_front = np.array(single_front)
    for column, name in ((0, "ultrasonic"), (1, "infrared")):
        a, b = vector_front[:, column].ravel(), single_front[:, column].ravel()
        a, b = a[a < 100.0], b[b < 100.0]  # readings of the wall (not timeouts or ghosts)
        # Episode-level biases (temperature, gain) correlate the k samples of an episode: use episode means.
        ma, mb = vector_front[:, column].mean(axis=1), single_front[:, column].mean(axis=1)
        se = math.sqrt(ma.var(ddof=1) / len(ma) + mb.var(ddof=1) / len(mb))
        assert abs(ma.mean() - mb.mean()) <= 4.5 * se, (name, ma.mean(), mb.mean(), se)
        ratio = a.std(ddof=1) / b.std(ddof=1)
        assert abs(math.log(ratio)) <= 4.5 * math.sqrt(2.0 / len(ma)), (name, ratio)
        assert abs(a.mean() - 50.0) < 2.0 and abs(b.mean() - 50.0) < 2.0


def test_same_step_autoreset_returns_the_final_observation_in_info():
    env = make_vec(3, scenario="paper", sensors="ideal", autoreset_mode="SameStep")
    env.reset(seed=0)
    for _ in range(700):
        observations, rewards, terminated, truncated, info = env.step(np.zeros((3, 1), dtype=np.float32))
        done = terminated | truncated
        if done.any():
            break
    assert done.any() and info["_final_obs"].tolist() == done.tolist()
    i = int(np.flatnonzero(done)[0])
    assert not np.array_equal(info["final_obs"][i], observations[i])  # the returned one is the new episode's
    assert info["final_info"]["collision"][i] or info["final_info"]["reached_goal"][i] or truncated[i]
    assert env.unwrapped.steps[i] == 0


def test_next_step_autoreset_resets_on_the_step_after_the_end():
    env = make_vec(2, scenario="paper", sensors="ideal")
    env.reset(seed=0)
    for _ in range(700):
        _, _, terminated, truncated, _ = env.step(np.zeros((2, 1), dtype=np.float32))
        if (terminated | truncated).any():
            break
    i = int(np.flatnonzero(terminated | truncated)[0])
    observations, rewards, terminated, truncated, info = env.step(np.zeros((2, 1), dtype=np.float32))
    assert rewards[i] == 0.0 and not terminated[i] and not info["_deflection_deg"][i]
    assert info["pose"][i][:2].tolist() == pytest.approx([env.unwrapped.layouts[i].start.x, env.unwrapped.layouts[i].start.y])


def test_reset_mask_and_layouts_reset_chosen_robots_on_chosen_fields():
    env = make_vec(3, scenario="random", sensors="ideal", autoreset_mode="Disabled")
    env.reset(seed=[1, 2, 3])
    env.step(np.zeros((3, 1), dtype=np.float32))
    layout = empty_layout(start=(2.0, 2.0, 90.0), goal=(2.0, 4.5))
    observations, info = env.reset(seed=[None, 50, None], options={"reset_mask": [False, True, False], "layouts": [None, layout, None]})
    assert info["_pose"].tolist() == [False, True, False]
    assert info["pose"][1].tolist() == pytest.approx([2.0, 2.0, 90.0])
    assert env.unwrapped.steps.tolist() == [1, 0, 1]


@pytest.mark.parametrize("kwargs, message", [
    ({"render_mode": "rgb_array"}, "does not render"),
    ({"sensors": "realistc"}, "did you mean 'realistic'"),
    ({"scenario": "nowhere.yaml"}, "nowhere.yaml"),
])
def test_settings_it_cannot_serve_are_refused_when_made(kwargs, message):
    with pytest.raises(ValueError, match=message):
        make_vec(2, **kwargs)


def test_a_setting_without_vector_support_is_refused_not_ignored(monkeypatch):
    import ugv_gym.vector_env as vector_env

    monkeypatch.setattr(vector_env, "SERVED_SETTINGS", vector_env.SERVED_SETTINGS - {"faults"})
    with pytest.raises(VectorEnvError, match=r"faults='mild': not served by the vector env"):
        make_vec(2, faults="mild")
    make_vec(2)  # the default value of an unserved setting is fine


def test_bad_actions_raise():
    env = make_vec(2, sensors="ideal")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="must be finite"):
        env.step(np.array([[0.0], [np.nan]], dtype=np.float32))
    with pytest.raises(ValueError, match=r"expected shape \(2, 1\)"):
        env.step(np.zeros((2, 2), dtype=np.float32))


def test_make_vec_builds_the_native_env_with_spaces_and_the_time_limit():
    env = make_vec(4, sensors="ideal")
    assert isinstance(env.unwrapped, UGVAvoidVectorEnv) and env.num_envs == 4
    assert env.observation_space.shape == (4, 6) and env.action_space.shape == (4, 1)
    assert env.unwrapped.max_episode_steps == ugv_gym.MAX_EPISODE_STEPS
    observations, _ = env.reset(seed=0)
    assert env.single_observation_space.contains(observations[0])
