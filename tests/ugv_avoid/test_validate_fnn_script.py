"""scripts/validate_fnn.py: `--set` reaches every episode's env; a bad key is a one-line usage error."""

import pytest


def test_env_settings_reach_the_closed_loop_and_bad_keys_are_refused(load_script, monkeypatch, capsys):
    script = load_script("validate_fnn")
    seen = []

    def fake_closed_loop(model, fields, env):
        seen.append((len(fields), env))
        return {"success_rate": 1.0, "collision_rate": 0.0, "timeout_rate": 0.0, "median_heading_changes": 0.0,
                "sensed_above_10cm": 1.0}

    monkeypatch.setattr(script, "closed_loop", fake_closed_loop)
    assert script.main(["--fields", "3", "--set", "memory.max_age_steps=60", "fnn-design"]) == 0
    ((count, env),) = seen
    assert count == 3 and env.scenario == "random" and env.memory.max_age_steps == 60
    assert "fnn-design: seeds.VALIDATION[1000:1003] success 100.0%" in capsys.readouterr().out
    with pytest.raises(SystemExit) as exit_info:
        script.main(["--fields", "3", "--set", "memory.max_age_step=60", "fnn-design"])
    assert exit_info.value.code == 2
    assert "max_age_step" in capsys.readouterr().err
