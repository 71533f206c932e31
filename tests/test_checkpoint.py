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
