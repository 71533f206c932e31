"""`python -m physim run` on hostile input: one line on stderr, the right exit code, no traceback.

The argument cases run the real command line in subprocesses; they stop before the first step,
so each costs well under a second.  The failures during a run (a checkpoint or OBJ frame that
cannot be written, divergence with a failing save, Ctrl-C) are driven in-process through
:func:`physim.runner.run_steps` with a stub scene, which makes them deterministic.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from physim.draw import DrawList, Mesh
from physim.errors import SimulationDiverged
from physim.runner import EXIT_DIVERGED, EXIT_INTERRUPTED, EXIT_OK, EXIT_WRITE_FAILED, run_steps

from test_runner import ROOT, physim_cli


def assert_one_line(stderr: str, *needles: str) -> str:
    """The single non-empty stderr line, after checking it contains every needle."""
    assert "Traceback" not in stderr, stderr
    lines = [line for line in stderr.splitlines() if line.strip()]
    assert len(lines) == 1, stderr
    for needle in needles:
        assert needle in lines[0], (needle, lines[0])
    return lines[0]


@pytest.fixture(scope="module")
def checkpoints(tmp_path_factory):
    """Files for --resume: a real cradle checkpoint and four kinds of broken ones."""
    from physim.checkpoint import CHECKPOINT_VERSION
    from physim.scenes import NewtonsCradle

    folder = tmp_path_factory.mktemp("checkpoints")
    NewtonsCradle(n_balls=3).save(folder / "cradle.npz")
    (folder / "empty.npz").write_bytes(b"")
    (folder / "random.npz").write_bytes(np.random.default_rng(0).bytes(4096))
    np.save(folder / "plain.npy", np.arange(3.0))
    with np.load(folder / "cradle.npz") as archive:
        contents = {name: archive[name] for name in archive.files}
    assert int(contents["format_version"]) == CHECKPOINT_VERSION  # so only the edit below breaks it
    contents["format_version"] = np.array("abc")
    np.savez(folder / "bad_version.npz", **contents)
    return folder


DEEP = "[" * 100_000
HUGE = "1" + "0" * 400

# (arguments after "run cradle"/"run cloth", what the one line must contain)
ARGUMENT_CASES = {
    "out in a missing folder": (["--out", "{tmp}/missing/x.npz"], ["--out", "does not exist"]),
    "out is a folder": (["--out", "{tmp}"], ["--out", "is a folder"]),
    "out folder not writable": (["--out", "/proc/x.npz"], ["--out", "cannot write"]),
    "seconds too many steps": (["--seconds", "1e307"], ["--seconds", "10**8"]),
    "seconds nan": (["--seconds", "nan"], ["--seconds", "nan"]),
    "seconds inf": (["--seconds", "inf"], ["--seconds", "inf"]),
    "seconds negative": (["--seconds", "-1"], ["--seconds", "-1"]),
    "dt zero": (["--dt", "0"], ["--dt", "> 0"]),
    "dt above one": (["--dt", "2"], ["--dt", "<= 1"]),
    "400-digit integer": (["--param", f"radius={HUGE}"], ["radius"]),
    "ragged list": (["--param", "mass=[1,[2],3]"], ["mass"]),
    "100,000 nested brackets": (["--param", f"mass={DEEP}"], ["mass", "nested too deeply"]),
    "unknown parameter": (["--param", "no_such=1"], ["'no_such'", "valid: angle_deg, contact, damping, gravity, "
                                                                 "integrator, lifted, mass, n_balls"]),
    "empty checkpoint": (["--resume", "{checkpoints}/empty.npz"], ["--resume", "empty.npz"]),
    "random bytes": (["--resume", "{checkpoints}/random.npz"], ["--resume", "random.npz"]),
    "plain .npy": (["--resume", "{checkpoints}/plain.npy"], ["--resume", "plain.npy"]),
    "format_version 'abc'": (["--resume", "{checkpoints}/bad_version.npz"], ["--resume", "bad_version.npz"]),
    "another scene's checkpoint": (["cloth", "--resume", "{checkpoints}/cradle.npz"], ["--resume", "cradle"]),
}


@pytest.mark.parametrize("case", list(ARGUMENT_CASES))
def test_bad_input_exits_2_with_one_line_before_running(case, tmp_path, checkpoints):
    if case == "out folder not writable" and not Path("/proc").is_dir():
        pytest.skip("needs Linux's /proc, a folder where even root cannot create files")
    arguments, needles = ARGUMENT_CASES[case]
    arguments = [argument.format(tmp=tmp_path, checkpoints=checkpoints) for argument in arguments]
    scene = ["cloth"] if arguments[0] == "cloth" else ["cradle"]
    arguments = [argument for argument in arguments if argument != "cloth"]
    defaults = {"--seconds": "0.05", "--out": str(tmp_path / "x.npz")}
    for option, value in defaults.items():
        if option not in arguments:
            arguments += [option, value]
    result = physim_cli("run", *scene, *arguments)
    assert result.returncode == 2, (case, result.stderr)
    assert_one_line(result.stderr, *needles)
    assert result.stdout == ""
    assert not (tmp_path / "x.npz").exists()  # checked before the run: nothing was written


def test_argparse_errors_are_one_line_too():
    result = physim_cli("run", "cradle", "--seconds", "soon", "--out", "x.npz")
    assert result.returncode == 2
    assert_one_line(result.stderr, "--seconds", "'soon'")


def test_ctrl_c_saves_the_last_whole_step_and_exits_130(tmp_path):
    from physim.scenes import NewtonsCradle

    out = tmp_path / "interrupted.npz"
    environment = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    process = subprocess.Popen([sys.executable, "-m", "physim", "run", "cradle", "--seconds", "100000",
                                "--checkpoint-every", "1", "--out", str(out)],
                               cwd=ROOT, env=environment, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 240
        while not out.exists():  # the first periodic checkpoint: the step loop is running
            assert process.poll() is None and time.monotonic() < deadline, process.communicate()
            time.sleep(0.05)
        process.send_signal(signal.SIGINT)
        stdout, stderr = process.communicate(timeout=120)
    finally:
        process.kill()
    assert process.returncode == EXIT_INTERRUPTED, stderr
    assert_one_line(stderr, "interrupted", str(out))
    saved = NewtonsCradle.load(out)
    assert saved.steps > 60  # later than the first checkpoint: the interrupt itself saved
    # the saved state is a whole step: the same bits as stepping a fresh cradle that far
    fresh = NewtonsCradle()
    for _ in range(saved.steps):
        fresh.step(1.0 / 60.0)
    assert fresh.state_digest() == saved.state_digest()


class StubScene:
    """Just enough of a Scene for run_steps: counts steps, records saves, can fail on cue."""

    def __init__(self, diverge_at=None, save_error=None, on_step=None):
        self.steps, self.time = 0, 0.0
        self.diverge_at, self.save_error, self.on_step = diverge_at, save_error, on_step
        self.saved = []

    def step(self, dt):
        if self.steps == self.diverge_at:
            raise SimulationDiverged(self.steps, "positions", "stub")
        if self.on_step is not None:
            self.on_step(self)
        self.steps += 1
        self.time += dt

    def save(self, path):
        if self.save_error is not None:
            raise self.save_error
        self.saved.append((Path(path), self.steps))

    def draw(self):
        triangle = Mesh(np.eye(3), np.array([[0, 1, 2]]), None)
        return DrawList(meshes=[triangle])


DISK_FULL = OSError(28, "No space left on device")


def test_divergence_saves_the_last_good_state_and_exits_3(tmp_path, capsys):
    scene = StubScene(diverge_at=4)
    assert run_steps(scene, 10, 0.01, tmp_path / "x.npz") == EXIT_DIVERGED
    assert scene.saved == [(tmp_path / "x.npz", 4)]
    assert_one_line(capsys.readouterr().err, "diverged at step 4", "saved to")


def test_divergence_with_a_failing_save_says_why_and_still_exits_3(tmp_path, capsys):
    scene = StubScene(diverge_at=4, save_error=DISK_FULL)
    assert run_steps(scene, 10, 0.01, tmp_path / "x.npz") == EXIT_DIVERGED
    assert_one_line(capsys.readouterr().err, "diverged at step 4", "could not be saved", "No space left on device")


def test_a_failing_periodic_checkpoint_stops_the_run_with_exit_4(tmp_path, capsys):
    scene = StubScene(save_error=DISK_FULL)
    assert run_steps(scene, 10, 0.01, tmp_path / "x.npz", steps_per_checkpoint=2) == EXIT_WRITE_FAILED
    assert scene.steps == 2  # no steps beyond the state that could not be kept
    assert_one_line(capsys.readouterr().err, "could not write the checkpoint", "step 2", "No space left on device")


def test_a_failing_obj_frame_stops_the_run_and_saves_the_state(tmp_path, capsys):
    scene = StubScene()
    frames = tmp_path / "removed"  # never created: the frame write fails
    code = run_steps(scene, 10, 0.01, tmp_path / "x.npz", export_obj=frames)
    assert code == EXIT_WRITE_FAILED
    assert scene.saved == [(tmp_path / "x.npz", 1)]
    assert_one_line(capsys.readouterr().err, "frame_000001.obj", "state saved to")


def test_ctrl_c_waits_for_the_step_to_finish_then_saves(tmp_path, capsys):
    def interrupt_at_step_3(scene):
        if scene.steps == 3:
            os.kill(os.getpid(), signal.SIGINT)

    scene = StubScene(on_step=interrupt_at_step_3)
    assert run_steps(scene, 10, 0.01, tmp_path / "x.npz") == EXIT_INTERRUPTED
    assert scene.saved == [(tmp_path / "x.npz", 4)]  # the interrupted step completed, no more ran
    assert_one_line(capsys.readouterr().err, "interrupted at", "step 4")
    assert signal.getsignal(signal.SIGINT) is signal.default_int_handler  # Ctrl-C acts as usual again


def test_a_second_ctrl_c_stops_inside_the_step_without_saving(tmp_path, capsys):
    def interrupt_twice(scene):
        if scene.steps == 3:
            os.kill(os.getpid(), signal.SIGINT)
            os.kill(os.getpid(), signal.SIGINT)

    scene = StubScene(on_step=interrupt_twice)
    assert run_steps(scene, 10, 0.01, tmp_path / "x.npz") == EXIT_INTERRUPTED
    assert scene.saved == [] and scene.steps == 3  # a half-done step must not be saved
    assert_one_line(capsys.readouterr().err, "not saved")


def test_a_bug_in_a_step_is_not_reported_as_bad_input(tmp_path):
    def bug(scene):
        raise ValueError("a bug inside the step")

    with pytest.raises(ValueError, match="a bug inside the step"):
        run_steps(StubScene(on_step=bug), 10, 0.01, tmp_path / "x.npz")


def test_a_finished_run_reports_nothing(tmp_path, capsys):
    scene = StubScene()
    assert run_steps(scene, 5, 0.01, tmp_path / "x.npz", steps_per_checkpoint=2) == EXIT_OK
    assert scene.saved == [(tmp_path / "x.npz", 2), (tmp_path / "x.npz", 4), (tmp_path / "x.npz", 5)]
    assert capsys.readouterr().err == ""
