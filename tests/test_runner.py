"""`python -m physim run`: exit codes, checkpoints, bitwise resume, OBJ export."""

import os
import re
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from physim.runner import parse_params, write_obj
from physim.draw import DrawList, Mesh
from physim.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent


def physim_cli(*arguments: str) -> subprocess.CompletedProcess:
    environment = {**os.environ, "NUMBA_NUM_THREADS": "2"}
    return subprocess.run([sys.executable, "-m", "physim", *arguments], cwd=ROOT, env=environment,
                          capture_output=True, text=True, timeout=300)


def test_resumed_run_ends_in_the_uninterrupted_state(tmp_path):
    from physim.scenes import NewtonsCradle

    whole, first, resumed = tmp_path / "whole.npz", tmp_path / "first.npz", tmp_path / "resumed.npz"
    common = ["--param", "n_balls=5", "--param", "lifted=2"]
    result = physim_cli("run", "cradle", *common, "--seconds", "2", "--out", str(whole))
    assert result.returncode == 0, result.stderr
    summary = rf"physim run: cradle, 2 s simulated in 120 steps \(\d+\.\d s wall\), saved to {re.escape(str(whole))}\n"
    assert re.fullmatch(summary, result.stdout), result.stdout
    assert physim_cli("run", "cradle", *common, "--seconds", "0.75", "--out", str(first)).returncode == 0
    result = physim_cli("run", "cradle", "--seconds", "2", "--resume", str(first), "--out", str(resumed))
    assert result.returncode == 0, result.stderr
    assert "2 s simulated in 120 steps (75 of them in this run, " in result.stdout, result.stdout
    a, b = NewtonsCradle.load(whole), NewtonsCradle.load(resumed)
    assert a.steps == b.steps == 120
    assert a.state_digest() == b.state_digest()
    # and the state really moved: the lifted pair has swung through the impact
    assert NewtonsCradle.load(first).state_digest() != a.state_digest()


def test_resuming_a_checkpoint_past_the_end_has_nothing_to_do(tmp_path):
    first, other = tmp_path / "first.npz", tmp_path / "other.npz"
    assert physim_cli("run", "cradle", "--seconds", "0.1", "--out", str(first)).returncode == 0
    before = first.read_bytes()
    result = physim_cli("run", "cradle", "--seconds", "0.05", "--resume", str(first), "--out", str(other))
    assert result.returncode == 0, result.stderr
    assert "nothing to do" in result.stdout and "t = 0.1 s after 6 steps" in result.stdout, result.stdout
    assert result.stderr == ""
    assert not other.exists() and first.read_bytes() == before  # nothing written


def test_bad_arguments_exit_2_with_one_line_reason(tmp_path):
    out = str(tmp_path / "x.npz")
    for arguments in (["run", "cradle", "--param", "n_balls=0", "--seconds", "1", "--out", out],
                      ["run", "cradle", "--param", "no_such_parameter=1", "--seconds", "1", "--out", out],
                      ["run", "cradle", "--seconds", "-1", "--out", out],
                      ["run", "cradle", "--seconds", "1", "--out", out, "--resume", str(tmp_path / "missing.npz")],
                      ["run", "teapot", "--seconds", "1", "--out", out]):
        result = physim_cli(*arguments)
        assert result.returncode == 2, (arguments, result.stderr)
        assert len(result.stderr.splitlines()) == 1 and "Traceback" not in result.stderr, result.stderr
    assert not (tmp_path / "x.npz").exists()


def test_divergence_exits_3_and_keeps_the_last_good_state(tmp_path):
    from physim.scenes import NewtonsCradle

    out = tmp_path / "diverged.npz"
    # Stiff Hertz contacts with one substep per 1/60 s step cannot be integrated stably.
    result = physim_cli("run", "cradle", "--param", "contact=hertz", "--param", "substeps=1",
                        "--seconds", "5", "--out", str(out))
    assert result.returncode == 3, result.stderr
    assert "diverged" in result.stderr and f"saved to {out}" in result.stderr
    assert len(result.stderr.splitlines()) == 1
    last_good = NewtonsCradle.load(out)
    assert np.all(np.isfinite(last_good.state.angles))
    # the cradle's energy never rises (e <= 1): the last good state has at most the start's
    start = NewtonsCradle(**last_good.params).energy()["total"]
    assert last_good.energy()["total"] <= 1.01 * start


def test_checkpoints_are_written_during_the_run(tmp_path):
    out = tmp_path / "c.npz"
    result = physim_cli("run", "cradle", "--seconds", "1", "--checkpoint-every", "0.5", "--out", str(out), "--progress")
    assert result.returncode == 0, result.stderr
    assert out.exists() and not list(tmp_path.glob("*.tmp"))


def test_parse_params():
    assert parse_params(["n=7", "wind=[1, 0, 2.5]", "model=dem", "prefill=true"]) == {
        "n": 7, "wind": [1, 0, 2.5], "model": "dem", "prefill": True}
    with pytest.raises(ConfigError, match="KEY=VALUE"):
        parse_params(["oops"])


def test_obj_export_round_trips_the_mesh(tmp_path):
    vertices = np.array([[0.0, 0.0, 0.0], [1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [1.0, 1.0, 0.5]])
    triangles = np.array([[0, 1, 2], [1, 3, 2]])
    normals = np.tile([0.0, 0.0, 1.0], (4, 1))
    path = tmp_path / "m.obj"
    write_obj(path, DrawList(meshes=[Mesh(vertices, triangles, normals)]))
    lines = path.read_text().splitlines()
    read_vertices = np.array([[float(t) for t in line.split()[1:]] for line in lines if line.startswith("v ")])
    faces = [line.split()[1:] for line in lines if line.startswith("f ")]
    np.testing.assert_array_equal(read_vertices, vertices)
    assert [[int(corner.split("//")[0]) - 1 for corner in face] for face in faces] == triangles.tolist()


def test_cloth_run_exports_one_obj_per_step(tmp_path):
    frames = tmp_path / "frames"
    result = physim_cli("run", "cloth", "--param", "nx=6", "--param", "ny=4", "--seconds", "0.05",
                        "--out", str(tmp_path / "cloth.npz"), "--export-obj", str(frames))
    assert result.returncode == 0, result.stderr
    files = sorted(frames.glob("frame_*.obj"))
    assert [f.name for f in files] == ["frame_000001.obj", "frame_000002.obj", "frame_000003.obj"]
    first, last = ([line for line in f.read_text().splitlines() if line.startswith("v ")]
                   for f in (files[0], files[-1]))
    assert len(first) == len(last) == 24  # one vertex per cloth particle
    assert first != last  # the cloth moved between the frames
