import json
from pathlib import Path

import pytest

from rehap_routines import trajectory

VECTORS = json.loads((Path(__file__).parents[2] / "routines/vectors/trajectory.json").read_text())


@pytest.mark.parametrize("v", VECTORS["vectors"], ids=lambda v: f"{v['start_deg']}->{v['end_deg']}@s={v['s']}")
def test_matches_the_exact_vectors(v):
    args = (v["start_deg"], v["end_deg"], v["duration_s"], v["t_s"])
    assert trajectory.position(*args) == pytest.approx(v["position_deg"], abs=1e-9)
    assert trajectory.velocity(*args) == pytest.approx(v["velocity_deg_s"], abs=1e-9)
    assert trajectory.acceleration(*args) == pytest.approx(v["acceleration_deg_s2"], abs=1e-9)


def test_half_time_is_the_papers_asymmetric_value():
    assert trajectory.shape(0.5) == pytest.approx(0.623046875, abs=1e-15)
    assert VECTORS["shape_at_half"] == 0.623046875


def test_peak_factors_are_the_documented_numbers():
    assert trajectory.PEAK_SPEED_FACTOR == pytest.approx(2.6018, abs=1e-4)
    assert trajectory.PEAK_SPEED_FACTOR == pytest.approx(VECTORS["peak_speed_factor"], rel=1e-12)
    assert trajectory.PEAK_ACCELERATION_FACTOR == pytest.approx(11.058, abs=1e-3)


def test_peak_speed_and_acceleration_are_the_maxima_over_the_move():
    samples = [i / 20000 for i in range(20001)]
    assert max(trajectory.shape_rate(s) for s in samples) == pytest.approx(trajectory.PEAK_SPEED_FACTOR, rel=1e-6)
    assert max(abs(trajectory.shape_rate2(s)) for s in samples) == pytest.approx(
        trajectory.PEAK_ACCELERATION_FACTOR, rel=1e-6
    )


def test_shape_is_monotonic_and_clamped():
    values = [trajectory.shape(i / 1000) for i in range(-10, 1011)]
    # Monotonic up to the double rounding of the expanded polynomial near s = 1.
    assert all(b >= a - 1e-12 for a, b in zip(values, values[1:]))
    assert trajectory.shape(-1) == 0.0 and trajectory.shape(2) == 1.0


def test_derivatives_vanish_at_both_ends():
    # Speed goes to zero as h^4 at the start and h^5 at the end; acceleration as h^3 and h^4.
    for h in (1e-2, 1e-3, 1e-4):
        assert trajectory.shape_rate(h) <= 1260 * h**4
        assert trajectory.shape_rate(1 - h) <= 1260 * h**5 * 1.0001
        assert abs(trajectory.shape_rate2(h)) <= 1260 * 4 * h**3
        assert abs(trajectory.shape_rate2(1 - h)) <= 1260 * 5 * h**4 * 1.0001


def test_position_is_exact_at_the_end_and_beyond():
    assert trajectory.position(10.0, 73.3, 4.0, 4.0) == 73.3
    assert trajectory.position(10.0, 73.3, 4.0, 9.0) == 73.3
    assert trajectory.position(10.0, 73.3, 4.0, -1.0) == 10.0


def test_shortest_duration_gives_exactly_the_speed_limit():
    duration = trajectory.shortest_duration(-45.0, 10.0)
    assert trajectory.peak_speed(-45.0, duration) == pytest.approx(10.0)
