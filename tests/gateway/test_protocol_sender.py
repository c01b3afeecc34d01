"""The host's reliable sender (PROTOCOL.md §5.3, HostSender in
device/core/protocol/host_sender.hpp): the session opening, the window,
cumulative acks, naks, the retransmission timeout and its backoff, the RTT
estimate, seq wrap, heartbeats, and, over a hostile link against the
device's own rules, every command delivered exactly once and in order."""

from __future__ import annotations

import random

import pytest

from rehap_gateway.protocol import (
    HEARTBEAT_PERIOD_MS,
    RETRANSMIT_INITIAL_MS,
    RETRANSMIT_MAX_MS,
    RETRANSMIT_MIN_MS,
    SYNC,
    WINDOW_FRAMES,
    Ack,
    DeviceHeartbeat,
    DeviceState,
    Estop,
    FrameDecoder,
    Hold,
    HostHeartbeat,
    IdentifyRequest,
    IdentifyResponse,
    Nak,
    QueueSegment,
    Resume,
    SenderError,
    HostSender,
    decode_payload,
    encode_message_frame,
)
from test_protocol_device_model import DeviceModel

ACK, NAK, IDENTIFY_RESPONSE, REPORT = Ack.TYPE, Nak.TYPE, IdentifyResponse.TYPE, 0x84


def segment(i):
    return QueueSegment(segment_id=i, duration_ms=100, femur_start_deg=0.0, femur_end_deg=1.0,
                        tibia_start_deg=0.0, tibia_end_deg=1.0)


def written(sender):
    """(seq, message) of every frame the sender wants written, and whether a
    sync byte came first."""
    data = sender.data_to_send()
    frames = FrameDecoder().feed(data)
    return [(f.seq, decode_payload(f.payload)) for f in frames], data[:1] == bytes([SYNC])


def opened(first_seq=10, now_ms=0, **options):
    """A sender whose session is open and whose RTT estimator is untouched:
    the identify was resent before its answer came, so Karn's rule keeps
    it from being sampled."""
    sender = HostSender(**options)
    sender.start_session(now_ms - RETRANSMIT_INITIAL_MS, first_seq=first_seq)
    sender.poll(now_ms)
    sender.data_to_send()
    sender.on_device_frame(first_seq + 1, IDENTIFY_RESPONSE, now_ms)
    assert sender.is_open and sender.srtt_ms is None
    assert sender.rto_ms == RETRANSMIT_INITIAL_MS  # the ack was progress: the backoff is undone
    return sender


# ------------------------------------------------------------- the session


def test_a_session_opens_with_a_sync_byte_and_identify_alone_at_the_chosen_seq():
    sender = HostSender()
    sender.start_session(0, first_seq=200)
    frames, synced = written(sender)
    assert synced and frames == [(200, IdentifyRequest(session_nonce=sender.session_nonce))]
    assert sender.opening and sender.window_full and sender.next_seq == 201


def test_the_starting_seq_is_random_per_session():
    sender = HostSender()
    seqs = set()
    for _ in range(40):
        sender.start_session(0)
        seqs.add(written(sender)[0][0][0])
    assert len(seqs) > 10


def test_each_session_identifies_with_a_fresh_random_nonce_and_a_resend_keeps_it():
    # The device rewinds its sequence only for a new nonce (PROTOCOL.md §5.2):
    # a resend must carry the same one, a new session a new one.
    sender = HostSender()
    nonces = []
    for _ in range(20):
        sender.start_session(0, first_seq=5)
        frames, _ = written(sender)
        assert frames == [(5, IdentifyRequest(session_nonce=sender.session_nonce))]
        sender.poll(RETRANSMIT_INITIAL_MS)  # the identify resent on timeout
        assert written(sender)[0] == frames
        nonces.append(sender.session_nonce)
    assert len(set(nonces)) == len(nonces)
    sender.start_session(0, session_nonce=0x1D2C3B4A)
    assert written(sender)[0][0][1].session_nonce == 0x1D2C3B4A


def test_nothing_else_is_sent_until_the_identify_response_counts_in_our_numbering():
    sender = HostSender()
    sender.start_session(0, first_seq=7)
    sender.data_to_send()
    with pytest.raises(SenderError, match="opening"):
        sender.submit(segment(1), 0)
    sender.on_device_frame(8, ACK, 1)  # could be an old session's ack
    sender.on_device_frame(3, IDENTIFY_RESPONSE, 1)  # an old session's numbering
    assert sender.opening and sender.in_flight == 1
    sender.on_device_frame(8, IDENTIFY_RESPONSE, 2)
    assert sender.is_open and sender.in_flight == 0 and sender.counters.frames_acked == 1


def test_the_identify_round_trip_is_the_first_rtt_sample():
    sender = HostSender()
    sender.start_session(0, first_seq=7)
    sender.on_device_frame(8, IDENTIFY_RESPONSE, 4)
    assert sender.srtt_ms == 4 and sender.rto_ms == RETRANSMIT_MIN_MS  # 4 + 4 * 2 = 12, clamped


def test_a_lost_identify_is_sent_again_on_timeout():
    sender = HostSender()
    sender.start_session(0, first_seq=7)
    sender.data_to_send()
    sender.poll(RETRANSMIT_INITIAL_MS)
    frames, synced = written(sender)
    assert synced and frames == [(7, IdentifyRequest(session_nonce=sender.session_nonce))]


def test_submitting_before_any_session_or_a_non_command_is_refused():
    with pytest.raises(SenderError, match="no session"):
        HostSender().submit(Hold(), 0)
    sender = opened()
    with pytest.raises(SenderError, match="not a host"):
        sender.submit(Ack(), 0)
    with pytest.raises(SenderError, match="start_session"):
        sender.submit(IdentifyRequest(), 0)


def test_a_new_session_drops_and_returns_what_was_not_acknowledged():
    sender = opened(first_seq=0)
    tickets = [sender.submit(segment(i), 0) for i in range(1, 11)]  # 8 in flight, 2 waiting
    sender.on_device_frame(3, ACK, 1)  # the first two arrived
    assert sender.acknowledged_through == tickets[1]
    assert sender.unacknowledged() == [segment(i) for i in range(3, 11)]
    dropped = sender.start_session(2, first_seq=99)
    assert dropped == [(t, segment(i)) for t, i in zip(tickets[2:], range(3, 11))]
    assert sender.opening and sender.pending == 0 and written(sender)[0] == [(99, IdentifyRequest(session_nonce=sender.session_nonce))]


# ------------------------------------------------------------- the window


def test_the_window_fills_at_eight_and_the_rest_waits_in_order():
    sender = opened(first_seq=0)
    for i in range(1, 11):
        sender.submit(segment(i), 0)
    frames, _ = written(sender)
    assert frames == [(i, segment(i)) for i in range(1, 9)]
    assert sender.in_flight == WINDOW_FRAMES and sender.window_full and sender.pending == 2


def test_an_ack_frees_the_window_and_the_waiting_commands_go_out():
    sender = opened(first_seq=0)
    for i in range(1, 11):
        sender.submit(segment(i), 0)
    sender.data_to_send()
    sender.on_device_frame(3, ACK, 5)  # seq byte 3: frames 1 and 2 arrived
    assert written(sender)[0] == [(9, segment(9)), (10, segment(10))]
    assert sender.in_flight == 8 and sender.pending == 0 and sender.counters.frames_acked == 3


def test_any_device_frame_acknowledges_cumulatively():
    sender = opened(first_seq=0)
    for i in range(1, 6):
        sender.submit(segment(i), 0)
    sender.on_device_frame(6, REPORT, 3)
    assert sender.in_flight == 0


@pytest.mark.parametrize("device_seq", [0, 1, 7, 200])  # behind the window, or ahead of what was sent
def test_a_device_seq_outside_the_window_acknowledges_nothing(device_seq):
    sender = opened(first_seq=0)
    for i in range(1, 6):
        sender.submit(segment(i), 0)
    sender.on_device_frame(device_seq, ACK, 3)
    assert sender.in_flight == 5


def test_the_queue_of_waiting_commands_is_bounded():
    sender = opened(max_pending=2)
    for i in range(1, 11):
        sender.submit(segment(i), 0)
    with pytest.raises(SenderError, match="wait"):
        sender.submit(segment(11), 0)


def test_stops_keep_their_place_in_the_order_submitted():
    # A hold moved ahead of a waiting resume would be undone by it.
    sender = opened(first_seq=0)
    for i in range(1, 9):
        sender.submit(segment(i), 0)
    sender.submit(Resume(), 0)
    sender.submit(Hold(), 0)
    sender.submit(Estop(), 0)
    sender.data_to_send()
    sender.on_device_frame(4, ACK, 2)
    assert [m for _, m in written(sender)[0]] == [Resume(), Hold(), Estop()]


def test_seq_wraps_from_255_to_0():
    sender = opened(first_seq=250)
    for i in range(1, 9):
        sender.submit(segment(i), 0)
    assert [s for s, _ in written(sender)[0]] == [251, 252, 253, 254, 255, 0, 1, 2]
    sender.on_device_frame(1, ACK, 1)  # across the wrap: 251..0 arrived
    assert sender.in_flight == 2 and sender.next_seq == 3
    sender.on_device_frame(3, ACK, 2)
    assert sender.in_flight == 0


# ------------------------------------------------------------- nak and timeout


def test_a_nak_for_the_oldest_frame_resends_all_in_flight_in_order_at_once():
    sender = opened(first_seq=0)
    for i in range(1, 5):
        sender.submit(segment(i), 0)
    sender.data_to_send()
    before = sender.counters.retransmissions
    sender.on_device_frame(2, NAK, 3)  # 1 arrived, 2 did not
    frames, synced = written(sender)
    assert synced and frames == [(2, segment(2)), (3, segment(3)), (4, segment(4))]
    assert sender.counters.naks == 1 and sender.counters.retransmissions - before == 3


def test_a_nak_that_is_not_for_the_oldest_frame_resends_nothing():
    sender = opened(first_seq=0)
    for i in range(1, 5):
        sender.submit(segment(i), 0)
    sender.data_to_send()
    sender.on_device_frame(9, NAK, 3)
    assert sender.data_to_send() == b"" and sender.counters.naks == 0


def test_the_timeout_resends_everything_in_flight_and_doubles_up_to_five_seconds():
    sender = opened(first_seq=0)
    sender.submit(segment(1), 0)
    sender.submit(segment(2), 0)
    sender.data_to_send()
    now, rtos, before = 0, [], sender.counters.timeouts
    sender.poll(RETRANSMIT_INITIAL_MS - 1)
    assert sender.data_to_send() == b""
    for _ in range(8):
        rto = sender.rto_ms
        now += rto
        sender.poll(now)
        frames, synced = written(sender)
        assert synced and frames == [(1, segment(1)), (2, segment(2))]
        rtos.append(sender.rto_ms)
    assert rtos == [200, 400, 800, 1600, 3200, 5000, 5000, 5000]
    assert sender.counters.timeouts - before == 8


def test_progress_returns_the_timeout_to_its_measured_value():
    sender = opened(first_seq=0)
    sender.submit(segment(1), 0)
    sender.submit(segment(2), 0)
    sender.poll(100)
    sender.poll(300)
    assert sender.rto_ms == 400
    sender.on_device_frame(2, ACK, 310)
    assert sender.rto_ms == RETRANSMIT_INITIAL_MS  # no sample yet: frame 1 was resent (Karn)
    assert sender.srtt_ms is None


def rfc6298_rto_ms(samples_ms):
    """RFC 6298 in real numbers, clamped as the spec says: the reference the
    integer steps must stay within a millisecond of."""
    srtt = rttvar = None
    for r in samples_ms:
        if srtt is None:
            srtt, rttvar = r, r / 2
        else:
            rttvar = 0.75 * rttvar + 0.25 * abs(srtt - r)
            srtt = 0.875 * srtt + 0.125 * r
    return min(RETRANSMIT_MAX_MS, max(RETRANSMIT_MIN_MS, srtt + 4 * rttvar))


def test_rtt_estimate_follows_rfc_6298_with_the_c_plus_plus_integer_steps():
    sender = opened(first_seq=0)
    samples, rtos = [10, 10, 10, 40, 200, 200], []
    for n, rtt in enumerate(samples, start=1):
        t = n * 1000
        sender.submit(segment(n), t)
        sender.on_device_frame(n + 1, ACK, t + rtt)
        rtos.append(sender.rto_ms)
        assert abs(sender.rto_ms - rfc6298_rto_ms(samples[:n])) <= 1
    # srtt/rttvar in us: 10000/5000 -> 30 ms; 10000/3750 -> 25; 10000/2813 -> 25 (22 clamped);
    # 13750/9610 -> 53; 37032/53770 -> 253; 57403/81070 -> 382 (ceil of srtt + 4 rttvar).
    assert rtos == [30, 25, 25, 53, 253, 382]
    assert sender.srtt_ms == pytest.approx(57.403)


def test_the_measured_timeout_never_leaves_25_ms_to_5_s():
    sender = opened(first_seq=0)
    sender.submit(segment(1), 0)
    sender.on_device_frame(2, ACK, 0)
    assert sender.rto_ms == RETRANSMIT_MIN_MS
    sender.submit(segment(2), 0)
    sender.on_device_frame(3, ACK, 60_000)
    assert sender.rto_ms == RETRANSMIT_MAX_MS


def test_the_rtt_is_sampled_only_from_frames_sent_once():
    sender = opened(first_seq=0)
    sender.submit(segment(1), 0)
    sender.on_device_frame(1, NAK, 5)  # resent
    sender.on_device_frame(2, ACK, 900)
    assert sender.srtt_ms is None and sender.rto_ms == RETRANSMIT_INITIAL_MS


# ------------------------------------------------------------- heartbeat


def test_a_heartbeat_goes_out_after_100_ms_of_silence_with_a_sync_byte():
    sender = opened(first_seq=0, now_ms=0)
    sender.poll(HEARTBEAT_PERIOD_MS - 1)
    assert sender.data_to_send() == b""
    assert sender.next_deadline_ms() == RETRANSMIT_INITIAL_MS  # the identify was the last write at 0
    sender.poll(HEARTBEAT_PERIOD_MS)
    frames, synced = written(sender)
    assert synced and frames == [(11 - 10, HostHeartbeat(host_time_ms=HEARTBEAT_PERIOD_MS))]
    assert sender.unacknowledged() == []  # heartbeats are the sender's own business


def test_a_heartbeat_alone_in_flight_is_resent_at_the_next_heartbeat_time_not_at_its_timeout():
    sender = opened(first_seq=0, now_ms=0)
    sender.submit(segment(1), 0)
    sender.on_device_frame(sender.next_seq, ACK, 5)  # a 5 ms round trip: the RTO drops to its 25 ms floor
    sender.poll(HEARTBEAT_PERIOD_MS)
    written(sender)
    rto, timeouts = sender.rto_ms, sender.counters.timeouts
    assert rto == RETRANSMIT_MIN_MS
    # No wake-up at the heartbeat's RTO: the next one is due at 200 ms anyway.
    assert sender.next_deadline_ms() == 2 * HEARTBEAT_PERIOD_MS
    sender.poll(HEARTBEAT_PERIOD_MS + rto)
    assert sender.data_to_send() == b"" and sender.counters.timeouts == timeouts  # nor if polled then
    # Lost: at 200 ms it goes again (the device still hears the host every 100 ms).
    sender.poll(2 * HEARTBEAT_PERIOD_MS)
    frames, synced = written(sender)
    assert synced and [type(m) for _, m in frames] == [HostHeartbeat] and sender.counters.timeouts == timeouts + 1
    # A command joining it in flight brings back the RTO deadline.
    sender.on_device_frame(sender.next_seq, ACK, 2 * HEARTBEAT_PERIOD_MS + 1)
    sender.poll(3 * HEARTBEAT_PERIOD_MS + 1)
    written(sender)
    sender.submit(segment(1), 3 * HEARTBEAT_PERIOD_MS + 2)
    assert sender.next_deadline_ms() == 3 * HEARTBEAT_PERIOD_MS + 1 + sender.rto_ms


def test_no_heartbeat_while_the_session_opens_or_commands_flow():
    sender = HostSender()
    sender.start_session(0, first_seq=0)
    sender.data_to_send()
    sender.on_device_frame(1, ACK, 1)
    sender.poll(99)
    assert sender.data_to_send() == b""
    sender = opened(first_seq=0)
    for t in range(0, 500, 50):
        sender.submit(segment(t + 1), t)
        sender.on_device_frame(sender.next_seq, ACK, t + 1)
        sender.poll(t + 2)
    assert sender.counters.heartbeats_sent == 0


# ------------------------------------------------------------- a hostile link


def run_over_a_hostile_link(seed, byte_error_rate, commands):
    """Sender and DeviceModel, 1 ms each way, bytes replaced or dropped at
    random in both directions, the device sending a heartbeat every 10 ms."""
    rng = random.Random(seed)

    def hostile(data):
        out = bytearray()
        for b in data:
            roll = rng.random()
            if roll < byte_error_rate / 2:
                out.append(rng.randrange(256))
            elif roll >= byte_error_rate:
                out.append(b)
        return bytes(out)

    sender, device, host_decoder = HostSender(), DeviceModel(), FrameDecoder()
    sender.start_session(0, first_seq=rng.randrange(256), session_nonce=rng.getrandbits(32))
    to_device, to_host, queue = b"", b"", list(commands)
    opened_ms = None
    for now in range(1, 120_000):
        if to_device:
            to_host += device.receive(to_device)
        if now % 10 == 0:
            to_host += _heartbeat(device)
        to_device = b""
        for frame in host_decoder.feed(hostile(to_host)):
            sender.on_frame(frame, now)
        to_host = b""
        if opened_ms is None and sender.is_open:
            opened_ms = now
        while sender.is_open and queue and sender.pending < 4:
            sender.submit(queue.pop(0), now)
        sender.poll(now)
        to_device = hostile(sender.data_to_send())
        if not queue and sender.is_open and sender.in_flight == 0 and sender.pending == 0:
            return sender, device, now, opened_ms
    raise AssertionError("the link never delivered everything")


def _heartbeat(device):
    beat = DeviceHeartbeat(device_time_us=0, boot_id=1, state=DeviceState.RUNNING)
    return encode_message_frame(device.receiver.expected, beat)


@pytest.mark.parametrize("seed", range(12))
@pytest.mark.parametrize("byte_error_rate", [0.0, 0.01, 0.02])
def test_every_command_arrives_exactly_once_and_in_order_over_a_hostile_link(seed, byte_error_rate):
    commands = [segment(i) if i % 7 else Hold() for i in range(1, 61)]
    sender, device, done_ms, opened_ms = run_over_a_hostile_link(seed, byte_error_rate, commands)
    executed = [m for m in device.delivered if not isinstance(m, (IdentifyRequest, HostHeartbeat))]
    assert executed == commands
    assert all(m.STOP for m in device.stops_acted_early)
    assert RETRANSMIT_MIN_MS <= sender.rto_ms <= RETRANSMIT_MAX_MS
    if byte_error_rate <= 0.01:  # the 1 % costs well under a second for 60 commands
        # (counted from the session's opening: a lost identify_response costs
        # a doubling RTO per loss before any command may go)
        assert done_ms - opened_ms < 2_000
