"""scripts/validate_fnn.py: `--set` reaches every episode's env, the line has the SPL; a bad key is a one-line usage error."""

import pytest


def test_env_settings_reach_the_closed_loop_and_bad_keys_are_refused(load_script, monkeypatch, capsys):
    script = load_script("validate_fnn")
    seen = []
    real_run_batch = script.run_batch_with_layouts

    def recording_run_batch(model, episodes, env):
        seen.append((len(episodes), env))
        return real_run_batch(model, episodes, env)

    monkeypatch.setattr(script, "run_batch_with_layouts", recording_run_batch)
    assert script.main(["--fields", "2", "--set", "memory.max_age_steps=60", "fnn-design"]) == 0
    ((count, env),) = seen
    assert count == 2 and env.scenario == "random" and env.memory.max_age_steps == 60
    line = capsys.readouterr().out
    assert "fnn-design: seeds.VALIDATION[1000:1002] success " in line
    spl = float(line.split(" SPL ")[1].split()[0])  # the benchmark's SPL, from the planner's shortest route
    assert 0.0 <= spl <= 1.0
    with pytest.raises(SystemExit) as exit_info:
        script.main(["--fields", "3", "--set", "memory.max_age_step=60", "fnn-design"])
    assert exit_info.value.code == 2
    assert "max_age_step" in capsys.readouterr().err
