"""A failed save never damages the checkpoint it would have replaced."""

import numpy as np
import pytest

import physim.checkpoint as checkpoint
from physim.scenes import NewtonsCradle


def test_failed_save_leaves_the_original_file_intact(tmp_path, monkeypatch):
    path = tmp_path / "cradle.npz"
    cradle = NewtonsCradle(lifted=2)
    cradle.save(path)
    original = path.read_bytes()
    for _ in range(30):
        cradle.step(1 / 60)

    def disk_full(stream, **arrays):  # fails halfway through writing the archive
        stream.write(b"PK\x03\x04 partial")
        raise OSError("No space left on device")

    monkeypatch.setattr(checkpoint.np, "savez", disk_full)
    with pytest.raises(OSError, match="No space"):
        cradle.save(path)
    monkeypatch.undo()
    assert path.read_bytes() == original
    assert sorted(p.name for p in tmp_path.iterdir()) == ["cradle.npz"]  # no temporary left behind
    restored = NewtonsCradle.load(path)
    assert restored.steps == 0
    np.testing.assert_array_equal(restored.angles, NewtonsCradle(lifted=2).angles)


def test_checkpoint_files_round_trip_without_any_scene(tmp_path):
    """physim.checkpoint is file I/O only: it writes and reads arbitrary arrays, and importing it
    loads no scene module (the Scene combines it with its state, not the other way round)."""
    import subprocess
    import sys

    arrays = {"positions": np.arange(12.0).reshape(4, 3), "active": np.array([3], dtype=np.int64)}
    checkpoint.write(tmp_path / "c.npz", "anything", {"n": 4}, 1.5, 90, arrays)
    saved = checkpoint.read(tmp_path / "c.npz")
    assert (saved.scene, saved.params, saved.time, saved.steps) == ("anything", {"n": 4}, 1.5, 90)
    assert sorted(saved.arrays) == ["active", "positions"]
    for name, array in arrays.items():
        assert saved.arrays[name].dtype == array.dtype
        np.testing.assert_array_equal(saved.arrays[name], array)
    code = "import sys, physim.checkpoint; print(sorted(m for m in sys.modules if m.startswith('physim.scenes')))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "[]"
