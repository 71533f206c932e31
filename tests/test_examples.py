"""Every script in examples/ runs with small sizes and produces what it promises."""

import os
import subprocess
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent


def run_example(name, *arguments, cwd):
    result = subprocess.run([sys.executable, str(ROOT / "examples" / name), *arguments], cwd=cwd,
                            env={**os.environ, "MPLBACKEND": "Agg"}, capture_output=True, text=True, timeout=600)
    assert result.returncode == 0, result.stderr
    return result.stdout


def test_cradle_energy(tmp_path):
    out = tmp_path / "cradle.csv"
    stdout = run_example("cradle_energy.py", "--seconds", "3", "--lifted", "2", "--out", str(out), cwd=tmp_path)
    rows = np.loadtxt(out, delimiter=",", skiprows=1)
    assert rows.shape == (181, 7)
    peaks = np.abs(rows[:, 1:-1]).max(axis=0)
    np.testing.assert_allclose(peaks[[0, 1, 3, 4]], 30.0, atol=0.3)  # two in, two out
    assert peaks[2] < 0.3
    assert abs(rows[-1, -1] - rows[0, -1]) < 1e-3 * rows[0, -1]
    assert (tmp_path / "cradle.png").stat().st_size > 1000
    assert "relative change" in stdout


def test_cloth_flag_obj(tmp_path):
    out = tmp_path / "flag.obj"
    stdout = run_example("cloth_flag_obj.py", "--seconds", "2", "--nx", "12", "--ny", "8", "--out", str(out),
                         cwd=tmp_path)
    lines = out.read_text().splitlines()
    vertices = np.array([[float(t) for t in line.split()[1:]] for line in lines if line.startswith("v ")])
    faces = [line for line in lines if line.startswith("f ")]
    assert vertices.shape == (96, 3) and len(faces) == 2 * 11 * 7
    assert np.all(vertices[:, 1] >= 0.0)  # above the ground
    strains = [float(line.split("max strain")[1].split()[0]) for line in stdout.splitlines() if "max strain" in line]
    assert len(strains) == 2 and max(strains) < 0.01  # the flag does not stretch


def test_granular_pile(tmp_path):
    out = tmp_path / "pile.csv"
    stdout = run_example("granular_pile.py", "--particles", "300", "--seconds", "4", "--out", str(out), cwd=tmp_path)
    heights = np.loadtxt(out, delimiter=",")
    assert heights.shape == (20, 20)
    radius = 0.05
    assert 0.0 <= heights.min() and heights.max() <= 4.0  # inside the 4 m box
    assert np.count_nonzero(heights) >= 10  # the particles landed and spread over several columns
    assert "300 particles in the box" in stdout
    assert heights.max() >= 2 * radius * 0.98  # at least one particle resting on the floor or a pile
