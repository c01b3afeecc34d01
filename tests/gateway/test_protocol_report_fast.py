"""The state report's fast receive path (protocol/report_fast.py and the
frame decoder's one-whole-frame read) gives exactly what the general path
gives: the same message, field for field and bit for bit, or the same
DecodeError; and the same frames, errors and counters whatever the reads."""

from __future__ import annotations

import json
import pathlib
import struct

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehap_gateway.protocol import (
    DecodeError,
    DeviceState,
    Frame,
    FrameDecoder,
    StateReport,
    decode_frame,
    decode_payload,
    encode_frame,
)
from rehap_gateway.protocol.report_fast import decode_state_report

VECTORS = json.loads((pathlib.Path(__file__).parents[2] / "device/vectors/protocol.json").read_text())
_STATE_INDEX = [f.name for f in StateReport.FIELDS].index("state")
# Payload offset of the state byte: the type byte, then the fields before it.
STATE_AT = 1 + struct.calcsize(StateReport.BODY.format[: 1 + _STATE_INDEX])

state_bytes = st.one_of(st.sampled_from([int(s) for s in DeviceState]), st.integers(0, 255))


@st.composite
def state_report_payloads(draw):
    """Any body bits (NaN, infinities, -0.0, any counter), with a state byte
    that is mostly listed and sometimes not."""
    body = bytearray(draw(st.binary(min_size=StateReport.BODY.size, max_size=StateReport.BODY.size)))
    body[STATE_AT - 1] = draw(state_bytes)
    return bytes([StateReport.TYPE]) + bytes(body)


def outcome(decode, payload):
    """What decoding gives, comparable bit for bit: the field values with
    their exact types (floats as their bytes), or the error's status and text."""
    try:
        message = decode(payload)
    except DecodeError as error:
        return ("error", error.status, str(error))
    values = tuple((type(getattr(message, f.name)), struct.pack("<f", getattr(message, f.name))
                    if f.code == "f32" else getattr(message, f.name)) for f in StateReport.FIELDS)
    return (type(message), values, message.encode())


def general(payload):
    return decode_payload(payload)


def fast_through_the_frame_decoder(payload):
    frames = FrameDecoder().feed(encode_frame(0x5A, payload))
    assert frames == [Frame(0x5A, payload)]
    return decode_frame(frames[0])


@settings(max_examples=400)
@given(state_report_payloads())
def test_the_fast_path_decodes_every_state_report_like_the_general_path(payload):
    expected = outcome(general, payload)
    assert outcome(decode_state_report, payload) == expected
    assert outcome(fast_through_the_frame_decoder, payload) == expected


def test_the_fast_path_keeps_the_enumeration_and_every_field():
    payload = bytearray(StateReport(**{f.name: 0 for f in StateReport.FIELDS if f.name != "state"},
                                    state=DeviceState.RUNNING).encode())
    report = decode_state_report(bytes(payload))
    assert report.state is DeviceState.RUNNING and type(report) is StateReport
    assert report == decode_payload(bytes(payload))
    payload[STATE_AT] = 0xEE
    with pytest.raises(DecodeError, match=r"state_report\.state: 238 is not a listed value") as raised:
        decode_state_report(bytes(payload))
    assert raised.value.status == "malformed"


@pytest.mark.parametrize("case", [c for c in VECTORS["messages"] if c["message"] == "state_report"],
                         ids=lambda c: c["case"])
def test_the_fast_path_decodes_the_vector_state_reports(case):
    (frame,) = FrameDecoder().feed(bytes.fromhex(case["frame_hex"]))
    payload = bytes.fromhex(case["payload_hex"])
    assert frame.payload == payload
    assert outcome(lambda p: decode_frame(Frame(frame.seq, p)), payload) == outcome(general, payload)
    for field, expected in case["fields"].items():
        value = getattr(decode_state_report(payload), field)
        assert (struct.pack("<f", value) if isinstance(value, float) else value) == \
               (struct.pack("<f", expected) if isinstance(expected, float) else expected), field


@pytest.mark.parametrize("case", [c for c in VECTORS["payloads"]
                                  if c["payload_hex"][:2] == f"{StateReport.TYPE:02x}"
                                  and len(c["payload_hex"]) == 2 * StateReport.PAYLOAD_BYTES],
                         ids=lambda c: c["case"])
def test_the_fast_path_accepts_or_refuses_the_vector_payloads_as_they_say(case):
    payload = bytes.fromhex(case["payload_hex"])
    got = outcome(lambda p: decode_frame(Frame(0, p)), payload)
    assert got == outcome(general, payload)
    assert (got[0] == "error" and got[1] == case["expect"]) or (got[0] is StateReport and case["expect"] == "ok")


reads = st.lists(st.one_of(
    st.tuples(st.integers(0, 255), state_report_payloads()).map(lambda f: encode_frame(*f)),  # one whole frame a read
    st.binary(max_size=12),  # noise, filler, the start of a frame
    st.tuples(st.integers(0, 255), state_report_payloads(), st.integers(1, 90)).map(
        lambda f: encode_frame(f[0], f[1])[: f[2]]),  # a frame cut short
), max_size=12)


@given(reads)
def test_whole_frame_reads_give_what_the_byte_by_byte_decoder_gives(chunks):
    by_read, by_byte = FrameDecoder(), FrameDecoder()
    read_events = [event for chunk in chunks for event in by_read.events(chunk)]
    byte_events = [event for chunk in chunks for byte in chunk for event in by_byte.events(bytes([byte]))]
    assert read_events == byte_events
    assert by_read.counters == by_byte.counters and by_read.buffered == by_byte.buffered
