"""Every CLI ends in one line and a documented status: 0 done, 1 the work failed (an OSError, failed episodes),
2 usage, 130 interrupted (also during the seconds of start-up). The benchmark owns its --out folder."""

import csv
import os
import signal
import subprocess
import sys
import time

import numpy as np
import pytest

from ugv_avoid import export_cli, replay, train_fnn, train_ppo
from ugv_avoid.benchmark import cli as benchmark_cli
from ugv_avoid.benchmark import runner
from ugv_avoid.launch import EXIT_FAILED, EXIT_INTERRUPTED, EXIT_USAGE
from ugv_avoid.output_folder import claim_output_folder

LOG_HEADER = ",".join(["time_s", *(f"us_d{g}_cm" for g in range(1, 6)), *(f"ir_d{g}_cm" for g in range(1, 6)), "compass_deg"])
BENCHMARK = ["--controllers", "fuzzy", "--scenarios", "random:1"]


def one_error_line(capsys, prog):
    lines = [line for line in capsys.readouterr().err.splitlines() if line.startswith(f"{prog}: error:")]
    assert len(lines) == 1, lines
    return lines[0]


@pytest.fixture
def blocker(tmp_path):
    """A regular file to put an --out under."""
    path = tmp_path / "a_file"
    path.write_text("not a folder")
    return path


def cli_cases(tmp_path, blocker):
    log = tmp_path / "log.csv"
    log.write_text(LOG_HEADER + "\n0,1,2,3,4,5,6,7,8,9,10,90\n")
    under = str(blocker / "out")
    return {
        "train-fnn": (train_fnn.main, ["--set", "train_fields=1", "--set", "progress=false", "--out", under]),
        "train-ppo": (train_ppo.main, ["--set", "progress_bar=false", "--out", under]),
        "ugv-benchmark": (benchmark_cli.main, [*BENCHMARK, "--out", under]),
        "export-fnn": (export_cli.main, ["table2", "--format", "yaml", "--out", str(blocker / "model.yaml")]),
        "ugv-replay": (replay.main, [str(log), "--controller", "fuzzy", "--goal-heading", "0", "--out", under]),
    }


@pytest.mark.parametrize("prog", ["train-fnn", "train-ppo", "ugv-benchmark", "export-fnn", "ugv-replay"])
def test_an_out_under_a_regular_file_is_one_line_and_status_1(prog, tmp_path, blocker, capsys):
    main, argv = cli_cases(tmp_path, blocker)[prog]
    assert main(argv) == EXIT_FAILED
    line = one_error_line(capsys, prog)
    assert str(blocker) in line and ("Not a directory" in line or "File exists" in line), line


def test_an_onnx_out_that_is_a_folder_is_one_line(tmp_path, capsys):
    (tmp_path / "model.onnx").mkdir()
    assert export_cli.main(["table2", "--format", "onnx", "--out", str(tmp_path / "model.onnx")]) == EXIT_FAILED
    assert "model.onnx: Is a directory" in one_error_line(capsys, "export-fnn")


def test_a_write_refused_by_the_system_is_one_line(tmp_path, monkeypatch, capsys):
    # Tests run as root here, where chmod cannot make a folder read-only: the refusal is simulated where
    # every atomic write ends (os.replace), as a read-only folder or file system refuses it.
    def refuse(source, destination):
        raise PermissionError(13, "Permission denied", str(destination))

    monkeypatch.setattr(os, "replace", refuse)
    assert export_cli.main(["table2", "--format", "yaml", "--out", str(tmp_path / "m.yaml")]) == EXIT_FAILED
    assert one_error_line(capsys, "export-fnn") == f"export-fnn: error: {tmp_path / 'm.yaml'}: Permission denied"


def ctrl_c_as_in_a_terminal() -> None:
    """In the child: Ctrl-C's default disposition. A shell starts background jobs with SIGINT ignored, and
    Python keeps it ignored (as a CLI must: `nohup`, `&`), so a test run from one would never see it."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_during_start_up_prints_no_traceback(tmp_path):
    # The import of torch and the env stack takes seconds; an interrupt in it once printed a traceback.
    code = "from ugv_avoid.launch import ugv_benchmark; ugv_benchmark()"
    process = subprocess.Popen([sys.executable, "-c", code, *BENCHMARK, "--out", str(tmp_path / "out")],
                               stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, preexec_fn=ctrl_c_as_in_a_terminal)
    time.sleep(1.0)
    process.send_signal(signal.SIGINT)
    _, err = process.communicate(timeout=120)
    assert process.returncode == EXIT_INTERRUPTED, err
    assert "Traceback" not in err and err.strip().endswith("ugv-benchmark: interrupted")


# ------------------------------------------------------------------------------------------ benchmark --out
def test_a_non_empty_out_is_refused_unless_forced_and_then_cleared(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "trajectories_paper.png").write_bytes(b"an earlier run's figure")
    assert benchmark_cli.main([*BENCHMARK, "--out", str(out)]) == EXIT_USAGE
    assert "not empty (1 entries, e.g. trajectories_paper.png); choose a new folder, or pass --force" in one_error_line(
        capsys, "ugv-benchmark")
    assert benchmark_cli.main([*BENCHMARK, "--out", str(out), "--force"]) == 0
    assert not (out / "trajectories_paper.png").exists() and (out / "results.csv").exists()


def test_force_never_clears_a_folder_of_other_files(tmp_path, capsys):
    out = tmp_path / "home"
    out.mkdir()
    (out / "thesis.tex").write_text("years of work")
    assert benchmark_cli.main([*BENCHMARK, "--out", str(out), "--force"]) == EXIT_USAGE
    assert "--force clears only this command's own outputs, and thesis.tex is not one" in one_error_line(capsys, "ugv-benchmark")
    assert (out / "thesis.tex").read_text() == "years of work"


def test_a_folder_in_use_by_another_run_is_refused(tmp_path, capsys):
    out = tmp_path / "out"
    with claim_output_folder(out, force=False, owned=lambda name: False):  # another run holds it
        assert benchmark_cli.main([*BENCHMARK, "--out", str(out)]) == EXIT_USAGE
    assert f"another run (pid {os.getpid()}) is writing there" in one_error_line(capsys, "ugv-benchmark")
    assert benchmark_cli.main([*BENCHMARK, "--out", str(out)]) == 0  # free again once it ended


class FailsMidway:
    """Acts like fnn-table2 for three steps, then returns NaN, as a NaN parameter met mid-run would."""

    def __init__(self, inner):
        self.inner, self.calls = inner, 0

    def predict(self, observation, state=None, episode_start=None, deterministic=True):
        self.calls += 1
        action, state = self.inner.predict(observation, state, episode_start, deterministic)
        return (np.full_like(action, np.nan) if self.calls > 3 else action), state


def test_a_failing_episode_is_recorded_and_the_run_goes_on(tmp_path, monkeypatch, capsys):
    # A NaN met mid-benchmark once aborted the run and lost every finished episode.
    real = runner.build_controller
    monkeypatch.setattr(runner, "build_controller",
                        lambda spec, env: FailsMidway(real(spec, env)) if spec == "fnn-table2" else real(spec, env))
    out = tmp_path / "out"
    assert benchmark_cli.main(["--controllers", "fuzzy,fnn-table2", "--scenarios", "random:2", "--workers", "1",  # the patch is this process's
                               "--out", str(out)]) == EXIT_FAILED
    line = one_error_line(capsys, "ugv-benchmark")
    assert "2 of 4 episodes failed" in line and "fnn-table2 on random seed 1000000: ValueError" in line
    with open(out / "results.csv", newline="") as handle:
        rows = list(csv.DictReader(handle))
    assert [(r["controller"], r["outcome"]) for r in rows] == [("fuzzy", rows[0]["outcome"]), ("fnn-table2", "error")] * 2
    assert rows[0]["outcome"] != "error" and rows[0]["error"] == "" and "NaN" in rows[1]["error"].lower().replace("nan", "NaN")
    for name in ("traces.npz", "summary.json", "summary.md", "trajectories_random.png", "min_distance_histogram.png"):
        assert (out / name).exists(), name
    assert "fnn-table2: 100% of the episodes failed" in (out / "summary.md").read_text()


SWALLOWING_CLI = '''
import ctypes, ctypes.util, os, signal

def main():
    # A library that runs Python in a C callback drops an exception raised there (ctypes prints "Exception
    # ignored"; numba's compiler does this through llvmlite): Ctrl-C arrives inside qsort's comparator.
    libc = ctypes.CDLL(ctypes.util.find_library("c"))
    compare = ctypes.CFUNCTYPE(ctypes.c_int, ctypes.POINTER(ctypes.c_int), ctypes.POINTER(ctypes.c_int))
    def cmp(a, b):
        os.kill(os.getpid(), signal.SIGINT)
        return a[0] - b[0]
    values = (ctypes.c_int * 2)(2, 1)
    libc.qsort(values, 2, ctypes.sizeof(ctypes.c_int), compare(cmp))
    return 0
'''


def test_a_ctrl_c_a_library_swallowed_still_ends_the_cli_as_interrupted(tmp_path):
    (tmp_path / "swallowing_cli.py").write_text(SWALLOWING_CLI)
    code = f"import sys; sys.path.insert(0, {str(tmp_path)!r}); from ugv_avoid.launch import launch; launch('swallowing_cli', 'prog')"
    process = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60,
                             preexec_fn=ctrl_c_as_in_a_terminal)
    assert "Exception ignored" in process.stderr  # the library did drop it
    assert process.returncode == EXIT_INTERRUPTED and process.stderr.strip().endswith("prog: interrupted")


def test_the_benchmark_stops_between_jobs_on_a_swallowed_ctrl_c(tmp_path, monkeypatch):
    from ugv_avoid import launch
    from ugv_avoid.benchmark import run_benchmark

    monkeypatch.setattr(launch, "_interrupted", True)  # as _on_interrupt leaves it when a library ate the exception
    with pytest.raises(KeyboardInterrupt):
        run_benchmark("fuzzy", "random:1", out=tmp_path / "out", progress=False)


ENDING_CLI = '''
import atexit, gc

def main():
    atexit.register(lambda: print("atexit ran; frozen", gc.get_freeze_count() > 0))
    print("done", end="")  # left in the buffer: the exit still flushes it
    return 0
'''


def test_a_cli_ends_with_its_objects_frozen_and_still_runs_atexit_and_flushes(tmp_path):
    """`launch` freezes the garbage collector before the exit (the interpreter's final collections over every
    object of a torch process cost about a second); the status, the atexit handlers and the buffers stand."""
    (tmp_path / "ending_cli.py").write_text(ENDING_CLI)
    code = f"import sys; sys.path.insert(0, {str(tmp_path)!r}); from ugv_avoid.launch import launch; launch('ending_cli', 'prog')"
    process = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert process.returncode == 0
    assert process.stdout == "doneatexit ran; frozen True\n"
