"""Message codecs (PROTOCOL.md §3, §4): every message round-trips for any
legal field values; what cannot go on the wire is refused on encode; and
any payload at all either decodes to a message that re-encodes to the same
bytes or raises DecodeError, never anything else."""

from __future__ import annotations

import dataclasses
import math
import struct

import pytest
from hypothesis import given
from hypothesis import strategies as st

from rehap_gateway.protocol import (
    MESSAGE_CLASSES,
    Configure,
    Controller,
    DecodeError,
    DeviceState,
    EncodeError,
    Estop,
    HostMessage,
    IdentifyResponse,
    QueueSegment,
    StateReport,
    configure_crc_ok,
    crc32,
    decode_payload,
    seal_configure,
)

INT_RANGE = {"u8": 0xFF, "u16": 0xFFFF, "u32": 0xFFFFFFFF}
printable_ascii = st.text(st.characters(min_codepoint=0x20, max_codepoint=0x7E), max_size=31)


def field_values(field):
    if field.enum is not None:
        return st.sampled_from(list(field.enum))
    if field.code in INT_RANGE:
        return st.integers(0, INT_RANGE[field.code])
    if field.code == "f32":
        return st.floats(width=32, allow_nan=False, allow_infinity=False)
    return printable_ascii


def messages_of(cls):
    return st.builds(cls, **{f.name: field_values(f) for f in cls.FIELDS})


any_message = st.one_of([messages_of(cls) for cls in MESSAGE_CLASSES.values()])


def same_bits(a, b):
    return all(
        struct.pack("<f", x) == struct.pack("<f", y) if isinstance(x, float) else x == y
        for x, y in zip(dataclasses.astuple(a), dataclasses.astuple(b), strict=True)
    )


@given(any_message)
def test_every_message_round_trips_bit_for_bit(message):
    payload = message.encode()
    assert len(payload) == type(message).PAYLOAD_BYTES and payload[0] == type(message).TYPE
    decoded = decode_payload(payload)
    assert type(decoded) is type(message) and same_bits(decoded, message)


@given(st.binary(max_size=120))
def test_any_payload_decodes_canonically_or_raises_decode_error(payload):
    try:
        message = decode_payload(payload)
    except DecodeError as error:
        assert error.status in {"empty", "unknown_type", "malformed"}
    else:
        assert message.encode() == payload


@given(st.sampled_from(list(MESSAGE_CLASSES.values())), st.data())
def test_a_known_type_with_random_body_never_raises_anything_else(cls, data):
    payload = bytes([cls.TYPE]) + data.draw(st.binary(min_size=cls.PAYLOAD_BYTES - 1, max_size=cls.PAYLOAD_BYTES - 1))
    try:
        message = decode_payload(payload)
    except DecodeError as error:
        assert error.status == "malformed"
        return
    again = message.encode()
    if again != payload:
        # A signalling NaN in a report comes back quiet (a Python float is a
        # double): the same message, the NaN's quiet bit set. Nothing else
        # may differ.
        assert len(again) == len(payload) and _same_values(decode_payload(again), message)


def _same_values(a, b) -> bool:
    for f in dataclasses.fields(a):
        x, y = getattr(a, f.name), getattr(b, f.name)
        if not (x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))):
            return False
    return True


def test_payload_sizes_are_the_specs():
    sizes = {cls.NAME: cls.PAYLOAD_BYTES for cls in MESSAGE_CLASSES.values()}
    assert sizes["state_report"] == 90 and sizes["configure"] == 42 and sizes["identify_response"] == 49
    assert sizes["queue_segment"] == 25 and sizes["command_rejected"] == 15 and sizes["ack"] == 1


def test_classification_follows_the_type_ids():
    stops = {cls.NAME for cls in MESSAGE_CLASSES.values() if cls.STOP}
    realtime = {cls.NAME for cls in MESSAGE_CLASSES.values() if cls.REALTIME}
    assert stops == {"estop", "hold", "discomfort"}
    assert realtime == {"estop", "hold", "resume", "cancel", "clear_fault", "discomfort", "unlock", "set_position"}
    assert all(issubclass(cls, HostMessage) == (cls.TYPE < 0x80) == cls.HOST_TO_DEVICE for cls in MESSAGE_CLASSES.values())


SEGMENT = QueueSegment(segment_id=1, duration_ms=4000, femur_start_deg=0.0, femur_end_deg=45.0,
                       tibia_start_deg=10.0, tibia_end_deg=90.0)


@pytest.mark.parametrize("bad", [math.nan, math.inf, -math.inf, 1e39, "45", None])
def test_a_command_with_a_non_finite_or_non_numeric_angle_is_refused(bad):
    with pytest.raises(EncodeError, match="femur_end_deg"):
        dataclasses.replace(SEGMENT, femur_end_deg=bad).encode()


@pytest.mark.parametrize("segment_id", [-1, 2**32, 1.5])
def test_an_integer_out_of_its_field_is_refused(segment_id):
    with pytest.raises(EncodeError):
        dataclasses.replace(SEGMENT, segment_id=segment_id).encode()


def test_an_angle_is_rounded_to_float32_as_the_device_will_hold_it():
    decoded = decode_payload(dataclasses.replace(SEGMENT, femur_end_deg=0.1).encode())
    assert decoded.femur_end_deg == struct.unpack("<f", struct.pack("<f", 0.1))[0]


def test_a_report_may_carry_nan_and_it_survives_the_round_trip():
    report = StateReport(*(0 for _ in StateReport.FIELDS))
    report = dataclasses.replace(report, state=DeviceState.RUNNING, femur_position_deg=math.nan, tibia_velocity_deg_s=-math.inf)
    decoded = decode_payload(report.encode())
    assert math.isnan(decoded.femur_position_deg) and decoded.tibia_velocity_deg_s == -math.inf


def test_a_nan_at_a_commands_float_offset_is_malformed_on_decode():
    payload = bytearray(SEGMENT.encode())
    payload[13:17] = struct.pack("<f", math.nan)
    with pytest.raises(DecodeError, match="malformed"):
        decode_payload(bytes(payload))


def configure(**changes):
    base = Configure(femur_min_deg=-10.0, femur_max_deg=95.5, femur_max_speed_deg_s=10.0, tibia_min_deg=0.0,
                     tibia_max_deg=110.25, tibia_max_speed_deg_s=7.5, controller=Controller.REHAP,
                     patient_height_m=1.75, patient_weight_kg=75.5, resistance_sensitivity=0.5, config_crc=0)
    return dataclasses.replace(base, **changes)


@pytest.mark.parametrize("controller", [2, -1, 255])
def test_an_unlisted_enum_value_is_refused_on_encode(controller):
    with pytest.raises(EncodeError, match="controller"):
        configure(controller=controller).encode()


def test_sealing_sets_the_crc32_of_the_content():
    sealed = seal_configure(configure())
    assert sealed.config_crc == crc32(sealed.encode()[:38]) and configure_crc_ok(sealed)
    assert not configure_crc_ok(dataclasses.replace(sealed, femur_max_deg=96.0))


RESPONSE = IdentifyResponse(protocol_hash=1, boot_id=2, queue_capacity=16, max_frame_bytes=120,
                            window_frames=8, firmware_version="rehap-fw 0.1.0 due")


@pytest.mark.parametrize("text", ["x" * 32, "caf\u00e9", "tab\there", "\u00e9" * 3, 42])
def test_text_that_is_too_long_or_not_printable_ascii_is_refused(text):
    with pytest.raises(EncodeError, match="firmware_version"):
        dataclasses.replace(RESPONSE, firmware_version=text).encode()


def test_messages_are_immutable():
    with pytest.raises(dataclasses.FrozenInstanceError):
        SEGMENT.segment_id = 2  # type: ignore[misc]
    assert Estop() == Estop() and hash(SEGMENT) == hash(dataclasses.replace(SEGMENT))
