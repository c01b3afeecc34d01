"""The sample routines a therapist starts from: each valid and sensible."""

from pathlib import Path

import pytest

import re

from rehap_routines import ENVELOPE, check, format_routine, parse, parse_limits, trajectory

LIBRARY = Path(__file__).parents[2] / "routines/library"
SAMPLES = sorted(LIBRARY.glob("*.rehap"))
EXAMPLE_LIMITS = parse_limits((LIBRARY / "patient_limits_example.json").read_text())


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_sample_is_valid_and_already_canonical(path):
    text = path.read_text()
    compiled = check(text, path.name, limits=ENVELOPE)  # the device's limits, up to 30 deg/s
    assert compiled.segments and compiled.duration_s > 60
    assert format_routine(parse(text)) == text
    # Gentle enough for a patient: sampled speed never above 10 deg/s.
    for segment in compiled.segments:
        for start, end in ((segment.femur_start_deg, segment.femur_end_deg), (segment.tibia_start_deg, segment.tibia_end_deg)):
            duration_s = segment.duration_ms / 1000
            fastest = max(abs(trajectory.velocity(start, end, duration_s, duration_s * i / 90)) for i in range(91))
            assert fastest <= 10.0, f"{path.name} line {segment.line}"


@pytest.mark.parametrize("name", ["knee_flexion_extension", "warm_up_growing_range", "hip_and_knee_combined", "end_range_holds"])
def test_sample_fits_a_typical_patient(name):
    check((LIBRARY / f"{name}.rehap").read_text(), name, EXAMPLE_LIMITS)


def test_warm_up_range_grows_each_cycle():
    compiled = check((LIBRARY / "warm_up_growing_range.rehap").read_text())
    flexion_peaks = [s.tibia_end_deg for s in compiled.segments if s.tibia_end_deg > s.tibia_start_deg][1:5]
    assert flexion_peaks == sorted(flexion_peaks) and len(set(flexion_peaks)) == 4


def test_the_paper_example_uses_only_the_papers_commands():
    text = (LIBRARY / "paper_table7.rehap").read_text()
    paper_command = re.compile(r"[abd][0-9]+|t[0-9]+a[0-9]+b[0-9]+")
    assert all(paper_command.fullmatch(line) for line in text.splitlines())
