"""The serial link to one device: a pyserial port, the frame decoder and the
host's reliable sender, glued to an asyncio loop.

:class:`SerialTransport` opens any pyserial URL (``/dev/serial/by-id/…``,
``/dev/ttyACM0``, a pty path, ``socket://127.0.0.1:PORT``). The device link reads it on a reader thread
of its own (``threaded``: blocked in poll(2), one wake-up per chunk, no
event-loop turn); other users get ``on_data`` on the loop (``add_reader``
for a port with a file descriptor, a polling thread for ``loop://``,
``spy://``). Writes are a few dozen bytes at a time, made where the
bytes come from (the loop, or the reader thread for what an
acknowledgement releases), under the link's lock. It refuses to
open a port at **1200 baud**: on an Arduino Due, opening the native port at
1200 baud and closing it erases the flash (the bootloader's "1200 bps
touch"), and nothing in this gateway has a reason to do it.

:class:`DeviceLink` puts the protocol package on top (device/PROTOCOL.md):
bytes read → :class:`FrameDecoder` → every good frame to
:meth:`HostSender.on_frame` (every device frame also acknowledges) and its
message either to ``off_loop`` on the reader thread (plain state reports
and heartbeats: recorded and published there) or to the listener on the
loop (everything else, in order); commands go through
:meth:`DeviceLink.submit` into the sender's window; a loop timer calls
:meth:`HostSender.poll` at its next deadline (retransmission, host
heartbeat) and, at the same wake-ups, the session's supervisor
(:meth:`DeviceLink.supervise`). Time is the loop's
monotonic clock in milliseconds. Opening a session (identify) and deciding
what to do with what the device says belong to ``connection.py``.
"""

from __future__ import annotations

import asyncio
import logging
import os
import select
import threading
import time
from dataclasses import dataclass
from typing import Callable

import serial
from serial.urlhandler.protocol_socket import Serial as _SOCKET_SERIAL

from .protocol import (
    DecodeError,
    DeviceMessage,
    FrameDecoder,
    HostHeartbeat,
    HostMessage,
    MAX_FRAME_BYTES,
    HostSender,
    StateReport,
    SYNC,
    decode_frame,
    encode_frame,
)
from .protocol.frame import MIN_FRAME_BYTES
from .protocol.report_fast import STATE_REPORT_PAYLOAD_BYTES, STATE_REPORT_TYPE, decode_state_report

__all__ = ["DEFAULT_BAUDRATE", "FORBIDDEN_BAUDRATE", "DeviceLink", "LinkClosed", "LinkError", "SerialTransport", "monotonic_ms"]

log = logging.getLogger(__name__)

#: USB CDC ignores the rate; a real UART would use it. Never 1200 (see above).
DEFAULT_BAUDRATE = 115200
FORBIDDEN_BAUDRATE = 1200
_READ_CHUNK = 4096
_STATE_REPORT_FRAME_BYTES = STATE_REPORT_PAYLOAD_BYTES + MIN_FRAME_BYTES  # the frame's overhead is its minimum size
_READ_TIMEOUT_S = 0.02  # the reader thread's poll period (ports without a file descriptor only)
_WRITE_TIMEOUT_S = 0.25
_IDLE_POLL_S = 0.025  # the poll step's period while the sender has no session
_MAX_POLL_S = 0.1  # and its longest sleep otherwise (it wakes at the sender's deadlines and for keep-alives)
NOISY_HOLD_MS = 3000  # a line that corrupted a frame counts as noisy this long
KEEPALIVE_MS = 80  # nothing written this long: a duplicate heartbeat (see DeviceLink._keep_alive)


def monotonic_ms() -> int:
    return time.monotonic_ns() // 1_000_000


class LinkError(Exception):
    """The port cannot be opened or used (with the reason)."""


class LinkClosed(LinkError):
    """The port went away (device unplugged, simulator stopped) or was closed."""


class SerialTransport:
    """A pyserial port. ``on_closed(reason)`` is called in the event loop's
    thread, exactly once, whoever closes. ``on_data(bytes)`` is called in
    the event loop's thread too, unless ``threaded``: then a reader thread
    of the transport's own blocks on the port and calls ``on_data`` itself,
    in that thread, with everything there is (see :class:`DeviceLink`: the
    loop then wakes only for what needs it)."""

    def __init__(self, port: serial.SerialBase, loop: asyncio.AbstractEventLoop,
                 on_data: Callable[[bytes], None], on_closed: Callable[[str], None], *,
                 threaded: bool = False) -> None:
        self._port = port
        self._loop = loop
        self._on_data = on_data
        self._on_closed = on_closed
        self._closing = threading.Event()
        self._close_lock = threading.Lock()  # who closes: close() or the reader thread, once
        self._closed_reported = False
        self.url = port.portstr
        self.bytes_read = 0
        self.bytes_written = 0
        self.threaded = threaded
        self._thread: threading.Thread | None = None
        self._stop_pipe: tuple[int, int] | None = None
        try:
            self._fd: int | None = port.fileno()  # pty, tty and socket:// have one
        except Exception:  # noqa: BLE001 - loop://, spy:// and the like
            self._fd = None
        if self._fd is not None and not threaded:
            loop.add_reader(self._fd, self._on_readable)
            return
        if self._fd is not None:
            self._stop_pipe = os.pipe()  # close() writes to it: the blocked reader wakes and leaves
            target = self._read_fd_loop
        else:
            target = self._read_loop
        self._thread = threading.Thread(target=target, name=f"rehap-link-reader {self.url}", daemon=True)
        self._thread.start()

    @classmethod
    async def open(cls, url: str, on_data: Callable[[bytes], None], on_closed: Callable[[str], None], *,
                   baudrate: int = DEFAULT_BAUDRATE, threaded: bool = False) -> "SerialTransport":
        """Opens ``url`` (off the loop: opening may block) or raises LinkError."""
        port = await asyncio.get_running_loop().run_in_executor(None, open_port, url, baudrate)
        return cls(port, asyncio.get_running_loop(), on_data, on_closed, threaded=threaded)

    @property
    def is_open(self) -> bool:
        return not self._closing.is_set()

    def write(self, data: bytes) -> None:
        """Writes now, from the loop; a failed write closes the transport."""
        if not data or self._closing.is_set():
            return
        try:
            self._port.write(data)
            self.bytes_written += len(data)
        except (serial.SerialException, OSError, ValueError, TypeError, AttributeError) as exc:
            # TypeError/AttributeError: pyserial's socket:// handle is None
            # once closed under us (a reconnect racing a stop).
            self._report_closed(f"write failed: {exc}")
            self.close()

    def close(self) -> None:
        """Closes at once for the loop; the port itself is closed on a
        helper thread (pyserial's socket close sleeps 0.3 s)."""
        with self._close_lock:
            if self._closing.is_set():
                return
            self._closing.set()
        self._stop_reading()
        self._report_closed("closed by the gateway")
        threading.Thread(target=self._close_port, name="rehap-link-close", daemon=True).start()

    def _close_port(self) -> None:
        thread = self._thread
        if thread is not None and thread is not threading.current_thread():
            thread.join(1.0)  # it leaves at once: the stop pipe woke it
        _close_quietly(self._port)
        self._close_pipe()

    def _close_pipe(self) -> None:
        with self._close_lock:
            pipe, self._stop_pipe = self._stop_pipe, None
        for pipe_fd in pipe or ():
            try:
                os.close(pipe_fd)
            except OSError:
                pass

    def _stop_reading(self) -> None:
        if self._thread is not None:
            with self._close_lock:
                if self._stop_pipe is not None:
                    try:
                        os.write(self._stop_pipe[1], b"x")
                    except OSError:
                        pass
            return
        if self._fd is None:
            return
        fd, self._fd = self._fd, None
        try:
            if self._loop.is_closed():
                return
            try:
                running = asyncio.get_running_loop() is self._loop
            except RuntimeError:
                running = False
            if running:
                self._loop.remove_reader(fd)
            else:
                self._loop.call_soon_threadsafe(self._loop.remove_reader, fd)
        except (RuntimeError, ValueError, OSError):  # the loop is gone or the fd already closed
            pass

    def _on_readable(self) -> None:
        """The loop's reader callback: everything there is, at once (timeout 0)."""
        if self._closing.is_set():
            return
        port = self._port
        try:
            data = port.read(_READ_CHUNK)
            if not data and isinstance(port, _SOCKET_SERIAL):
                raise serial.SerialException("socket disconnected")
        except (serial.SerialException, OSError, TypeError, AttributeError, ValueError) as exc:
            if not self._closing.is_set():
                self._closing.set()
                self._stop_reading()
                self._report_closed(str(exc) if str(exc).startswith("read failed") else f"read failed: {exc}")
                threading.Thread(target=_close_quietly, args=(port,), name="rehap-link-close", daemon=True).start()
            return
        if data:
            self.bytes_read += len(data)
            self._on_data(bytes(data))

    def _report_closed(self, reason: str) -> None:
        def report() -> None:
            if not self._closed_reported:
                self._closed_reported = True
                self._on_closed(reason)

        try:
            if self._thread is not None and threading.current_thread() is self._thread:
                self._loop.call_soon_threadsafe(report)
            else:
                report()
        except RuntimeError:  # the loop is closed: nobody to tell
            pass

    def _read_fd_loop(self) -> None:
        """The reader thread of a ``threaded`` port with a file descriptor:
        blocks in poll(2) until the port (or close()) has something, then
        reads everything there is and hands it on, here."""
        port, fd = self._port, self._fd
        assert fd is not None and self._stop_pipe is not None
        stop_r = self._stop_pipe[0]
        sock = getattr(port, "_socket", None) if isinstance(port, _SOCKET_SERIAL) else None
        poller = select.poll()
        poller.register(fd, select.POLLIN | select.POLLPRI)
        poller.register(stop_r, select.POLLIN)
        reason = ""
        try:
            while not self._closing.is_set():
                try:
                    poller.poll()
                    if self._closing.is_set():
                        return
                    data = sock.recv(_READ_CHUNK) if sock is not None else os.read(fd, _READ_CHUNK)
                except (BlockingIOError, InterruptedError):
                    continue
                except (OSError, ValueError, AttributeError) as exc:
                    reason = f"read failed: {exc}"
                    return
                if not data:
                    reason = ("read failed: socket disconnected" if sock is not None else
                              "read failed: device reports readiness to read but returned no data "
                              "(device disconnected or multiple access on port?)")
                    return
                self.bytes_read += len(data)
                try:
                    self._on_data(data)
                except Exception:  # noqa: BLE001 - a bug downstream must not stop the reading
                    log.exception("link reader: handling %d bytes failed", len(data))
        finally:
            if reason:
                with self._close_lock:
                    mine = not self._closing.is_set()
                    self._closing.set()
                if mine:
                    self._report_closed(reason)
                    _close_quietly(port)
                    self._close_pipe()

    def _read_loop(self) -> None:
        """The reader thread, for a port without a file descriptor: polls."""
        port = self._port
        while not self._closing.is_set():
            try:
                data = port.read(max(1, min(_READ_CHUNK, port.in_waiting)))
                if not data:
                    time.sleep(_READ_TIMEOUT_S / 4)
            except (serial.SerialException, OSError, TypeError, AttributeError, ValueError) as exc:
                # TypeError/AttributeError/ValueError: pyserial's handles vanish
                # under a concurrent close(); the port is gone either way.
                if not self._closing.is_set():
                    self._closing.set()
                    self._report_closed(str(exc) if str(exc).startswith("read failed") else f"read failed: {exc}")
                    _close_quietly(port)
                return
            if data:
                self.bytes_read += len(data)
                if self.threaded:
                    try:
                        self._on_data(bytes(data))
                    except Exception:  # noqa: BLE001
                        log.exception("link reader: handling %d bytes failed", len(data))
                    continue
                try:
                    self._loop.call_soon_threadsafe(self._on_data, bytes(data))
                except RuntimeError:
                    return


def _close_quietly(port: serial.SerialBase) -> None:
    try:
        port.close()
    except Exception:  # noqa: BLE001 - closing a dead port may fail any way
        pass


def open_port(url: str, baudrate: int = DEFAULT_BAUDRATE) -> serial.SerialBase:
    """The pyserial port for ``url``, opened at ``baudrate``. Refuses 1200
    baud however it is asked for (the argument or a URL option), checking
    before the port is ever opened."""
    if baudrate == FORBIDDEN_BAUDRATE:
        raise LinkError("refusing to open a port at 1200 baud: on an Arduino Due that erases the firmware")
    try:
        port = serial.serial_for_url(url, baudrate=baudrate, timeout=0,
                                     write_timeout=_WRITE_TIMEOUT_S, do_not_open=True)
    except (serial.SerialException, ValueError, OSError) as exc:
        raise LinkError(f"cannot use {url!r}: {exc}") from None
    if port.baudrate == FORBIDDEN_BAUDRATE:
        raise LinkError(f"refusing to open {url!r} at 1200 baud: on an Arduino Due that erases the firmware")
    try:
        port.open()
    except (serial.SerialException, ValueError, OSError) as exc:
        raise LinkError(f"cannot open {url!r}: {exc}") from None
    if port.baudrate == FORBIDDEN_BAUDRATE:  # a handler that changed it while opening
        port.close()
        raise LinkError(f"{url!r} opened at 1200 baud: closed at once")
    return port


@dataclass(slots=True)
class DeviceLinkCounters:
    messages: int = 0
    undecodable: int = 0  # good CRC, not a valid device message (PROTOCOL §9)
    keepalives: int = 0  # duplicate heartbeats written while the window was stalled
    padding_bytes: int = 0  # filler written on a noisy line


class DeviceLink:
    """One open port speaking the protocol. ``on_message(message, now_ms)``
    gets every decoded device message in the event loop's thread (after the
    sender has seen its frame, so acknowledgements are already counted);
    ``on_closed(reason)`` once when the port goes away.

    The port is read by the transport's reader thread, which decodes the
    frames and does the sender's bookkeeping there (under :attr:`lock`,
    which every use of the sender takes). Each message is then offered to
    ``off_loop(message, now_ms)``, on the reader thread: it returns True if
    it took the message there (a plain state report: record and publish;
    a device heartbeat of the known boot), False to have it delivered to
    ``on_message`` on the loop. Messages keep their order: once one waits
    for the loop, the ones after it go the same way. So the event loop
    wakes for what needs it (acks a command waits for, events, a job's
    reports, timers), not for every report."""

    def __init__(self, on_message: Callable[[DeviceMessage, int], None], on_closed: Callable[[str], None], *,
                 clock: Callable[[], int] = monotonic_ms,
                 off_loop: Callable[[DeviceMessage, int], bool] | None = None) -> None:
        self._on_message = on_message
        self._on_closed = on_closed
        self._off_loop = off_loop
        self._clock = clock
        self.decoder = FrameDecoder()
        self.sender = HostSender()
        self.acked_at_message = 0  # sender.acknowledged_through as of the message being delivered
        self.lock = threading.RLock()  # the sender, the writes and the poll step's bookkeeping
        self.counters = DeviceLinkCounters()
        self.transport: SerialTransport | None = None
        self._timer: asyncio.TimerHandle | None = None  # the poll step's next run (a plain loop timer)
        self._wake_pending = False  # a poll step is already queued with call_soon
        self._loop: asyncio.AbstractEventLoop | None = None
        self._loop_thread: int | None = None
        self.last_rx_ms: int | None = None  # last good device frame
        self.opened_ms = clock()
        self._last_tx_ms = self.opened_ms
        self._noisy_until_ms = 0  # a bad frame was seen by either end recently
        self._device_bad_frames: int | None = None
        self._host_errors = 0
        self._closed = False
        self._poll_at_ms: int | None = None  # when the poll step runs next by its timer (None: not armed)
        self._tick: Callable[[int], int | None] | None = None  # the session's supervisor (see supervise)
        self._tick_at_ms: int | None = None
        self._posted = 0  # messages handed to the loop (written by the reader thread only)
        self._delivered = 0  # and delivered there (written by the loop only)
        self.off_loop_messages = 0  # taken by off_loop on the reader thread

    async def open(self, url: str, *, baudrate: int = DEFAULT_BAUDRATE) -> None:
        self._bind_loop()
        self.transport = await SerialTransport.open(url, self._on_data, self._transport_closed, baudrate=baudrate,
                                                    threaded=True)
        self.opened_ms = self._clock()
        self._arm()

    def _bind_loop(self) -> None:
        self._loop = asyncio.get_running_loop()
        self._loop_thread = threading.get_ident()

    @property
    def is_open(self) -> bool:
        return not self._closed and self.transport is not None and self.transport.is_open

    def start_session(self) -> None:
        """Random first seq, a sync byte and identify_request alone (§5.3).
        Whatever was in flight is forgotten and never resent."""
        with self.lock:
            dropped = self.sender.start_session(self._clock())
            self._flush()
        if dropped:
            log.warning("new session: %d unacknowledged command(s) dropped, not resent", len(dropped))

    def submit(self, message: HostMessage) -> int:
        """Queues a command; returns its ticket (see :meth:`acknowledged`)."""
        if not self.is_open:
            raise LinkClosed("the link is closed")
        with self.lock:
            ticket = self.sender.submit(message, self._clock())
            self._flush()
        return ticket

    def supervise(self, tick: Callable[[int], int | None]) -> None:
        """Runs ``tick(now_ms)`` on the loop at every poll step, before
        its own work; the step also runs by the time ``tick`` returns (ms; None: no sooner than it would anyway, at most
        :data:`_MAX_POLL_S`). One timer for both: the connection's
        supervision rides on the wake-ups the sender needs (heartbeats)."""
        self._tick = tick
        self._tick_at_ms = None
        self._wake_loop()

    def acknowledged(self, ticket: int) -> bool:
        return ticket <= self.sender.acknowledged_through

    def close(self) -> None:
        if self.transport is not None:
            self.transport.close()
        else:
            self._transport_closed("closed by the gateway")

    # ------------------------------------------------------------ inside

    def _flush(self, *, wake: bool = True) -> None:
        """Writes what the sender has (under :attr:`lock`); runs the poll
        step soon (``wake``), or, for a received frame, only if the sender's
        next deadline is now earlier than the step's timer: acknowledgements
        only ever postpone work, and a wake-up per report costs a loop turn
        each."""
        data = self.sender.data_to_send()
        if data and self.transport is not None:
            self._last_tx_ms = self._clock()
            self.transport.write(data)
        if not wake:
            at = self._poll_at_ms
            deadline = self.sender.next_deadline_ms()
            wake = at is None or (deadline is not None and deadline < at)
        if wake:
            self._wake_loop()

    def _wake_loop(self) -> None:
        if self._on_loop_thread():
            self._poll_soon()
        elif self._loop is not None:
            try:
                self._loop.call_soon_threadsafe(self._poll_soon)
            except RuntimeError:  # the loop is closed
                pass

    def _poll_soon(self) -> None:
        """On the loop: run the poll step at the loop's next turn instead of at its timer."""
        if self._wake_pending or self._closed or self._loop is None:
            return
        if self._timer is not None:
            self._timer.cancel()
            self._timer = None
        self._wake_pending = True
        self._loop.call_soon(self._poll_step)

    def _on_loop_thread(self) -> bool:
        return self._loop_thread is None or threading.get_ident() == self._loop_thread

    def _on_data(self, data: bytes) -> None:
        """Bytes read off the port: on the reader thread (or, in tests and
        the benchmark, on the loop's)."""
        if self._closed:
            return
        now = self._clock()
        on_loop = self._on_loop_thread()
        if not on_loop and self._off_loop is not None and self._take_plain_report(data, now):
            return
        to_loop: list[tuple[DeviceMessage, int, int]] = []
        with self.lock:
            frames = self.decoder.feed(data)
            if self.decoder.counters.errors != self._host_errors:
                self._host_errors = self.decoder.counters.errors
                self._noisy_until_ms = now + NOISY_HOLD_MS
            messages: list[tuple[DeviceMessage, int]] = []  # with what was acknowledged at its frame
            for frame in frames:
                self.last_rx_ms = now
                self.sender.on_frame(frame, now)
                try:
                    message = decode_frame(frame)
                except DecodeError:
                    self.counters.undecodable += 1
                    continue
                if not isinstance(message, DeviceMessage):
                    self.counters.undecodable += 1
                    continue
                self.counters.messages += 1
                if isinstance(message, StateReport):
                    if self._device_bad_frames is not None and message.bad_frames != self._device_bad_frames:
                        self._noisy_until_ms = now + NOISY_HOLD_MS
                    self._device_bad_frames = message.bad_frames
                messages.append((message, self.sender.acknowledged_through))
            self._flush(wake=False)
        off_loop = self._off_loop
        for message, acked in messages:
            if off_loop is not None and not to_loop and self._posted == self._delivered:
                try:
                    if off_loop(message, now):
                        self.off_loop_messages += 1
                        continue
                except Exception:  # noqa: BLE001 - a listener's bug must not kill the link
                    log.exception("device message listener failed on %s (reader thread)", message.NAME)
                    continue
            if on_loop:
                self._deliver_one(message, now, acked)
            else:
                to_loop.append((message, now, acked))
        if to_loop and self._loop is not None:
            self._posted += len(to_loop)
            try:
                self._loop.call_soon_threadsafe(self._deliver, to_loop)
            except RuntimeError:  # the loop is closed: nobody to tell
                pass

    def _take_plain_report(self, data: bytes, now: int) -> bool:
        """The reader thread's shortcut for what nearly every read is: one
        whole state report frame, nothing buffered, and a sender with
        nothing in flight or waiting (so the frame acknowledges nothing, no
        deadline moves, nothing is written: :meth:`_on_data`'s bookkeeping
        would change nothing but the counters kept here). False: not such a
        read, nothing taken; the general path does it all."""
        if len(data) != _STATE_REPORT_FRAME_BYTES or data[2] != STATE_REPORT_TYPE:
            return False
        sender = self.sender
        with self.lock:
            if not sender.idle or not self.decoder.feed_whole(data):
                return False
            self.last_rx_ms = now
            try:
                report = decode_state_report(data[2:-3])
            except DecodeError:
                self.counters.undecodable += 1
                return True
            self.counters.messages += 1
            if self._device_bad_frames is not None and report.bad_frames != self._device_bad_frames:
                self._noisy_until_ms = now + NOISY_HOLD_MS
            self._device_bad_frames = report.bad_frames
            acked = sender.acknowledged_through
        if self._posted == self._delivered:
            try:
                if self._off_loop(report, now):
                    self.off_loop_messages += 1
                    return True
            except Exception:  # noqa: BLE001 - a listener's bug must not kill the link
                log.exception("device message listener failed on %s (reader thread)", report.NAME)
                return True
        if self._loop is not None:
            self._posted += 1
            try:
                self._loop.call_soon_threadsafe(self._deliver, [(report, now, acked)])
            except RuntimeError:  # the loop is closed: nobody to tell
                pass
        return True

    def _deliver(self, batch: list[tuple[DeviceMessage, int, int]]) -> None:
        for message, now, acked in batch:
            try:
                if not self._closed:
                    self._deliver_one(message, now, acked)
            finally:
                self._delivered += 1

    def _deliver_one(self, message: DeviceMessage, now: int, acked: int) -> None:
        # What the device had acknowledged when this message's frame came: a
        # report's queue credits count the commands acknowledged before it,
        # not those whose acks were read after it in the same batch.
        self.acked_at_message = acked
        try:
            self._on_message(message, now)
        except Exception:  # noqa: BLE001 - a listener's bug must not kill the link
            log.exception("device message listener failed on %s", message.NAME)

    def _transport_closed(self, reason: str) -> None:
        if self._closed:
            return
        self._closed = True
        if self._timer is not None:
            self._timer.cancel()
        self._on_closed(reason)

    def _arm(self) -> None:
        """On the loop: sleep until the sender's next deadline (or the
        keep-alive's, or the supervisor's), at most :data:`_MAX_POLL_S`.
        A plain loop timer, not a task waiting with a timeout: about half
        the CPU per wake-up, and this wakes 10-20 times a second."""
        if self._closed or self._loop is None:
            return
        with self.lock:
            sender = self.sender
            deadline = sender.next_deadline_ms()
            now = self._clock()
            if deadline is not None and sender.is_open and (sender.pending or sender.window_full):
                # The sender cannot heartbeat now (see _keep_alive): wake for
                # the keep-alive. Otherwise its own heartbeat deadline comes
                # first and a keep-alive before it would only double the writes.
                deadline = min(deadline, self._last_tx_ms + KEEPALIVE_MS)
            tick_at = self._tick_at_ms
            if tick_at is not None:
                deadline = tick_at if deadline is None else min(deadline, tick_at)
            delay_s = _IDLE_POLL_S if deadline is None else max(0.0, min(_MAX_POLL_S, (deadline - now) / 1000))
            self._poll_at_ms = now + int(delay_s * 1000)
        if self._timer is not None:
            self._timer.cancel()
        self._timer = self._loop.call_later(delay_s, self._poll_step)

    def _poll_step(self) -> None:
        """At a deadline or a wake-up: the supervisor's tick, the sender's
        timers (:meth:`_poll_once`), and the next deadline armed."""
        self._timer = None
        self._poll_at_ms = None
        if self._closed:
            return
        # Wake-ups asked for during the step (its own writes) need no step of
        # their own: the _arm at its end sees their deadlines.
        self._wake_pending = True
        try:
            now = self._clock()
            tick = self._tick
            if tick is not None:
                try:
                    self._tick_at_ms = tick(now)
                except Exception:  # noqa: BLE001 - the sender's timers must go on
                    log.exception("link supervisor failed")
            if not self._closed:
                self._poll_once(now)
        finally:
            self._wake_pending = False
            self._arm()

    def _poll_once(self, now: int) -> None:
        """The poll step's work: retransmissions, the sender's
        heartbeat, and the keep-alive only if neither was written."""
        with self.lock:
            self.sender.poll(now)
            # What poll wrote (a heartbeat, a resend) counts before the
            # keep-alive looks at the silence: never both at once.
            self._flush(wake=False)
            self._keep_alive(now)

    def _keep_alive(self, now: int) -> None:
        """The device holds after 300 ms without a good host frame. The
        sender heartbeats every 100 ms, but not while its window is full:
        on a noisy line a lost frame can stall the window for several
        doubled RTOs, and the device would hold a healthy job. So when
        nothing was written for :data:`KEEPALIVE_MS`, write a heartbeat
        numbered 64 *behind* the window: the device takes it as a duplicate
        (acks it again, delivers nothing, PROTOCOL §5.2), which proves the
        host alive without touching the sender's sequence or window."""
        sender = self.sender
        if not sender.is_open or now - self._last_tx_ms < KEEPALIVE_MS or self.transport is None:
            return
        base = (sender.next_seq - sender.in_flight) & 0xFF
        frame = encode_frame((base - 64) & 0xFF, HostHeartbeat(host_time_ms=now & 0xFFFFFFFF).encode())
        self._last_tx_ms = now
        self.counters.keepalives += 1
        padding = b""
        if self._noisy_until_ms > now:
            # A corrupted length byte makes the device's decoder wait for up
            # to 120 bytes before it rescans (PROTOCOL §2.3); at heartbeat
            # rates that is most of a second of "silence". Filler completes
            # such a candidate at once; good frames after it are found.
            padding = bytes([SYNC]) * MAX_FRAME_BYTES
            self.counters.padding_bytes += len(padding)
        self.transport.write(bytes([SYNC]) + frame + padding)
