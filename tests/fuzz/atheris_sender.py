"""Coverage-guided fuzzing of the gateway's reliable sender (atheris).

    .venv/bin/python tests/fuzz/atheris_sender.py -max_total_time=600 [corpus_dir]

The input is a script of events against one HostSender with a session: a
device frame with any seq byte and any type (acks, naks, the identify
answer, garbage), a command submitted, time moving on (poll), a new
session. Whatever the device says: nothing but SenderError (a full queue,
no open session) comes out; at most WINDOW_FRAMES frames are in flight;
what is acknowledged only grows within a session; every byte the sender
writes is a well-formed frame or a sync byte.
"""

from __future__ import annotations

import sys

import atheris

with atheris.instrument_imports(include=["rehap_gateway.protocol"]):
    from rehap_gateway.protocol import (
        WINDOW_FRAMES, FrameDecoder, HostHeartbeat, HostSender, Hold, MessageType, Resume, SenderError,
        SetReportRate,
    )

# the types a device sends most, so the fuzzer need not find them byte by byte
DEVICE_TYPES = [int(t) for t in MessageType if t >= 0x80]


def one_input(data: bytes) -> None:
    provider = atheris.FuzzedDataProvider(data)
    sender = HostSender(max_pending=provider.ConsumeIntInRange(1, 16))
    now = 0
    sender.start_session(now, first_seq=provider.ConsumeIntInRange(0, 255), session_nonce=provider.ConsumeInt(4))
    written = FrameDecoder()
    acked = sender.acknowledged_through
    while provider.remaining_bytes():
        action = provider.ConsumeIntInRange(0, 5)
        if action <= 1:  # a device frame
            kind = provider.PickValueInList(DEVICE_TYPES) if provider.ConsumeBool() else provider.ConsumeIntInRange(0, 255)
            seq = (sender.next_seq - provider.ConsumeIntInRange(0, WINDOW_FRAMES + 1)) & 0xFF \
                if provider.ConsumeBool() else provider.ConsumeIntInRange(0, 255)
            sender.on_device_frame(seq, kind, now)
        elif action == 2:
            message = [HostHeartbeat(host_time_ms=now & 0xFFFFFFFF), Hold(), Resume(),
                       SetReportRate(report_rate_hz=provider.ConsumeIntInRange(0, 65535))][provider.ConsumeIntInRange(0, 3)]
            try:
                sender.submit(message, now)
            except SenderError:
                pass  # no session yet, or the queue is full: refused, nothing queued
        elif action == 3:
            now += provider.ConsumeIntInRange(0, 5000)
            sender.poll(now)
        elif action == 4:
            sender.start_session(now, first_seq=provider.ConsumeIntInRange(0, 255))
            acked = sender.acknowledged_through
        else:
            now += provider.ConsumeIntInRange(0, 50)
        assert sender.in_flight <= WINDOW_FRAMES, sender.in_flight
        assert sender.acknowledged_through >= acked
        acked = sender.acknowledged_through
        written.feed(sender.data_to_send())
        assert written.counters.errors == 0 and written.counters.discarded_bytes == 0, written.counters


def main() -> None:
    atheris.Setup(sys.argv, one_input)
    atheris.Fuzz()


if __name__ == "__main__":
    main()
