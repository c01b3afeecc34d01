"""The Python codec against device/vectors/protocol.json, the vectors that
device/vectors/make_protocol_vectors.py derived from PROTOCOL.md on its own
and that the C++ codec passes too. One test per vector case, named after it.
Floats are compared bit for bit (one vector carries -0.0 on purpose)."""

from __future__ import annotations

import dataclasses
import json
import pathlib
import struct

import pytest

from rehap_gateway.protocol import (
    MAX_FRAME_BYTES,
    MAX_PAYLOAD_BYTES,
    MESSAGE_CLASSES,
    PROTOCOL_HASH,
    SYNC,
    WINDOW_FRAMES,
    DecodeError,
    Frame,
    FrameDecoder,
    FrameError,
    ProtocolMismatch,
    check_identity,
    configure_crc_ok,
    crc16,
    crc32,
    decode_payload,
    encode_frame,
    encode_message_frame,
    fnv1a32,
    protocol_description,
)
from rehap_gateway.protocol.checksum import crc16_bitwise, crc16_ok

VECTORS = json.loads((pathlib.Path(__file__).parents[2] / "device/vectors/protocol.json").read_text())
BY_NAME = {cls.NAME: cls for cls in MESSAGE_CLASSES.values()}


def bits(value):
    return struct.pack("<f", value) if isinstance(value, float) else value


def message_from_fields(name, fields):
    cls = BY_NAME[name]
    assert {f.name for f in cls.FIELDS} == set(fields), "the vector and the class list different fields"
    return cls(**fields)


def test_frame_constants_are_the_vectors():
    p = VECTORS["protocol"]
    assert (MAX_FRAME_BYTES, MAX_PAYLOAD_BYTES, WINDOW_FRAMES, SYNC) == (
        p["max_frame_bytes"], p["max_payload_bytes"], p["window_frames"], p["sync"])


def test_canonical_description_is_the_vectors():
    assert protocol_description() == VECTORS["protocol"]["description"]


def test_protocol_hash_computed_from_our_tables_is_the_vectors_and_the_specs():
    assert PROTOCOL_HASH == VECTORS["protocol"]["hash"] == 0x2AF30673
    spec = (pathlib.Path(__file__).parents[2] / "device/PROTOCOL.md").read_text()
    assert f"**`0x{PROTOCOL_HASH:08x}`**" in spec


@pytest.mark.parametrize("name", ["crc16", "crc32", "fnv1a32"])
def test_checksum_check_values(name):
    function = {"crc16": crc16, "crc32": crc32, "fnv1a32": fnv1a32}[name]
    for case in VECTORS["checksums"][name]:
        data = bytes.fromhex(case["data_hex"])
        assert function(data) == case.get("crc", case.get("hash"))
        if name == "crc16":
            assert crc16_bitwise(data) == case["crc"]
            assert crc16_ok(data + case["crc"].to_bytes(2, "little"))


@pytest.mark.parametrize("case", VECTORS["messages"], ids=lambda c: c["case"])
def test_message_encodes_to_the_vector_bytes(case):
    message = message_from_fields(case["message"], case["fields"])
    assert type(message).TYPE == case["type_id"]
    assert message.encode().hex() == case["payload_hex"]
    assert encode_message_frame(case["seq"], message).hex() == case["frame_hex"]


@pytest.mark.parametrize("case", VECTORS["messages"], ids=lambda c: c["case"])
def test_message_decodes_from_the_vector_bytes(case):
    message = decode_payload(bytes.fromhex(case["payload_hex"]))
    assert type(message).NAME == case["message"]
    for field, expected in case["fields"].items():
        assert bits(getattr(message, field)) == bits(expected), field
    frames = FrameDecoder().feed(bytes.fromhex(case["frame_hex"]))
    assert frames == [Frame(case["seq"], bytes.fromhex(case["payload_hex"]))]


@pytest.mark.parametrize("case", [c for c in VECTORS["messages"] if c["message"] == "configure"], ids=lambda c: c["case"])
def test_configure_vectors_carry_a_good_content_crc(case):
    assert configure_crc_ok(decode_payload(bytes.fromhex(case["payload_hex"])))


@pytest.mark.parametrize("case", VECTORS["payloads"], ids=lambda c: c["case"])
def test_payload_is_refused_or_accepted_as_the_vector_says(case):
    payload = bytes.fromhex(case["payload_hex"])
    if case["expect"] == "ok":
        message = decode_payload(payload)
        assert type(message).NAME == case["message"]
        # Bits are copied, not interpreted. (state_report_nan_position puts its
        # NaN bytes at payload offset 34, across two fields, so no field is
        # NaN; test_protocol_messages.py covers a real NaN in a report.)
        assert message.encode() == payload
    else:
        with pytest.raises(DecodeError) as raised:
            decode_payload(payload)
        assert raised.value.status == case["expect"]


def decode_byte_by_byte(data):
    decoder = FrameDecoder()
    frames, errors = [], []
    for at, byte in enumerate(data):
        for event in decoder.events(bytes([byte])):
            if isinstance(event, Frame):
                frames.append({"at": at, "seq": event.seq, "payload_hex": event.payload.hex()})
            else:
                errors.append({"at": at, "error": str(event)})
    return frames, errors, dict(decoder.counters.as_dict(), buffered=decoder.buffered)


@pytest.mark.parametrize("case", VECTORS["streams"], ids=lambda c: c["case"])
def test_stream_byte_by_byte_gives_the_vector_frames_errors_and_counters(case):
    frames, errors, counters = decode_byte_by_byte(bytes.fromhex(case["stream_hex"]))
    assert frames == case["frames"]
    assert errors == case["errors"]
    assert counters == case["counters"]


@pytest.mark.parametrize("case", VECTORS["streams"], ids=lambda c: c["case"])
def test_stream_in_one_chunk_gives_the_same_frames_errors_and_counters(case):
    decoder = FrameDecoder()
    events = decoder.events(bytes.fromhex(case["stream_hex"]))
    assert [e.payload.hex() for e in events if isinstance(e, Frame)] == [f["payload_hex"] for f in case["frames"]]
    assert [str(e) for e in events if isinstance(e, FrameError)] == [e["error"] for e in case["errors"]]
    assert dict(decoder.counters.as_dict(), buffered=decoder.buffered) == case["counters"]


def test_every_vector_frame_reencodes_from_its_seq_and_payload():
    for case in VECTORS["messages"]:
        assert encode_frame(case["seq"], bytes.fromhex(case["payload_hex"])).hex() == case["frame_hex"]


def test_the_vectors_identify_response_passes_the_identity_check():
    case = next(c for c in VECTORS["messages"] if c["case"] == "identify_response")
    check_identity(decode_payload(bytes.fromhex(case["payload_hex"])))


@pytest.mark.parametrize("change, says", [({"protocol_hash": 0x688A7A63}, "protocol hash 0x688a7a63"),
                                          ({"window_frames": 4}, "window_frames 4"),
                                          ({"max_frame_bytes": 64}, "max_frame_bytes 64")])
def test_a_device_speaking_another_protocol_is_refused(change, says):
    case = next(c for c in VECTORS["messages"] if c["case"] == "identify_response")
    response = dataclasses.replace(decode_payload(bytes.fromhex(case["payload_hex"])), **change)
    with pytest.raises(ProtocolMismatch, match=says):
        check_identity(response)
