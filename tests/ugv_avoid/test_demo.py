"""python -m ugv_gym: the demo drives the paper field in a window, or records it to a video."""

import subprocess
import sys

import pytest

from ugv_avoid import demo
from ugv_common import __version__, optional


def test_record_writes_an_mp4_of_every_frame(tmp_path, capsys):
    out = tmp_path / "videos" / "fuzzy.mp4"
    assert demo.main(["--controller", "fuzzy", "--record", str(out)]) == 0
    printed = capsys.readouterr().out
    assert "fuzzy on paper, seed 0:" in printed and f"wrote {out}" in printed
    data = out.read_bytes()
    assert data[4:8] == b"ftyp" and len(data) > 1000  # an MP4 container
    assert [p.name for p in out.parent.iterdir()] == ["fuzzy.mp4"]  # no partial file left beside it


def test_the_window_mode_runs_an_episode_headless(capsys):
    # tests/conftest.py sets SDL_VIDEODRIVER=dummy: the "window" is drawn without a display.
    assert demo.main(["--controller", "fuzzy", "--set", "sensors=ideal"]) == 0
    assert "fuzzy on paper, seed 0:" in capsys.readouterr().out


def test_a_model_drives_on_the_observation_it_was_trained_on(capsys, monkeypatch):
    """The shipped fnn reads the route observation: the demo builds the env with it, whatever the config says."""
    import gymnasium as gym

    made = []
    real_make = gym.make
    monkeypatch.setattr(gym, "make", lambda *a, **k: made.append(k["config"].observation) or real_make(*a, **k))
    assert demo.main(["--controller", "fnn", "--set", "sensors=ideal"]) == 0
    assert made[-1] == "route" and "fnn on paper, seed 0:" in capsys.readouterr().out


@pytest.mark.parametrize("args, message", [
    (["--record", "out.avi"], r"the video must end in \.mp4 or \.gif"),
    (["--controller", "fuzy"], r"unknown controller 'fuzy' \(did you mean 'fuzzy'\?\)"),
    (["--set", "max_turn_deg=60"], r"scales its actions for max_turn_deg=80 deg"),
    (["--set", "senors=ideal"], r"--set senors=ideal: unknown config key 'senors' \(did you mean 'sensors'\?\)"),
    (["--episodes", "0"], r"--episodes: must be >= 1"),
])
def test_bad_arguments_exit_2_with_one_line(args, message, capsys, tmp_path, monkeypatch):
    import re

    monkeypatch.chdir(tmp_path)
    assert demo.main(args) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("python -m ugv_gym: error: ")
    assert re.search(message, lines[0]), lines[0]


def test_record_without_the_video_extra_is_one_line(monkeypatch, capsys, tmp_path):
    monkeypatch.setattr(optional, "is_installed", lambda module: module != "moviepy")
    assert demo.main(["--record", str(tmp_path / "x.mp4")]) == 2
    err = capsys.readouterr().err.strip()
    assert err == ("python -m ugv_gym: error: --record needs the moviepy package: pip install 'ugv-avoid[video]' "
                   "(or pip install moviepy)")


def test_python_m_ugv_gym_is_the_demo():
    result = subprocess.run([sys.executable, "-m", "ugv_gym", "--version"], capture_output=True, text=True, timeout=120)
    assert result.returncode == 0 and result.stdout.strip() == f"python -m ugv_gym {__version__}"
