"""The host's half of the reliable channel (device/PROTOCOL.md §5.3).

A pure state machine in the sans-I/O style: time comes in as ``now_ms``
(any monotonic millisecond clock), device frames come in through
:meth:`HostSender.on_device_frame`, and the bytes to write go out through
:meth:`HostSender.data_to_send`. It follows ``HostSender`` in
``device/core/protocol/host_sender.hpp`` rule for rule, and adds the two
host duties the C++ leaves to its caller: a queue for commands that do not
fit the window yet, and the host heartbeat.

- **Session.** :meth:`start_session` picks a random starting seq (so frames
  of an earlier session cannot pass for this one's) and a random 32-bit
  :attr:`session_nonce`, writes one ``0x7E`` and ``identify_request``
  (carrying the nonce) alone; the device answers a resend of it again
  without rewinding its sequence. Until the ``identify_response`` whose
  frame seq byte is that seq + 1 arrives, nothing else is sent and no
  other device frame's seq byte is trusted. (Checking its
  ``protocol_hash`` and ``boot_id`` is the connection manager's.)
- **Window.** At most 8 frames in flight; more commands wait, in order.
- **Acknowledgement** is cumulative: a device frame with seq byte ``s``
  acknowledges every in-flight frame before ``s``; any device frame counts.
- **Retransmission timeout** per RFC 6298 (gains 1/8 and 1/4, ``srtt +
  4 * rttvar``) sampled only from frames sent once (Karn's rule), clamped
  to 25 ms .. 5 s, 100 ms before the first sample, with the C++'s integer
  arithmetic so both ends compute the same RTO. On expiry, resend every
  frame in flight in order (go-back-N: the device dropped everything after
  the gap) and double the RTO; any progress returns it to its measured
  value. A ``nak`` naming the oldest unacknowledged frame resends them all
  at once.
- **Heartbeat.** When nothing was written for 100 ms, a ``host_heartbeat``.
  With only heartbeats in flight, :meth:`next_deadline_ms` is the next
  heartbeat's time, not the RTO: a lost heartbeat is resent then.
- A ``0x7E`` goes before the first frame of a session, before every resend
  and after any pause of 100 ms, so the device's decoder is in step.

**Commands are sent strictly in the order submitted, stops included.** A
stop (estop, hold, discomfort) is never moved ahead of an earlier command
on the host: a hold overtaking a queued segment in IDLE would be rejected
and the segment would then start motion. Stops get through fast because
the device acts on one that arrives ahead of a lost frame (§5.4) and the
retransmission then replays the intended order exactly.
"""

from __future__ import annotations

import secrets
from collections import deque
from dataclasses import dataclass

from .errors import SenderError
from .frame import SYNC, Frame, encode_frame
from .messages import HostHeartbeat, HostMessage, IdentifyRequest

__all__ = [
    "HEARTBEAT_PERIOD_MS",
    "RETRANSMIT_INITIAL_MS",
    "RETRANSMIT_MAX_MS",
    "RETRANSMIT_MIN_MS",
    "WINDOW_FRAMES",
    "HostSender",
    "HostSenderCounters",
]

WINDOW_FRAMES = 8  # host frames in flight, at most; part of the protocol hash
RETRANSMIT_INITIAL_MS = 100  # before any RTT sample
RETRANSMIT_MIN_MS = 25
RETRANSMIT_MAX_MS = 5000
HEARTBEAT_PERIOD_MS = 100

_IDENTIFY_RESPONSE = 0x82
_NAK = 0x81
_SYNC_BYTE = bytes([SYNC])


@dataclass(slots=True)
class HostSenderCounters:
    frames_sent: int = 0  # first transmissions
    retransmissions: int = 0  # frames sent again
    timeouts: int = 0  # RTO expiries
    naks: int = 0  # naks that caused a resend
    frames_acked: int = 0
    heartbeats_sent: int = 0


@dataclass(slots=True)
class _InFlight:
    ticket: int
    message: HostMessage
    frame: bytes
    sent_at_ms: int
    resent: bool = False  # Karn: no RTT sample from a resent frame


def _clamp_rto(ms: int) -> int:
    return max(RETRANSMIT_MIN_MS, min(RETRANSMIT_MAX_MS, ms))


class HostSender:
    """One connection's reliable sender. Call :meth:`start_session` after
    opening the port, :meth:`poll` every few milliseconds (or at
    :meth:`next_deadline_ms`), feed every good device frame to
    :meth:`on_device_frame`, and write :meth:`data_to_send` after each call.
    """

    def __init__(self, *, max_pending: int = 64, send_heartbeats: bool = True) -> None:
        self._max_pending = max_pending
        self._send_heartbeats = send_heartbeats
        self._in_flight: deque[_InFlight] = deque()
        self._pending: deque[tuple[int, HostMessage, bytes]] = deque()  # ticket, message, payload
        self._out = bytearray()
        self._started = False
        self._opening = False
        self._session_nonce = 0
        self._base_seq = 0  # seq of the oldest frame in flight (or the next one)
        self._next_ticket = 1
        self._acked_through = 0
        self._timer_start_ms = 0  # when the oldest in-flight frame was (re)sent
        self._last_write_ms: int | None = None
        self._rto_ms = RETRANSMIT_INITIAL_MS
        self._base_rto_ms = RETRANSMIT_INITIAL_MS  # from the RTT, before doubling
        # RFC 6298 state in microseconds, integer, as the C++ keeps it.
        self._srtt_us: int | None = None
        self._rttvar_us = 0
        self.counters = HostSenderCounters()

    # ---------------------------------------------------------------- state

    @property
    def opening(self) -> bool:
        """True from :meth:`start_session` until the identify_response."""
        return self._opening

    @property
    def session_nonce(self) -> int:
        """The nonce of this session's identify_request (random per
        session); the identify_response must echo it."""
        return self._session_nonce

    @property
    def is_open(self) -> bool:
        """A session is open: commands may be submitted."""
        return self._started and not self._opening

    @property
    def idle(self) -> bool:
        """An open session with nothing in flight or waiting: a device frame
        now acknowledges nothing and :meth:`on_device_frame` changes nothing."""
        return self._started and not self._opening and not self._in_flight and not self._pending

    @property
    def in_flight(self) -> int:
        return len(self._in_flight)

    @property
    def pending(self) -> int:
        """Commands submitted but waiting for room in the window."""
        return len(self._pending)

    @property
    def window_full(self) -> bool:
        return len(self._in_flight) >= (1 if self._opening else WINDOW_FRAMES)

    @property
    def next_seq(self) -> int:
        """The seq the next new frame gets."""
        return (self._base_seq + len(self._in_flight)) & 0xFF

    @property
    def rto_ms(self) -> int:
        return self._rto_ms

    @property
    def srtt_ms(self) -> float | None:
        """The smoothed round trip, or None before the first sample."""
        return None if self._srtt_us is None else self._srtt_us / 1000

    @property
    def acknowledged_through(self) -> int:
        """The ticket of the newest frame the device has acknowledged.
        Never goes back in this sender's life: tickets grow across its
        sessions (:meth:`start_session`, an identify retry on one link), and
        one dropped by :meth:`start_session` is never acknowledged later. A
        new link has a new sender, counting from 0 again."""
        return self._acked_through

    def unacknowledged(self) -> list[HostMessage]:
        """Commands in flight or waiting, oldest first (identify and
        heartbeats left out)."""
        return [m for _, m in self._own(self._in_flight, self._pending)]

    # ------------------------------------------------------------ sending

    def start_session(
        self, now_ms: int, first_seq: int | None = None, session_nonce: int | None = None
    ) -> list[tuple[int, HostMessage]]:
        """Opens a session at ``first_seq`` (random when None) with
        ``session_nonce`` (random when None; tests fix it), forgetting
        everything in flight or waiting, and queues the sync byte and the
        identify_request. Returns what was dropped as ``(ticket, message)``:
        none of it will be sent, and the caller must never resend motion
        by itself on a new session."""
        dropped = list(self._own(self._in_flight, self._pending))
        self._in_flight.clear()
        self._pending.clear()
        self._out.clear()
        self._base_seq = secrets.randbelow(256) if first_seq is None else first_seq & 0xFF
        self._started = True
        self._opening = True
        self._rto_ms = self._base_rto_ms
        self._timer_start_ms = now_ms
        self._last_write_ms = None  # so the first write is preceded by a sync byte
        self._session_nonce = secrets.randbits(32) if session_nonce is None else session_nonce & 0xFFFFFFFF
        request = IdentifyRequest(session_nonce=self._session_nonce)
        self._send_new(self._take_ticket(), request, request.encode(), now_ms)
        return dropped

    def submit(self, message: HostMessage, now_ms: int) -> int:
        """Queues ``message`` for sending, sends it now if the window has
        room, and returns its ticket (compare with
        :attr:`acknowledged_through`). Raises :class:`EncodeError` if it
        cannot be encoded and :class:`SenderError` if no session is open or
        the queue is full; nothing is queued then."""
        if not isinstance(message, HostMessage):
            raise SenderError(f"{type(message).__name__} is not a host -> device message")
        if isinstance(message, IdentifyRequest):
            raise SenderError("identify_request opens a session: use start_session()")
        if not self.is_open:
            raise SenderError("no session is open" if not self._started else "the session is still opening")
        if len(self._pending) >= self._max_pending:
            raise SenderError(f"{len(self._pending)} commands already wait for the window")
        payload = message.encode()
        ticket = self._take_ticket()
        self._pending.append((ticket, message, payload))
        self._pump(now_ms)
        return ticket

    def data_to_send(self) -> bytes:
        """The bytes to write to the port now (and forgets them)."""
        out = bytes(self._out)
        self._out.clear()
        return out

    # ------------------------------------------------------------ receiving

    def on_device_frame(self, device_seq: int, message_type: int, now_ms: int) -> None:
        """Every good device frame: its seq byte is the device's next
        expected seq, whatever the message (ack, nak, report, event)."""
        if not self._started:
            return
        if self._opening:
            # Only the answer to our identify proves the device counts in our
            # numbering; an ack now may belong to the previous session.
            if message_type != _IDENTIFY_RESPONSE or device_seq != (self._base_seq + 1) & 0xFF:
                return
            self._opening = False
        acked = (device_seq - self._base_seq) & 0xFF
        if 1 <= acked <= len(self._in_flight):
            newest = self._in_flight[acked - 1]
            if not newest.resent:
                self._sample_rtt(now_ms - newest.sent_at_ms)
            for _ in range(acked):
                self._acked_through = self._in_flight.popleft().ticket
            self._base_seq = device_seq & 0xFF
            self.counters.frames_acked += acked
            self._rto_ms = self._base_rto_ms  # progress: undo the backoff
            self._timer_start_ms = now_ms
        if message_type == _NAK and device_seq == self._base_seq and self._in_flight:
            self.counters.naks += 1
            self._resend_all(now_ms)
        self._pump(now_ms)

    def on_frame(self, frame: Frame, now_ms: int) -> None:
        """:meth:`on_device_frame` for a decoded frame."""
        self.on_device_frame(frame.seq, frame.message_type, now_ms)

    # ------------------------------------------------------------ time

    def poll(self, now_ms: int) -> None:
        """Resends on timeout and sends a heartbeat when one is due."""
        resend_at = self._resend_at_ms()
        if resend_at is not None and now_ms >= resend_at:
            self.counters.timeouts += 1
            self._rto_ms = RETRANSMIT_MAX_MS if self._rto_ms >= RETRANSMIT_MAX_MS // 2 else self._rto_ms * 2
            self._resend_all(now_ms)
        heartbeat_at = self._heartbeat_at_ms()
        if heartbeat_at is not None and now_ms >= heartbeat_at:
            heartbeat = HostHeartbeat(host_time_ms=now_ms & 0xFFFFFFFF)
            self._pending.append((self._take_ticket(), heartbeat, heartbeat.encode()))
            self.counters.heartbeats_sent += 1
            self._pump(now_ms)

    def next_deadline_ms(self) -> int | None:
        """When :meth:`poll` has something to do next, or None (no session)."""
        return min((at for at in (self._heartbeat_at_ms(), self._resend_at_ms()) if at is not None), default=None)

    # ------------------------------------------------------------ inside

    def _take_ticket(self) -> int:
        ticket = self._next_ticket
        self._next_ticket += 1
        return ticket

    @staticmethod
    def _own(in_flight, pending):
        for item in in_flight:
            if not isinstance(item.message, (IdentifyRequest, HostHeartbeat)):
                yield item.ticket, item.message
        for ticket, message, _ in pending:
            if not isinstance(message, HostHeartbeat):
                yield ticket, message

    def _heartbeat_at_ms(self) -> int | None:
        # A heartbeat cannot go out while commands wait for the window; the
        # RTO deadline covers that case (no busy wait on a past deadline).
        if self.is_open and self._send_heartbeats and self._last_write_ms is not None and not self._pending and not self.window_full:
            return self._last_write_ms + HEARTBEAT_PERIOD_MS
        return None

    def _resend_at_ms(self) -> int | None:
        """When what is in flight goes again if not acknowledged. Only
        heartbeats in flight: at the next heartbeat's time rather than the
        RTO, which keeps the device hearing the host every 100 ms as before
        without a wake-up at every heartbeat's RTO that its ack (nearly
        always) has made moot."""
        if not self._in_flight:
            return None
        at = self._timer_start_ms + self._rto_ms
        if self._send_heartbeats and all(type(item.message) is HostHeartbeat for item in self._in_flight):
            at = max(at, self._timer_start_ms + HEARTBEAT_PERIOD_MS)
        return at

    def _pump(self, now_ms: int) -> None:
        while self._pending and not self.window_full:
            ticket, message, payload = self._pending.popleft()
            self._send_new(ticket, message, payload, now_ms)

    def _send_new(self, ticket: int, message: HostMessage, payload: bytes, now_ms: int) -> None:
        frame = encode_frame(self.next_seq, payload)
        if not self._in_flight:
            self._timer_start_ms = now_ms
        self._in_flight.append(_InFlight(ticket, message, frame, now_ms))
        self.counters.frames_sent += 1
        self._write(frame, now_ms, after_error=False)

    def _resend_all(self, now_ms: int) -> None:
        self._timer_start_ms = now_ms
        for i, item in enumerate(self._in_flight):
            item.resent = True
            self.counters.retransmissions += 1
            self._write(item.frame, now_ms, after_error=i == 0)

    def _write(self, frame: bytes, now_ms: int, *, after_error: bool) -> None:
        # A sync byte costs one byte and puts the device's decoder in step at
        # once after a pause or an error (PROTOCOL.md §2.1).
        paused = self._last_write_ms is None or now_ms - self._last_write_ms >= HEARTBEAT_PERIOD_MS
        if after_error or paused:
            self._out += _SYNC_BYTE
        self._out += frame
        self._last_write_ms = now_ms

    def _sample_rtt(self, rtt_ms: int) -> None:
        rtt_us = max(0, int(rtt_ms)) * 1000
        if self._srtt_us is None:
            self._srtt_us = rtt_us
            self._rttvar_us = rtt_us // 2
        else:
            err = abs(rtt_us - self._srtt_us)
            self._rttvar_us = self._rttvar_us - self._rttvar_us // 4 + err // 4  # beta = 1/4
            self._srtt_us = self._srtt_us - self._srtt_us // 8 + rtt_us // 8  # alpha = 1/8
        self._base_rto_ms = _clamp_rto((self._srtt_us + 4 * self._rttvar_us + 999) // 1000)
