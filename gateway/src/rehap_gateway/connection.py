"""The connection manager: keeps one device connected, forever.

It opens the port (``link.py``), opens a session (``identify_request``),
checks the device speaks our protocol (:func:`check_identity`: the protocol
hash, frame size and window), and then passes every device message on to
its listeners. It never sends motion of its own: after any reconnect the
device is where the last session left it (an identify holds a running job,
and a reset boots LOCKED), and what happens next is the job runner's and,
through it, a person's decision.

Supervision, both ways (device/PROTOCOL.md §5.6):

- **Device silence.** No good device frame for 300 ms (the device
  heartbeats every 100 ms whatever else flows) and the session is
  declared lost: listeners hear ``on_disconnected("device silent …")``,
  the port is closed and reopened. A port that closes (cable pulled,
  simulator stopped) is the same, at once.
- **A new boot id** (in an ``identify_response`` or a ``device_heartbeat``)
  means the device was reset: listeners hear it, and a running job fails.
- **Host silence.** The host sender heartbeats whenever it has written
  nothing for 100 ms. If the gateway itself stalled (its loop did not run
  for longer than the device's 300 ms hold threshold) the device has held
  on its own; :attr:`ConnectionManager.host_stalls` counts such gaps and
  listeners hear ``on_host_stall(gap_ms)`` so a hold the gateway did not
  ask for has a name.

Reconnection backs off exponentially from ``backoff_initial_s`` to
``backoff_max_s`` and returns to the start after every session that got as
far as an identify. A device whose protocol does not match is never used:
the manager keeps retrying at the longest backoff (a firmware update
fixes it) and reports it as ``incompatible``.
"""

from __future__ import annotations

import asyncio
import logging
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Callable, Protocol

from .link import DEFAULT_BAUDRATE, DeviceLink, LinkClosed, LinkError, monotonic_ms
from .protocol import (
    DeviceHeartbeat,
    DeviceMessage,
    HostMessage,
    IdentifyResponse,
    ProtocolMismatch,
    SenderError,
    SetReportRate,
    StateReport,
    check_identity,
)

__all__ = [
    "ConnectionListener",
    "ConnectionManager",
    "ConnectionState",
    "DeviceIdentity",
    "NotConnected",
]

log = logging.getLogger(__name__)

DEVICE_SILENCE_MS = 300  # PROTOCOL §5.6: three missed device heartbeats
HOST_STALL_MS = 250  # a loop gap this long means our heartbeats may have stopped
IDENTIFY_TIMEOUT_S = 3.0
IDENTIFY_RETRY_S = 0.25  # a new session if no answer by then (a 1 %-noisy line loses ~half of them)
REPORT_RATE_HZ = 100
# DESIGN §6: state reports at 50-100 Hz; lower saves a host with many devices.
REPORT_RATE_RANGE_HZ = (50, 100)


class ConnectionState(StrEnum):
    DISCONNECTED = "disconnected"  # waiting to retry
    CONNECTING = "connecting"  # opening the port
    IDENTIFYING = "identifying"  # session opening, identify sent
    CONNECTED = "connected"
    INCOMPATIBLE = "incompatible"  # the device speaks another protocol
    STOPPED = "stopped"


class NotConnected(Exception):
    """No session is open: the command was not sent."""


@dataclass(frozen=True, slots=True)
class DeviceIdentity:
    boot_id: int
    firmware_version: str
    protocol_hash: int
    queue_capacity: int
    window_frames: int
    position_valid: bool = True  # the joint angles were known when the session opened

    @classmethod
    def of(cls, response: IdentifyResponse) -> "DeviceIdentity":
        return cls(response.boot_id, response.firmware_version, response.protocol_hash,
                   response.queue_capacity, response.window_frames, bool(response.position_valid))


class ConnectionListener(Protocol):
    def on_connected(self, identity: DeviceIdentity, new_boot: bool | None) -> None: ...
    def on_disconnected(self, reason: str) -> None: ...
    def on_message(self, message: DeviceMessage, now_ms: int) -> None: ...
    def on_host_stall(self, gap_ms: int) -> None: ...
    # Optional, both or neither (see ConnectionManager._off_loop): on the
    # link's reader thread, may this message skip the loop, and take it there.
    #   def accepts_off_loop(self, message: DeviceMessage) -> bool: ...
    #   def on_message_off_loop(self, message: DeviceMessage, now_ms: int) -> None: ...


@dataclass(slots=True)
class ConnectionStats:
    attempts: int = 0
    sessions: int = 0  # identify answered and accepted
    disconnects: int = 0
    reboots_seen: int = 0
    last_connected_ms: int | None = None
    last_disconnected_ms: int | None = None
    last_disconnect_reason: str = ""
    reconnect_ms: list[int] = field(default_factory=list)  # disconnect -> next session, recent


class ConnectionManager:
    """Keeps ``url`` connected. ``await start()`` launches the loop;
    ``await stop()`` ends it and closes the port."""

    def __init__(self, url: str, *, baudrate: int = DEFAULT_BAUDRATE,
                 backoff_initial_s: float = 0.05, backoff_max_s: float = 2.0,
                 identify_timeout_s: float = IDENTIFY_TIMEOUT_S, device_silence_ms: int = DEVICE_SILENCE_MS,
                 report_rate_hz: int = REPORT_RATE_HZ, clock: Callable[[], int] = monotonic_ms) -> None:
        low, high = REPORT_RATE_RANGE_HZ
        if not low <= report_rate_hz <= high:
            raise ValueError(f"report rate {report_rate_hz} Hz is outside {low}..{high} Hz")
        self.url = url
        self.report_rate_hz = report_rate_hz
        self.baudrate = baudrate
        self.backoff_initial_s = backoff_initial_s
        self.backoff_max_s = backoff_max_s
        self.identify_timeout_s = identify_timeout_s
        self.device_silence_ms = device_silence_ms
        self._clock = clock
        self._listeners: list[ConnectionListener] = []
        self.state = ConnectionState.DISCONNECTED
        self.identity: DeviceIdentity | None = None
        self.last_report: StateReport | None = None
        self.last_report_ms: int | None = None
        self.last_error = ""
        self.stats = ConnectionStats()
        self.host_stalls = 0
        self._link: DeviceLink | None = None
        self._task: asyncio.Task | None = None
        self._session_lost: asyncio.Event | None = None
        self._identified: asyncio.Future | None = None
        self._known_boot_id: int | None = None
        self._last_tick_ms = 0
        self._off_loop_ok = False  # the session is connected and its listeners have heard so
        # (accepts_off_loop, on_message_off_loop) of every listener; None once one has not both
        self._off_loop_listeners: list[tuple[Callable, Callable]] | None = []

    # ------------------------------------------------------------ public

    def add_listener(self, listener: ConnectionListener) -> None:
        self._listeners.append(listener)
        accepts = getattr(listener, "accepts_off_loop", None)
        take = getattr(listener, "on_message_off_loop", None)
        if accepts is None or take is None:
            self._off_loop_listeners = None  # this one needs the loop for everything
        elif self._off_loop_listeners is not None:
            self._off_loop_listeners.append((accepts, take))

    @property
    def connected(self) -> bool:
        return self.state is ConnectionState.CONNECTED

    @property
    def link(self) -> DeviceLink | None:
        return self._link

    def submit(self, message: HostMessage) -> int:
        """Sends a command through the reliable channel; its ticket.
        Raises :class:`NotConnected` when no session is open."""
        link = self._link
        if not self.connected or link is None or not link.is_open:
            raise NotConnected(f"the device is {self.state.value}")
        try:
            return link.submit(message)
        except (LinkClosed, SenderError) as exc:
            raise NotConnected(str(exc)) from None

    def acknowledged(self, ticket: int) -> bool:
        link = self._link
        return link is not None and link.acknowledged(ticket)

    async def start(self) -> None:
        if self._task is None:
            self._task = asyncio.get_running_loop().create_task(self._run(), name=f"rehap-connection {self.url}")

    async def stop(self) -> None:
        task, self._task = self._task, None
        if task is not None:
            task.cancel()
            try:
                await task
            except asyncio.CancelledError:
                pass
        if self._link is not None:
            self._link.close()
            self._link = None
        self.state = ConnectionState.STOPPED

    async def wait_connected(self, timeout_s: float) -> None:
        """Returns once a session is open; TimeoutError otherwise."""
        async with asyncio.timeout(timeout_s):
            while not self.connected:
                await asyncio.sleep(0.01)

    def drop_session(self, reason: str) -> None:
        """Closes the port (the loop reopens it): for a session found broken."""
        self._lose(reason)
        if self._link is not None:
            self._link.close()

    # ------------------------------------------------------------ the loop

    async def _run(self) -> None:
        backoff = self.backoff_initial_s
        while True:
            ok = await self._one_session()
            if ok:
                backoff = self.backoff_initial_s
            delay = self.backoff_max_s if self.state is ConnectionState.INCOMPATIBLE else backoff
            if self.state is not ConnectionState.INCOMPATIBLE:
                self.state = ConnectionState.DISCONNECTED
            await asyncio.sleep(delay)
            if not ok:
                backoff = min(self.backoff_max_s, backoff * 2)

    async def _one_session(self) -> bool:
        """Opens, identifies and serves one session until it is lost.
        True if the device was identified."""
        self.stats.attempts += 1
        self._off_loop_ok = False
        self.state = ConnectionState.CONNECTING
        loop = asyncio.get_running_loop()
        self._session_lost = asyncio.Event()
        self._identified = loop.create_future()
        link = DeviceLink(self._on_message, self._on_link_closed, clock=self._clock, off_loop=self._off_loop)
        try:
            await link.open(self.url, baudrate=self.baudrate)
        except LinkError as exc:
            self._note_error(str(exc))
            return False
        self._link = link
        self.state = ConnectionState.IDENTIFYING
        link.start_session()
        try:
            response = await self._identify(link)
        except (TimeoutError, asyncio.TimeoutError):
            self._note_error(f"no identify_response within {self.identify_timeout_s:g} s")
            link.close()
            return False
        except LinkClosed as exc:
            self._note_error(str(exc))
            return False
        try:
            check_identity(response)
        except ProtocolMismatch as exc:
            self._note_error(f"incompatible device: {exc}")
            self.state = ConnectionState.INCOMPATIBLE
            link.close()
            return False
        identity = DeviceIdentity.of(response)
        new_boot = None if self._known_boot_id is None else identity.boot_id != self._known_boot_id
        if new_boot:
            self.stats.reboots_seen += 1
        self._known_boot_id = identity.boot_id
        self.identity = identity
        self.state = ConnectionState.CONNECTED
        now = self._clock()
        if self.stats.last_disconnected_ms is not None:
            self.stats.reconnect_ms = (self.stats.reconnect_ms + [now - self.stats.last_disconnected_ms])[-20:]
        self.stats.sessions += 1
        self.stats.last_connected_ms = now
        self.last_error = ""
        log.info("connected to %s: %s, boot id 0x%08x%s", self.url, identity.firmware_version, identity.boot_id,
                 " (new boot)" if new_boot else "")
        # Another host may have changed the rate: set ours.
        link.submit(SetReportRate(report_rate_hz=self.report_rate_hz))
        self._notify("on_connected", identity, new_boot)
        self._off_loop_ok = self.state is ConnectionState.CONNECTED and not self._session_lost.is_set()
        await self._supervise(link)
        return True

    async def _identify(self, link: DeviceLink) -> IdentifyResponse:
        """Waits for the identify_response; on a bad line, opens the session
        afresh (new seq, new nonce) every :data:`IDENTIFY_RETRY_S` rather
        than waiting out the sender's doubling RTO."""
        assert self._identified is not None
        deadline = self._clock() + int(self.identify_timeout_s * 1000)
        while True:
            try:
                async with asyncio.timeout(IDENTIFY_RETRY_S):
                    return await asyncio.shield(self._identified)
            except (TimeoutError, asyncio.TimeoutError):
                if self._identified.done():
                    # It came in the same loop turn as the timeout (a loaded
                    # host): opening afresh now would leave the session
                    # opening under an identified device.
                    return self._identified.result()
                if self._clock() >= deadline:
                    raise
                link.start_session()

    async def _supervise(self, link: DeviceLink) -> None:
        """Until the session is lost: :meth:`_tick` runs on the link's poll
        loop (no timer of its own: one loop wake-up fewer per tick)."""
        lost = self._session_lost
        assert lost is not None
        self._last_tick_ms = self._clock()
        link.supervise(lambda now: self._tick(link, now))
        await lost.wait()

    def _tick(self, link: DeviceLink, now: int) -> int | None:
        """One supervision step; returns when the device would have been
        silent too long (the link's poll step also runs at least every 100 ms,
        for the heartbeats and so for the stall check). Reports come every
        10 ms and keep pushing that back, so in a healthy session this adds
        no wake-up."""
        lost = self._session_lost
        if lost is None or lost.is_set():
            return None
        if self._check_stall(now):
            # Our own loop stood still: what the device sent meanwhile is
            # still queued for the loop. Judge its silence on the next tick.
            return None
        heard = link.last_rx_ms if link.last_rx_ms is not None else link.opened_ms
        if now - heard > self.device_silence_ms:
            self._lose(f"device silent for {now - heard} ms")
            link.close()
            return None
        return heard + self.device_silence_ms + 1

    def _check_stall(self, now: int) -> bool:
        # Called at every supervision tick (<= 100 ms apart) and before each
        # message on the loop: after a stall the messages read meanwhile
        # come first, and the stall must be known before the report that
        # shows its consequence.
        gap = now - self._last_tick_ms
        self._last_tick_ms = now
        if gap >= HOST_STALL_MS:
            self.host_stalls += 1
            log.warning("the gateway stalled for %d ms: the device may have held on its own", gap)
            self._notify("on_host_stall", gap)
            return True
        return False

    # ------------------------------------------------------------ events

    def _on_message(self, message: DeviceMessage, now_ms: int) -> None:
        if isinstance(message, IdentifyResponse):
            if self._identified is not None and not self._identified.done():
                self._identified.set_result(message)
            return
        if self.state is not ConnectionState.CONNECTED:
            return  # nothing from an unidentified session is trusted
        self._check_stall(self._clock())
        if isinstance(message, DeviceHeartbeat) and self.identity and message.boot_id != self.identity.boot_id:
            # Reset between two heartbeats without the port closing (a Due
            # whose USB stayed up through a watchdog reset cannot do this, a
            # simulator restarted behind a bridge can).
            self.stats.reboots_seen += 1
            self._known_boot_id = message.boot_id
            self._lose(f"device rebooted (boot id 0x{message.boot_id:08x})")
            if self._link is not None:
                self._link.close()
            return
        if isinstance(message, StateReport):
            self.last_report = message
            self.last_report_ms = now_ms
        self._notify("on_message", message, now_ms)

    def _off_loop(self, message: DeviceMessage, now_ms: int) -> bool:
        """On the link's reader thread: takes a plain message there when
        every listener can (``accepts_off_loop`` and ``on_message_off_loop``)
        — a state report nothing on the loop waits for, a device heartbeat
        of the known boot — so the loop does not wake for it. Anything
        else (identify, events, acks and reports a command or a job waits
        for, a new boot id) goes to :meth:`_on_message` on the loop. The
        stall check stays on the loop: it measures the loop."""
        if not self._off_loop_ok or self.state is not ConnectionState.CONNECTED:
            return False
        if isinstance(message, DeviceHeartbeat):
            identity = self.identity
            if identity is None or message.boot_id != identity.boot_id:
                return False
        elif isinstance(message, IdentifyResponse):
            return False
        listeners = self._off_loop_listeners
        if listeners is None:
            return False
        for accepts, _ in listeners:
            try:
                if not accepts(message):
                    return False
            except Exception:  # noqa: BLE001 - a gate's bug sends the message the safe way: to the loop
                log.exception("connection listener %s failed judging %s (reader thread)",
                              getattr(accepts, "__qualname__", accepts), message.NAME)
                return False
        if isinstance(message, StateReport):
            self.last_report = message
            self.last_report_ms = now_ms
        for _, take in listeners:
            try:
                take(message, now_ms)
            except Exception:  # noqa: BLE001 - one listener's bug must not stop the others
                log.exception("connection listener %s failed (reader thread)", getattr(take, "__qualname__", take))
        return True

    def _on_link_closed(self, reason: str) -> None:
        if self._identified is not None and not self._identified.done():
            self._identified.set_exception(LinkClosed(reason))
            self._identified.exception()  # retrieved: no "never retrieved" warning
        self._lose(reason)

    def _lose(self, reason: str) -> None:
        lost = self._session_lost
        was_connected = self.state is ConnectionState.CONNECTED
        self._off_loop_ok = False
        if lost is not None and lost.is_set():
            return
        if lost is not None:
            lost.set()
        if was_connected:
            self.state = ConnectionState.DISCONNECTED
            self.stats.disconnects += 1
            self.stats.last_disconnected_ms = self._clock()
            self.stats.last_disconnect_reason = reason
            self.last_report = None
            log.warning("lost %s: %s", self.url, reason)
            self._notify("on_disconnected", reason)

    def _note_error(self, error: str) -> None:
        if error != self.last_error:
            log.warning("%s: %s", self.url, error)
        self.last_error = error

    def _notify(self, method: str, *args) -> None:
        for listener in list(self._listeners):
            fn = getattr(listener, method, None)
            if fn is None:
                continue
            try:
                fn(*args)
            except Exception:  # noqa: BLE001 - one listener's bug must not stop the others
                log.exception("connection listener %s.%s failed", type(listener).__name__, method)
