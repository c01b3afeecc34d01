import pytest

from rehap_routines import (
    DEFAULT_LIMITS, ENVELOPE, MAX_SEGMENTS, Limits, LinkLimits, Pose, RoutineError, check, compile_routine, parse,
)
from rehap_routines import trajectory

PATIENT = Limits(
    femur=LinkLimits(min_deg=0, max_deg=70, max_speed_deg_s=8),
    tibia=LinkLimits(min_deg=0, max_deg=90, max_speed_deg_s=5),
)


def messages(text, limits=DEFAULT_LIMITS, start=Pose()):
    with pytest.raises(RoutineError) as caught:
        check(text, "r.rehap", limits, start)
    return [str(d) for d in caught.value.diagnostics]


def test_t_move_is_one_segment_of_exactly_its_time():
    compiled = check("t20a30b40")
    (segment,) = compiled.segments
    assert (segment.start_ms, segment.duration_ms) == (0, 20000)
    assert (segment.femur_start_deg, segment.femur_end_deg, segment.tibia_start_deg, segment.tibia_end_deg) == (0, 30, 0, 40)
    assert compiled.duration_s == 20.0


def test_t_with_one_link_keeps_the_other_still():
    segment = check("t20a30b40\nt10b10").segments[1]
    assert (segment.femur_start_deg, segment.femur_end_deg) == (30, 30)
    assert (segment.tibia_start_deg, segment.tibia_end_deg) == (40, 10)


def test_a_and_b_move_at_the_patients_safe_speed():
    compiled = check("a40\nb-5", limits=PATIENT.model_copy(update={"tibia": LinkLimits(min_deg=-5, max_deg=90, max_speed_deg_s=5)}))
    femur, tibia = compiled.segments
    assert femur.duration_ms == pytest.approx(trajectory.shortest_duration(40, 8) * 1000, abs=1)
    assert femur.peak_speed_deg_s("femur") <= 8.0
    assert tibia.duration_ms == pytest.approx(trajectory.shortest_duration(5, 5) * 1000, abs=1)
    assert tibia.start_ms == femur.end_ms


def test_a_move_to_where_the_link_already_is_takes_no_time():
    assert check("a0\nb0").segments == ()


def test_wait_holds_both_links():
    (hold,) = check("d2.5", start=Pose(10, 20)).segments
    assert hold.is_wait and hold.duration_ms == 2500 and (hold.femur_start_deg, hold.tibia_end_deg) == (10, 20)


def test_repeats_expand_and_time_adds_up_exactly():
    compiled = check("repeat 3\n  t10a20\n  d0.5\n  t10a0\nend")
    assert len(compiled.segments) == 9
    assert compiled.duration_ms == 3 * 20500
    assert [s.start_ms for s in compiled.segments][:4] == [0, 10000, 10500, 20500]


def test_too_fast_t_move_prints_the_numbers_and_the_shortest_time():
    (message,) = messages("t5a60")
    assert message == (
        "r.rehap:1:2: too fast: in 5 s the femur moves 60 deg, peaking at 31.22 deg/s (limit 10 deg/s); "
        "the shortest allowed time is 15.611 s"
    )
    check("t15.611a60")  # the time it suggests is allowed
    assert messages("t15.610a60")


def test_too_fast_for_both_links_is_one_message_with_the_time_that_fits_both():
    (message,) = messages("t1a10b90")
    assert "the femur moves 10 deg" in message and "the tibia moves 90 deg" in message
    assert message.endswith("the shortest allowed time is 23.417 s")
    check("t23.417a10b90")


def test_speed_is_checked_per_link_against_the_patient():
    (message,) = messages("t30a30b60", PATIENT)
    assert "the tibia moves 60 deg" in message and "limit 5 deg/s" in message and "femur" not in message


def test_a_start_outside_the_patients_range_must_be_moved_into_it_first():
    (message,) = messages("t10b10", PATIENT, start=Pose(100, 0))
    assert message == "r.rehap:1:1: the femur is at 100 deg here, outside the limits 0..70 deg: move it into range first"
    assert messages("d5", PATIENT, start=Pose(100, 0))
    check("t60a50\nt10b10", limits=PATIENT, start=Pose(100, 0))  # moving it in first is fine


def test_angles_outside_the_patient_range_or_the_envelope():
    found = messages("t30a80\nt60b120\nt60a200", PATIENT)
    assert found == [
        "r.rehap:1:5: femur angle 80 deg is outside the limits 0..70 deg",
        "r.rehap:2:5: tibia angle 120 deg is outside the limits 0..90 deg",
        f"r.rehap:3:5: femur angle 200 deg is outside the device envelope {ENVELOPE.femur.range_text()}",
    ]


def test_errors_inside_repeats_are_reported_once_per_place():
    assert len(messages("repeat 50\n  t1a50\n  t60a0\nend")) == 1


def test_expansion_beyond_the_segment_limit_is_refused_before_expanding():
    text = "repeat 1000\n repeat 1000\n  repeat 1000\n   d1\n  end\n end\nend"
    (message,) = messages(text)
    assert message.startswith("r.rehap:1:1:") and f"more than {MAX_SEGMENTS} moves" in message


def test_a_routine_longer_than_a_day_is_refused():
    (message,) = messages("repeat 1000\n repeat 30\n  d3600\n end\nend")
    assert "longer than 24 h" in message


def test_start_outside_the_envelope_is_refused():
    assert "start position" in messages("a10", start=Pose(500, 0))[0]


def test_preview_follows_the_trajectory_and_clamps_outside_the_routine():
    compiled = compile_routine(parse("t30a90\nd5\nt10b30"), start=Pose(0, 0))
    assert compiled.pose_at(-1) == Pose(0, 0)
    assert compiled.pose_at(15).femur_deg == pytest.approx(90 * 0.623046875)
    assert compiled.pose_at(32) == Pose(90, 0)
    assert compiled.pose_at(40) == Pose(90, pytest.approx(30 * 0.623046875))
    assert compiled.pose_at(1000) == Pose(90, 30)


def test_peak_speeds_per_link():
    peaks = check("t30a30b60").peak_speed_deg_s()
    assert peaks["femur"] == pytest.approx(trajectory.PEAK_SPEED_FACTOR * 1)
    assert peaks["tibia"] == pytest.approx(trajectory.PEAK_SPEED_FACTOR * 2)
