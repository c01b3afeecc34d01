"""The sample routines a therapist starts from: each valid and sensible."""

from pathlib import Path

import pytest

from rehap_routines import check, format_routine, parse, parse_limits

LIBRARY = Path(__file__).parents[2] / "routines/library"
SAMPLES = sorted(LIBRARY.glob("*.rehap"))
EXAMPLE_LIMITS = parse_limits((LIBRARY / "patient_limits_example.json").read_text())


@pytest.mark.parametrize("path", SAMPLES, ids=lambda p: p.name)
def test_sample_is_valid_and_already_canonical(path):
    text = path.read_text()
    compiled = check(text, path.name)
    assert compiled.segments and compiled.duration_s > 60
    assert format_routine(parse(text)) == text
    peak = compiled.peak_speed_deg_s()
    assert max(peak.values()) <= 10.0


@pytest.mark.parametrize("name", ["knee_flexion_extension", "warm_up_growing_range", "hip_and_knee_combined", "end_range_holds"])
def test_sample_fits_a_typical_patient(name):
    check((LIBRARY / f"{name}.rehap").read_text(), name, EXAMPLE_LIMITS)


def test_warm_up_range_grows_each_cycle():
    compiled = check((LIBRARY / "warm_up_growing_range.rehap").read_text())
    flexion_peaks = [s.tibia_end_deg for s in compiled.segments if s.tibia_end_deg > s.tibia_start_deg][1:5]
    assert flexion_peaks == sorted(flexion_peaks) and len(set(flexion_peaks)) == 4


def test_the_paper_example_uses_only_the_papers_commands():
    text = (LIBRARY / "paper_table7.rehap").read_text()
    assert all(line[0] in "abdt" for line in text.splitlines())
