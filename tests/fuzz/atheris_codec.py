"""Coverage-guided fuzzing of the gateway's device-protocol codec (atheris).

    .venv/bin/python tests/fuzz/atheris_codec.py -max_total_time=600 [corpus_dir]

Random bytes, cut into chunks of a size the input chooses, go through the
streaming FrameDecoder; every byte must be accounted for (a frame, filler,
discarded, or still buffered, never more than a frame). Half the inputs also
end in a well-formed frame around a payload the input chooses (random bytes
rarely carry a right CRC), which must come out whatever came before it and
a sync byte. Every frame's payload must decode to a message that encodes back
to the same bytes, or raise DecodeError. (The C++ codec has its own sanitizer-built fuzzer,
device/fuzz/fuzz_protocol.cpp, run by ctest.)
"""

from __future__ import annotations

import math
import sys

import atheris

with atheris.instrument_imports(include=["rehap_gateway.protocol"]):
    from rehap_gateway.protocol import MAX_FRAME_BYTES, MAX_PAYLOAD_BYTES, SYNC, DecodeError, Frame, FrameDecoder, decode_payload, encode_frame


def _same(a, b) -> bool:
    """Equal, a NaN equal to a NaN (a signalling NaN comes back quiet)."""
    for name in a.__dataclass_fields__:
        x, y = getattr(a, name), getattr(b, name)
        if not (x == y or (isinstance(x, float) and math.isnan(x) and math.isnan(y))):
            return False
    return True


def one_input(data: bytes) -> None:
    provider = atheris.FuzzedDataProvider(data)
    chunk = provider.ConsumeIntInRange(1, 64)
    sent = None
    if provider.ConsumeBool():
        sent = Frame(provider.ConsumeIntInRange(0, 255), provider.ConsumeBytes(provider.ConsumeIntInRange(0, MAX_PAYLOAD_BYTES)))
    stream = provider.ConsumeBytes(provider.remaining_bytes())
    ours_at = len(stream) + 1  # where the sent frame starts, after its sync byte
    if sent is not None:
        # then filler, as a live link's heartbeats: garbage may end in a truncated candidate that
        # swallows the frame's bytes until a frame's worth has arrived; the rescan then finds it
        stream += bytes([SYNC]) + encode_frame(sent.seq, sent.payload) + bytes([SYNC]) * MAX_FRAME_BYTES
    decoder = FrameDecoder()
    frames: list[Frame] = []
    for start in range(0, len(stream), chunk):
        frames += decoder.feed(stream[start:start + chunk])
    counters = decoder.counters
    framed = sum(len(f.payload) + 5 for f in frames)
    assert framed + counters.filler_bytes + counters.discarded_bytes + decoder.buffered == len(stream)
    assert counters.frames == len(frames) and decoder.buffered < MAX_FRAME_BYTES
    if sent is not None and not (frames and frames[-1] == sent):
        # Only a frame the garbage begins whose CRC is right over the sent frame's bytes may hide
        # them: no framing can tell it from data (a 1 in 65 536 chance for random bytes; the
        # fuzzer, steered by the CRC's comparison, finds one). Anything else is a decoder's fault.
        assert frames, ([], sent)
        hiding = encode_frame(frames[-1].seq, frames[-1].payload)
        at = stream.find(hiding)
        assert 0 <= at < ours_at < at + len(hiding), (frames[-1:], sent)
    for frame in frames:
        try:
            message = decode_payload(frame.payload)
        except DecodeError as error:
            assert error.status in {"empty", "unknown_type", "malformed"}, error.status
            continue
        again = message.encode()
        assert again == frame.payload or (len(again) == len(frame.payload) and _same(decode_payload(again), message))


def main() -> None:
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
