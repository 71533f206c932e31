"""The Scene protocol and checkpoints, on a toy scene: particles falling under gravity.

The toy scene keeps an integrator's workspace (history arrays and step counter) in its state,
as the real scenes do, so a save/load in the middle of a multistep (AB2) run must still resume
bit for bit.
"""

from __future__ import annotations

import dataclasses
import json
import math

import numba
import numpy as np
import pytest

from physim import ConfigError, DrawList, SimulationDiverged
from physim.checkpoint import CHECKPOINT_VERSION
from physim.draw import Spheres
from physim.integrators import coefficients, get
from physim.scenes.base import Scene

GRAVITY = np.array([0.0, -9.81, 0.0])


@numba.njit(cache=True)
def _falling_accel(x, v, t, out, gravity, blow_up_time):
    for i in range(x.shape[0]):
        for k in range(3):
            out[i, k] = gravity[k] if t < blow_up_time else np.inf


@dataclasses.dataclass(frozen=True)
class FallingModel:
    gravity: np.ndarray
    blow_up_time: float  # s; accelerations turn infinite from here on (to test the guard)


@dataclasses.dataclass
class FallingState:
    positions: np.ndarray
    velocities: np.ndarray
    work: np.ndarray
    count: np.ndarray


class Falling(Scene):
    """n unit-mass particles dropped from rest along the x axis, 10 m up."""

    scene_name = "falling"

    def __init__(self, n: int = 4, integrator: str = "ab2", blow_up_time: float = math.inf) -> None:
        self.params = {"n": n, "integrator": integrator, "blow_up_time": blow_up_time}
        self.integrator = get(integrator)
        self.model = FallingModel(GRAVITY, float(blow_up_time))
        self._start()

    def _initial_state(self) -> FallingState:
        positions = np.zeros((self.params["n"], 3))
        positions[:, 0] = np.arange(self.params["n"])
        positions[:, 1] = 10.0
        work, count = self.integrator.workspace(positions)
        return FallingState(positions, np.zeros_like(positions), work, count)

    def _advance(self, dt: float) -> None:
        state = self.state
        self.integrator.step(_falling_accel, (self.model.gravity, self.model.blow_up_time), state.positions,
                             state.velocities, self.time, coefficients(dt, state.positions.dtype), state.work,
                             state.count)

    def energy(self) -> dict[str, float]:
        kinetic = 0.5 * float(np.sum(self.state.velocities ** 2))
        potential = 9.81 * float(np.sum(self.state.positions[:, 1]))
        return {"kinetic": kinetic, "potential": potential, "total": kinetic + potential}

    def draw(self) -> DrawList:
        return DrawList(spheres=[Spheres(self.state.positions, 0.1)])


def test_velocity_verlet_falls_exactly_and_conserves_energy():
    """Velocity Verlet is exact for a constant force: y = 10 - g t^2 / 2 to rounding."""
    scene = Falling(integrator="velocity_verlet")
    energy0 = scene.energy()["total"]
    for _ in range(60):
        scene.step(1 / 60)
    assert scene.steps == 60 and scene.time == pytest.approx(1.0, abs=1e-12)
    assert np.allclose(scene.state.positions[:, 1], 10.0 - 9.81 / 2, rtol=0, atol=1e-12)
    assert np.allclose(scene.state.velocities[:, 1], -9.81, rtol=0, atol=1e-12)
    assert scene.energy()["total"] == pytest.approx(energy0, rel=1e-13)
    assert scene.draw().bounds()[0][1] == pytest.approx(10.0 - 9.81 / 2 - 0.1)


def test_save_load_resumes_bit_for_bit_mid_multistep_run(tmp_path):
    continuous = Falling(integrator="ab2")
    interrupted = Falling(integrator="ab2")
    for _ in range(7):
        continuous.step(0.01)
        interrupted.step(0.01)
    interrupted.save(tmp_path / "falling.npz")
    resumed = Falling.load(tmp_path / "falling.npz")
    assert resumed.steps == 7 and resumed.time == interrupted.time and resumed.params == interrupted.params
    for _ in range(9):
        continuous.step(0.01)
        resumed.step(0.01)
    assert resumed.state_digest() == continuous.state_digest()
    assert resumed.state_digest() != Falling(integrator="ab2").state_digest()
    assert not list(tmp_path.glob("*.tmp"))  # the atomic save left no temporary file


def test_reset_and_digest():
    scene = Falling()
    initial = scene.state_digest()
    scene.step(0.1)
    assert scene.state_digest() != initial
    scene.reset()
    assert scene.state_digest() == initial and scene.steps == 0 and scene.time == 0.0
    assert repr(scene) == "Falling(n=4, integrator='ab2', blow_up_time=inf)"


@pytest.mark.parametrize("n", [4, 20000])
@pytest.mark.parametrize("replace", [False, True])
def test_diverging_step_raises_and_keeps_the_last_good_state(n, replace):
    scene = Falling(n=n, integrator="symplectic_euler", blow_up_time=0.25)
    for _ in range(3):  # accel evaluated at t = 0, 0.1, 0.2 < 0.25
        scene.step(0.1)
    if replace:  # a caller's own array instead of the scene's buffer: guarded all the same
        scene.state.velocities = scene.state.velocities.copy()
    good = scene.state_digest()
    with pytest.raises(SimulationDiverged) as info:
        scene.step(0.1)  # accel at t = 0.3 is infinite: the positions' first row turns infinite first
    assert info.value.step == 3 and info.value.quantity == "positions is not finite (flat index 0)"
    assert scene.state_digest() == good and scene.steps == 3
    assert np.all(np.isfinite(scene.state.positions)) and np.all(np.isfinite(scene.state.velocities))


def test_non_finite_value_is_named_by_its_array_and_flat_index():
    scene = Falling(n=20000)
    assert scene._divergence() is None
    scene.state.velocities[123, 2] = np.nan
    assert scene._divergence() == "velocities is not finite (flat index 371)"
    scene.state.count[...] = 0  # an integer array is not checked; the NaN still is
    scene.state.positions[7, 1] = -np.inf
    assert scene._divergence() == "positions is not finite (flat index 22)"


@pytest.mark.parametrize("bad", [np.nan, np.inf, -np.inf])
@pytest.mark.parametrize("where", [0, 6, 13, 99])
def test_first_non_finite_finds_the_first_nan_or_inf(bad, where):
    from physim.scenes.base import _first_non_finite
    values = np.linspace(-1e300, 1e300, 100)
    assert _first_non_finite(values) == -1
    values[where] = bad
    values[where + 1:] = np.nan  # later ones do not hide the first
    assert _first_non_finite(values) == where


@pytest.mark.parametrize("dt", [0.0, -0.1, float("nan"), 1.5, "0.1"])
def test_step_rejects_bad_dt(dt):
    with pytest.raises(ConfigError, match="^dt must be"):
        Falling().step(dt)


def _rewrite(path, **changes):
    """Copy the checkpoint at ``path`` with entries replaced (None deletes one)."""
    with np.load(path, allow_pickle=False) as archive:
        contents = {name: archive[name] for name in archive.files}
    for key, value in changes.items():
        key = key.replace("__", "/")
        if value is None:
            contents.pop(key)
        else:
            contents[key] = np.asarray(value)
    np.savez(path, **contents)


@pytest.mark.parametrize("changes, message", [
    ({"format_version": CHECKPOINT_VERSION + 1}, "format_version is"),
    ({"scene": "cloth"}, "holds a 'cloth' scene"),
    ({"params": "{not json"}, "params are not valid JSON"),
    ({"params": json.dumps({"n": 4, "colour": "red"})}, "params do not fit Falling"),
    ({"steps": None}, "lacks 'steps'"),
    ({"state__count": None}, "lacks state array 'count'"),
    ({"state__positions": np.zeros((5, 3))}, r"state 'positions' has shape \(5, 3\)"),
    ({"state__velocities": np.zeros((4, 3), np.float32)}, "dtype float32"),
])
def test_load_rejects_bad_checkpoints(tmp_path, changes, message):
    path = tmp_path / "falling.npz"
    Falling().save(path)
    _rewrite(path, **changes)
    with pytest.raises(ConfigError, match=message):
        Falling.load(path)


def test_load_rejects_missing_corrupt_and_truncated_files(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        Falling.load(tmp_path / "nothing.npz")
    (tmp_path / "garbage.npz").write_bytes(b"not a zip file at all")
    with pytest.raises(ConfigError, match="corrupt or truncated"):
        Falling.load(tmp_path / "garbage.npz")
    Falling().save(tmp_path / "whole.npz")
    data = (tmp_path / "whole.npz").read_bytes()
    (tmp_path / "cut.npz").write_bytes(data[: len(data) // 2])
    with pytest.raises(ConfigError, match="corrupt or truncated"):
        Falling.load(tmp_path / "cut.npz")


def test_save_rejects_params_that_are_not_json(tmp_path):
    scene = Falling()
    scene.params["n"] = np.int64(4)  # a NumPy scalar is not JSON-serialisable
    with pytest.raises(ConfigError, match="JSON-serialisable"):
        scene.save(tmp_path / "falling.npz")
    assert not list(tmp_path.iterdir())
