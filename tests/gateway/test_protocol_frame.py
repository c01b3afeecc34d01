"""The frame decoder on random and corrupted streams (PROTOCOL.md §2.3):
it never raises, never hands out a frame whose CRC is wrong, accounts for
every byte, resynchronises after any garbage, and gives the same result
whatever the chunking."""

from __future__ import annotations

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from rehap_gateway.protocol import (
    MAX_PAYLOAD_BYTES,
    SYNC,
    EncodeError,
    Frame,
    FrameDecoder,
    crc16,
    encode_frame,
)
from rehap_gateway.protocol.checksum import crc16_ok

payloads = st.binary(min_size=0, max_size=MAX_PAYLOAD_BYTES)
frames = st.tuples(st.integers(0, 255), payloads)


def feed_in_chunks(decoder, data, cuts):
    events, start = [], 0
    for cut in sorted(set(c % (len(data) + 1) for c in cuts)) + [len(data)]:
        events += decoder.events(data[start:cut])
        start = cut
    return events


@given(frames)
def test_a_frame_round_trips(frame):
    seq, payload = frame
    assert FrameDecoder().feed(encode_frame(seq, payload)) == [Frame(seq, payload)]


@given(st.binary(max_size=600), st.lists(st.integers(0, 10_000), max_size=8))
def test_random_bytes_never_raise_and_every_byte_is_accounted_for(data, cuts):
    decoder = FrameDecoder()
    events = feed_in_chunks(decoder, data, cuts)
    good = [e for e in events if isinstance(e, Frame)]
    c = decoder.counters
    assert sum(len(f.payload) + 5 for f in good) + c.filler_bytes + c.discarded_bytes + decoder.buffered == len(data)
    assert c.frames == len(good)
    assert decoder.buffered < 120


@given(st.lists(frames, min_size=1, max_size=6), st.data())
def test_corrupted_streams_yield_only_frames_that_were_sent(sent, data):
    stream = bytearray(b"".join(bytes([SYNC]) + encode_frame(s, p) for s, p in sent))
    for _ in range(data.draw(st.integers(0, 6))):  # flip, insert or drop bytes
        at = data.draw(st.integers(0, len(stream) - 1))
        action = data.draw(st.sampled_from(["flip", "insert", "drop"]))
        if action == "flip":
            stream[at] ^= data.draw(st.integers(1, 255))
        elif action == "insert":
            stream.insert(at, data.draw(st.integers(0, 255)))
        elif len(stream) > 1:
            del stream[at]
    got = FrameDecoder().feed(bytes(stream))
    # A 16-bit CRC lets about one corrupted candidate in 65 536 through
    # (PROTOCOL.md §9), so the property is the decoder's own: every frame it
    # hands out stands in the stream byte for byte with a CRC that matches
    # (re-encoding computes the right CRC; a frame accepted with a wrong one
    # would not be found).
    for frame in got:
        assert encode_frame(frame.seq, frame.payload) in stream


@given(st.lists(frames, min_size=1, max_size=6))
def test_an_intact_stream_yields_exactly_the_frames_sent(sent):
    stream = b"".join(bytes([SYNC]) + encode_frame(s, p) for s, p in sent)
    assert FrameDecoder().feed(stream) == [Frame(s, p) for s, p in sent]


@given(st.binary(max_size=300), frames)
def test_a_good_frame_after_a_sync_is_found_whatever_came_before(garbage, frame):
    seq, payload = frame
    decoder = FrameDecoder()
    got = decoder.feed(garbage + bytes([SYNC]) + encode_frame(seq, payload))
    # Garbage can end in a truncated candidate that swallows our frame's
    # bytes until 120 have arrived; the rescan then finds it. Flush with
    # filler (what a live link's next heartbeats amount to).
    got += decoder.feed(bytes([SYNC]) * 120)
    assert got[-1] == Frame(seq, payload)


@given(st.binary(max_size=400), st.lists(st.integers(0, 10_000), max_size=10))
def test_chunking_does_not_change_the_result(data, cuts):
    one_by_one, chunked = FrameDecoder(), FrameDecoder()
    events_1 = [e for b in data for e in one_by_one.events(bytes([b]))]
    events_2 = feed_in_chunks(chunked, data, cuts)
    assert events_1 == events_2
    assert one_by_one.counters == chunked.counters and one_by_one.buffered == chunked.buffered


def test_reset_forgets_a_partial_frame_and_keeps_counters():
    decoder = FrameDecoder()
    frame = encode_frame(1, b"\x80")
    decoder.feed(b"\x05" * 3 + frame[:3])
    decoder.reset()
    assert decoder.buffered == 0
    assert decoder.feed(frame) == [Frame(1, b"\x80")]


@pytest.mark.parametrize("seq, payload", [(-1, b""), (256, b""), (0, bytes(MAX_PAYLOAD_BYTES + 1))])
def test_encoding_an_impossible_frame_is_refused(seq, payload):
    with pytest.raises(EncodeError):
        encode_frame(seq, payload)


@settings(max_examples=50)
@given(st.binary(min_size=0, max_size=200))
def test_fast_crc_is_the_bitwise_one(data):
    from rehap_gateway.protocol.checksum import crc16_bitwise

    assert crc16(data) == crc16_bitwise(data)


@given(st.binary(max_size=MAX_PAYLOAD_BYTES + 2), st.integers(0, 0xFFFF), st.integers(0, 8 * (MAX_PAYLOAD_BYTES + 4) - 1))
def test_crc16_ok_holds_exactly_for_data_followed_by_its_crc(data, other, flip):
    crc = crc16(data)
    good = data + crc.to_bytes(2, "little")
    assert crc16_ok(good) and crc16_ok(bytearray(good)) and crc16_ok(memoryview(good))
    assert crc16_ok(data + other.to_bytes(2, "little")) == (other == crc)
    corrupted = bytearray(good)
    corrupted[flip // 8 % len(good)] ^= 1 << flip % 8
    assert not crc16_ok(corrupted)  # CRC-16 detects every single-bit error


@given(st.one_of(frames.map(lambda f: encode_frame(*f)), st.binary(max_size=MAX_PAYLOAD_BYTES + 10)),
       st.binary(max_size=8))
@settings(max_examples=300)
def test_feed_whole_takes_exactly_a_lone_good_frame_and_counts_it_as_feed_does(data, before):
    """The reader's shortcut: it takes ``data`` only when nothing is
    buffered and ``data`` is one whole good frame, counted as :meth:`feed`
    counts it; otherwise it takes and counts nothing."""
    shortcut, general = FrameDecoder(), FrameDecoder()
    shortcut.feed(before)
    general.feed(before)
    counters = shortcut.counters.as_dict()
    buffered = shortcut.buffered
    frames_fed = general.feed(data)
    if shortcut.feed_whole(data):
        assert buffered == 0 and len(frames_fed) == 1 and general.buffered == 0
        assert frames_fed[0].payload == bytes(data[2:-3]) and frames_fed[0].seq == data[1]
        assert shortcut.counters.as_dict() == general.counters.as_dict()
    else:
        assert shortcut.counters.as_dict() == counters and shortcut.buffered == buffered
        assert shortcut.feed(data) == frames_fed and shortcut.counters.as_dict() == general.counters.as_dict()
