"""The job runner's own limit check (DESIGN §9: the gateway checks again,
as the device will, in float32) and the configure it builds."""

from __future__ import annotations

from rehap_gateway.jobs import check_segments, make_configure, PatientSettings
from rehap_gateway.protocol import Controller, configure_crc_ok
from rehap_routines import Limits, LinkLimits, Pose, Segment, check

LIMITS = Limits(femur=LinkLimits(min_deg=0, max_deg=60, max_speed_deg_s=10),
                tibia=LinkLimits(min_deg=0, max_deg=90, max_speed_deg_s=10))


def seg(i, duration_ms, f0, f1, t0, t1):
    return Segment(i, 0, duration_ms, f0, f1, t0, t1, i + 1)


def test_a_compiled_routine_passes_the_gateways_check():
    compiled = check("a30\nb40\nd1\nt10a5b5\n", limits=LIMITS, start=Pose(1.0, 2.0))
    assert check_segments(compiled.segments, LIMITS, Pose(1.0, 2.0)) == []


def test_a_segment_that_does_not_continue_the_previous_is_refused():
    problems = check_segments([seg(0, 1000, 0, 1, 0, 1), seg(1, 1000, 1.2, 2, 1, 1)], LIMITS, Pose(0, 0))
    assert len(problems) == 1 and "femur starts at 1.200" in problems[0]


def test_a_start_away_from_the_held_pose_is_refused():
    assert "tibia starts" in check_segments([seg(0, 1000, 0, 1, 0.2, 1)], LIMITS, Pose(0, 0))[0]


def test_angles_outside_the_patients_range_or_the_envelope_are_refused():
    assert "outside the limits" in check_segments([seg(0, 60_000, 0, 61, 0, 0)], LIMITS, Pose(0, 0))[0]
    wide = Limits(femur=LinkLimits(min_deg=-5, max_deg=115, max_speed_deg_s=10), tibia=LIMITS.tibia)
    assert "envelope" in check_segments([seg(0, 60_000, 0, 116, 0, 0)], wide, Pose(0, 0))[0]


def test_peak_speed_is_checked_in_float32_exactly_at_the_limit():
    # 2.6018242 * delta / T = 10 deg/s: delta for T = 1 s just at and just above the limit
    at = 10 / 2.6018242 * (1 - 1e-6)
    assert check_segments([seg(0, 1000, 0, at, 0, 0)], LIMITS, Pose(0, 0)) == []
    above = 10 / 2.6018242 * (1 + 1e-5)
    assert "peaks at" in check_segments([seg(0, 1000, 0, above, 0, 0)], LIMITS, Pose(0, 0))[0]


def test_durations_outside_what_the_device_takes_are_refused():
    assert "duration 0 ms" in check_segments([seg(0, 0, 0, 0, 0, 0)], LIMITS, Pose(0, 0))[0]
    assert "duration 600001 ms" in check_segments([seg(0, 600_001, 0, 0, 0, 0)], LIMITS, Pose(0, 0))[0]


def test_configure_is_sealed_with_its_crc_and_carries_the_patient():
    configure = make_configure(LIMITS, PatientSettings(Controller.PAPER, 1.8, 80.0, 0.25))
    assert configure_crc_ok(configure) and configure.config_crc != 0
    assert configure.controller == Controller.PAPER and configure.femur_max_deg == 60
    assert configure.patient_height_m == 1.8 and configure.resistance_sensitivity == 0.25
