import pytest

from rehap_routines import DEFAULT_LIMITS, ENVELOPE, Limits, LimitsError, LinkLimits, parse_limits


def test_envelope_numbers_are_the_documented_ones():
    assert (ENVELOPE.femur.min_deg, ENVELOPE.femur.max_deg) == (-5, 115)
    assert (ENVELOPE.tibia.min_deg, ENVELOPE.tibia.max_deg) == (-10, 135)
    assert ENVELOPE.femur.max_speed_deg_s == ENVELOPE.tibia.max_speed_deg_s == 30
    assert DEFAULT_LIMITS.femur.max_speed_deg_s == 10


def test_limits_outside_the_envelope_are_refused():
    with pytest.raises(ValueError, match="outside the device envelope"):
        Limits(femur=LinkLimits(min_deg=0, max_deg=200, max_speed_deg_s=5), tibia=DEFAULT_LIMITS.tibia)
    with pytest.raises(ValueError, match="above the device cap"):
        Limits(femur=LinkLimits(min_deg=0, max_deg=90, max_speed_deg_s=50), tibia=DEFAULT_LIMITS.tibia)


LINK = '{"min_deg": 0, "max_deg": 90, "max_speed_deg_s": 8}'


def test_envelope_errors_name_the_link():
    with pytest.raises(LimitsError, match=r"^p.json: tibia: the range 0..200 deg is outside the device envelope"):
        parse_limits(f'{{"femur": {LINK}, "tibia": {{"min_deg": 0, "max_deg": 200, "max_speed_deg_s": 8}}}}', "p.json")


def test_speed_limits_have_a_floor():
    with pytest.raises(LimitsError, match="max_speed_deg_s: Input should be greater than or equal to 0.1"):
        parse_limits(f'{{"femur": {LINK}, "tibia": {{"min_deg": 0, "max_deg": 90, "max_speed_deg_s": 1e-310}}}}', "p.json")


def test_types_are_strict_and_keys_unique():
    with pytest.raises(LimitsError, match="femur.max_deg: Input should be a valid number"):
        parse_limits('{"femur": {"min_deg": 0, "max_deg": "70", "max_speed_deg_s": 8}, "tibia": ' + LINK + "}", "p.json")
    with pytest.raises(LimitsError, match="max_speed_deg_s: Input should be a valid number"):
        parse_limits('{"femur": {"min_deg": 0, "max_deg": 70, "max_speed_deg_s": true}, "tibia": ' + LINK + "}", "p.json")
    with pytest.raises(LimitsError, match="the key 'femur' appears twice"):
        parse_limits(f'{{"femur": {LINK}, "femur": {LINK}, "tibia": {LINK}}}', "p.json")


def test_absurd_limits_files_get_a_limits_error():
    with pytest.raises(LimitsError, match="nested too deeply"):
        parse_limits("[" * 60_000, "p.json")
    with pytest.raises(LimitsError, match="more than the 65536"):
        parse_limits(" " * 70_000, "p.json")


def test_parse_limits_errors_name_the_source_and_field():
    with pytest.raises(LimitsError, match=r"^p.json:1:2: not valid JSON"):
        parse_limits("{x", "p.json")
    with pytest.raises(LimitsError) as caught:
        parse_limits('{"femur": {"min_deg": 50, "max_deg": 10, "max_speed_deg_s": 0}, "tibia": {}, "x": 1}', "p.json")
    text = str(caught.value)
    assert "p.json: femur.max_speed_deg_s: Input should be greater than or equal to 0.1" in text
    assert "p.json: tibia.min_deg: Field required" in text
    assert "p.json: x: Extra inputs are not permitted" in text


def test_min_must_be_below_max():
    with pytest.raises(ValueError, match="must be below max_deg"):
        LinkLimits(min_deg=10, max_deg=10, max_speed_deg_s=1)
