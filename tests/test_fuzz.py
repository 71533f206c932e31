"""Fuzzing the scenes' parameters with hypothesis.

Inside the documented ranges every scene constructs and steps without error and stays finite;
outside them (negative, zero, NaN, infinite, wrong type, out of range) the constructor raises
ConfigError naming the parameter: never a crash, a hang or NaN.
"""

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from physim import ConfigError
from physim.scenes import NewtonsCradle

FUZZ = settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NOT_A_NUMBER = st.sampled_from([math.nan, math.inf, -math.inf, "1.0", None, [1.0, 2.0]])


def steps_cleanly(scene, n_steps=6):
    for _ in range(n_steps):
        scene.step(1.0 / 60.0)
    for name, array in vars(scene.state).items():
        if array.dtype.kind == "f":
            assert np.all(np.isfinite(array)), name
    assert all(math.isfinite(value) for value in scene.energy().values())


@st.composite
def cradle_params(draw):
    n_balls = draw(st.integers(1, 12))
    radius = draw(st.floats(0.02, 0.5))
    return {"n_balls": n_balls, "radius": radius,
            "mass": draw(st.floats(0.05, 50.0) | st.lists(st.floats(0.05, 50.0), min_size=n_balls, max_size=n_balls)),
            "rod_length": draw(st.floats(0.5, 3.0)),  # pivots at 3.5 m: rod + radius <= 3.5
            "pivot_spacing": 2.0 * radius * draw(st.floats(1.0, 1.5)),
            "lifted": draw(st.integers(0, n_balls)), "angle_deg": draw(st.floats(0.0, 90.0)),
            "restitution": draw(st.floats(0.0, 1.0)), "damping": draw(st.floats(0.0, 2.0)),
            "seed": draw(st.integers(0, 2**31))}


@FUZZ
@given(cradle_params())
def test_cradle_in_range_parameters_step(params):
    cradle = NewtonsCradle(**params)
    start = cradle.energy()["total"]
    steps_cleanly(cradle)
    assert cradle.energy()["total"] <= start + 1e-9 * max(1.0, abs(start))  # e <= 1, damping >= 0


CRADLE_BAD = [("n_balls", 0), ("n_balls", 10_001), ("n_balls", 2.5), ("radius", 0.0), ("radius", -0.1),
              ("mass", -3.0), ("mass", [1.0, 2.0]), ("rod_length", 0.0), ("pivot_spacing", 0.1),
              ("lifted", 6), ("lifted", -1), ("angle_deg", 91.0), ("angle_deg", -1.0),
              ("restitution", 1.5), ("restitution", -0.1), ("damping", -1.0), ("integrator", "leapfrog"),
              ("contact", "glue"), ("substeps", 0), ("seed", -1)]


@pytest.mark.parametrize("name, value", CRADLE_BAD)
def test_cradle_out_of_range_parameters_raise(name, value):
    with pytest.raises(ConfigError, match=name):
        NewtonsCradle(**{name: value})


@FUZZ
@given(st.sampled_from(["radius", "mass", "rod_length", "angle_deg", "restitution", "damping", "gravity"]),
       NOT_A_NUMBER)
def test_cradle_non_numbers_raise(name, value):
    with pytest.raises(ConfigError, match=name):
        NewtonsCradle(**{name: value})


@st.composite
def cloth_params(draw):
    spacing = draw(st.floats(0.05, 0.4))
    ny = draw(st.integers(1, 8))
    return {"nx": draw(st.integers(2, 8)), "ny": ny, "spacing": spacing,
            "areal_density": draw(st.floats(0.01, 5.0)),
            "substeps": draw(st.integers(1, 40)),
            "compliance": draw(st.just(0.0) | st.floats(1e-12, 1e-2)
                               | st.lists(st.just(0.0) | st.floats(1e-12, 1e-1), min_size=3, max_size=3)),
            "wind": draw(st.lists(st.floats(-20.0, 20.0), min_size=3, max_size=3)),
            "gust_strength": draw(st.floats(0.0, 2.0)), "gust_frequency": draw(st.floats(0.0, 5.0)),
            "pinned": draw(st.sampled_from(["pole", None])),
            "pole_height": (ny - 1) * spacing + draw(st.floats(0.5, 3.0)),
            "friction": draw(st.floats(0.0, 2.0)), "self_collision": draw(st.booleans()),
            "thickness": spacing * draw(st.floats(0.3, 0.95)),
            "seed": draw(st.integers(0, 2**31))}


@FUZZ
@given(cloth_params())
def test_cloth_in_range_parameters_step(params):
    from physim.scenes import Cloth

    cloth = Cloth(**params)
    steps_cleanly(cloth)
    assert np.all(cloth.positions[:, 1] >= -1e-9)  # never below the ground


CLOTH_BAD = [("nx", 1), ("nx", 1025), ("ny", 0), ("spacing", 0.0), ("spacing", -0.2), ("areal_density", 0.0),
             ("model", "mass-spring"), ("integrator", "leapfrog"), ("substeps", 0), ("compliance", -1e-4),
             ("compliance", 5e-324),
             ("compliance", [0.0, 1e-4]), ("stiffness", -1.0), ("damping", -1.0), ("wind", [1.0, 2.0]),
             ("wind", [math.nan, 0.0, 0.0]), ("gust_strength", 3.0), ("pinned", "left"), ("pole_radius", 0.0),
             ("pole_height", 1.0), ("friction", -0.5), ("thickness", 0.2), ("thickness", -0.1),
             ("self_friction", 1.5), ("colliders", [{"kind": "teapot"}]), ("gravity", [0.0, math.inf, 0.0]),
             ("seed", -1)]


@pytest.mark.parametrize("name, value", CLOTH_BAD)
def test_cloth_out_of_range_parameters_raise(name, value):
    from physim.scenes import Cloth

    with pytest.raises(ConfigError, match=name):
        Cloth(**{name: value})


@st.composite
def granular_params(draw):
    return {"n_particles": draw(st.integers(1, 300)), "radius": draw(st.floats(0.03, 0.1)),
            "density": draw(st.floats(100.0, 10_000.0)), "emitter_rate": draw(st.floats(0.0, 600.0)),
            "emitter_speed": draw(st.floats(0.0, 5.0)), "restitution": draw(st.floats(0.0, 1.0)),
            "friction": draw(st.floats(0.0, 2.0)), "substeps": draw(st.integers(1, 12)),
            "iterations": draw(st.integers(1, 4)), "prefill": draw(st.booleans()),
            "seed": draw(st.integers(0, 2**31))}


@FUZZ
@given(granular_params())
def test_granular_in_range_parameters_step(params):
    from physim.scenes import Granular

    box = Granular(**params)
    steps_cleanly(box)
    active = box.positions[: int(box.state.active[0])]
    assert np.all(active >= box.model.box_min) and np.all(active <= box.model.box_max)  # contained


GRANULAR_BAD = [("n_particles", 0), ("n_particles", 1.5), ("radius", 0.0), ("radius", 0.002), ("radius", 0.6),
                ("density", -1.0), ("emitter_rate", -1.0), ("emitter_speed", 101.0), ("restitution", 1.1),
                ("friction", -0.1), ("model", "sph"), ("integrator", "leapfrog"), ("substeps", 0), ("iterations", 0),
                ("stiffness", 0.0), ("gravity", [0.0, math.nan, 0.0]), ("prefill", "yes"), ("seed", -1)]


@pytest.mark.parametrize("name, value", GRANULAR_BAD)
def test_granular_out_of_range_parameters_raise(name, value):
    from physim.scenes import Granular

    with pytest.raises(ConfigError, match=name):
        Granular(**{name: value})
