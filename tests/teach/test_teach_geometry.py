"""Teach mode's arithmetic: clamping, joint rotations, and the ``t`` line."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehap_routines import Limits, Pose, check, format_routine, parse, trajectory
from rehap_webapp.teach.geometry import (
    angle_from_wxyz, clamp_angle, clamp_pose, format_number, knee_and_ankle, quantize_angle, shortest_duration_ms,
    teach_line, wxyz_for,
)

LIMITS = Limits.model_validate({"femur": {"min_deg": 0, "max_deg": 60, "max_speed_deg_s": 10},
                                "tibia": {"min_deg": 0, "max_deg": 90, "max_speed_deg_s": 8}})


@pytest.mark.parametrize("angle, expected", [
    (30, 30), (0, 0), (60, 60), (-1, 0), (61, 60), (-100, 0), (150, 60), (359, 0), (420, 60), (380, 20),
    (-170, 60), (-100, 0), (170, 60), (float("nan"), 0),
])
def test_clamp_angle_stops_at_the_nearer_limit_around_the_circle(angle, expected) -> None:
    assert clamp_angle(angle, 0, 60) == pytest.approx(expected)


@pytest.mark.parametrize("previous, angle, expected", [
    (0, -170, 0), (5, -90, 0), (60, 170, 60), (60, -175, 60), (30, 45, 45), (59, 90, 60), (1, 200, 0),
])
def test_a_drag_past_a_limit_stays_at_that_limit(previous, angle, expected) -> None:
    assert clamp_angle(angle, 0, 60, previous) == pytest.approx(expected)


@given(st.floats(-1000, 1000), st.floats(-10, 100), st.floats(1, 120))
def test_clamp_angle_is_inside_and_idempotent(angle, lo, width) -> None:
    hi = lo + width
    clamped = clamp_angle(angle, lo, hi)
    assert lo <= clamped <= hi
    assert clamp_angle(clamped, lo, hi) == pytest.approx(clamped)


@given(st.floats(-5, 115), st.floats(-5, 115))
def test_quantize_stays_in_range(angle, other) -> None:
    lo, hi = sorted((angle, other))
    if hi - lo < 0.2:
        return
    value = quantize_angle(clamp_angle(angle + 0.05, lo, hi), lo, hi)
    assert lo <= value <= hi
    assert value == round(value, 1)


@pytest.mark.parametrize("link", ["femur", "tibia"])
@given(angle=st.floats(-179, 179))
def test_a_joint_rotation_gives_its_angle_back(link, angle) -> None:
    assert angle_from_wxyz(link, wxyz_for(link, angle)) == pytest.approx(angle, abs=1e-9)


def test_the_rotations_follow_the_leg_model_conventions() -> None:
    # hip flexion raises the knee (+z); knee flexion lowers the shank below the thigh's line
    knee, ankle = knee_and_ankle(Pose(30, 0), 0.4, 0.5)
    assert knee[2] > 0 and ankle[2] == pytest.approx(0.9 * math.sin(math.radians(30)))
    knee, ankle = knee_and_ankle(Pose(30, 30), 0.4, 0.5)
    assert ankle[2] == pytest.approx(knee[2])  # shank elevation = femur - tibia = 0: level
    # the hip frame R_y(-a) sends +x to (cos a, 0, sin a)
    w, x, y, z = wxyz_for("femur", 30)
    assert 2 * (x * z - w * y) == pytest.approx(math.sin(math.radians(30)))


def test_clamp_pose_keeps_both_links_in_the_patients_range() -> None:
    assert clamp_pose(75, -20, LIMITS) == Pose(60, 0)
    assert clamp_pose(33.333, 45.06, LIMITS) == Pose(33.3, 45.1)
    assert clamp_pose(-170, 100, LIMITS, previous=Pose(2, 80)) == Pose(0, 90)


@pytest.mark.parametrize("value, text", [(5.0, "5"), (5.2040, "5.204"), (-0.0, "0"), (12.5, "12.5"), (0.001, "0.001")])
def test_numbers_are_written_canonically(value, text) -> None:
    assert format_number(value) == text


def test_a_line_is_the_shortest_move_the_speed_limit_allows() -> None:
    line = teach_line(Pose(10, 5), Pose(30, 60), LIMITS)
    # tibia: 55 deg at 8 deg/s is the slower link: 2.6018 * 55 / 8 = 17.887... -> 17.888
    assert line.text == "t17.888a30b60"
    assert line.duration_s == math.ceil(trajectory.shortest_duration(55, 8) * 1000) / 1000


def test_no_move_is_no_line() -> None:
    with pytest.raises(ValueError, match="no move"):
        teach_line(Pose(10, 5), Pose(10, 5), LIMITS)


poses = st.builds(lambda a, b: clamp_pose(a, b, LIMITS), st.floats(-20, 80), st.floats(-20, 100))


@settings(max_examples=60, deadline=None)
@given(st.lists(poses, min_size=1, max_size=6))
def test_taught_lines_check_against_the_limits_and_read_back(sequence) -> None:
    start, text, previous = Pose(0, 0), "", Pose(0, 0)
    for pose in sequence:
        try:
            line = teach_line(previous, pose, LIMITS)
        except ValueError:
            continue
        shortest = max(trajectory.shortest_duration(pose.of(l) - previous.of(l), LIMITS.link(l).max_speed_deg_s)
                       for l in ("femur", "tibia"))
        assert shortest <= line.duration_s < shortest + 0.001 + 1e-9
        assert round(line.duration_s * 1000) == shortest_duration_ms(previous, pose, LIMITS)
        assert format_routine(parse(line.text + "\n")).strip() == line.text  # canonical: it reads back as written
        text += line.text + "\n"
        previous = pose
    if text:
        compiled = check(text, "taught", LIMITS, start)  # raises RoutineError if any line is too fast or out of range
        assert compiled.end == previous
        for link in ("femur", "tibia"):
            assert compiled.peak_speed_deg_s()[link] <= LIMITS.link(link).max_speed_deg_s * (1 + 1e-9)
