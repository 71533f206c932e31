"""FixedStepper: accumulator arithmetic with a fake clock."""

import pytest

from physim import ConfigError, FixedStepper


def test_whole_steps_and_alpha():
    stepper = FixedStepper(dt=0.01)
    calls = []
    alpha = stepper.advance(0.035, calls.append)
    assert calls == [0.01, 0.01, 0.01]
    assert alpha == pytest.approx(0.5, abs=1e-9)
    alpha = stepper.advance(0.005, calls.append)  # 0.005 left + 0.005 = one more step
    assert len(calls) == 4 and alpha == pytest.approx(0.0, abs=1e-9)


def test_sixty_hertz_over_one_second_of_uneven_frames():
    stepper = FixedStepper(dt=1 / 60)
    calls = []
    frames = [0.007, 0.021, 0.016, 0.033] * 25 + [0.0]  # 1.925 s of frames
    for frame in frames:
        alpha = stepper.advance(frame, calls.append)
        assert 0.0 <= alpha < 1.0
    assert len(calls) == int(sum(frames) * 60 + 1e-9)


def test_clamp_drops_backlog_instead_of_spiralling():
    stepper = FixedStepper(dt=0.01, max_steps_per_frame=4)
    calls = []
    alpha = stepper.advance(1.0, calls.append)  # a 1 s hitch
    assert len(calls) == 4
    assert 0.0 <= alpha < 1.0
    assert stepper.dropped_seconds == pytest.approx(0.96, abs=1e-9)
    stepper.advance(0.01, calls.append)
    assert len(calls) == 5  # back to one step per 10 ms frame


@pytest.mark.parametrize("kwargs", [{"dt": 0.0}, {"dt": -1.0}, {"dt": float("nan")},
                                    {"max_steps_per_frame": 0}, {"max_steps_per_frame": 2.5}])
def test_bad_configuration(kwargs):
    with pytest.raises(ConfigError):
        FixedStepper(**kwargs)


def test_negative_elapsed_is_rejected():
    with pytest.raises(ConfigError, match="elapsed_seconds"):
        FixedStepper().advance(-0.1, lambda dt: None)
