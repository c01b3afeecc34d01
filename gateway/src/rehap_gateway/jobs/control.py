"""The gateway's view of the device and its commands, shared by the job
runner, the device commands and the jog.

:class:`DeviceControl` is a connection listener. It keeps the latest report,
fans reports, events and link changes out to its listeners, and decides a
command's outcome: the report that acknowledges a command reflects it,
because the device acts on a command before it reports; a refusal is a
``command_rejected`` event or, if that was lost, a rise of the sticky
``commands_rejected`` counter. It also knows who owns motion (the job or
the jog) and hands out segment ids.
"""

from __future__ import annotations

import asyncio
import logging
from collections import deque
from typing import Callable

from rehap_routines import Limits

from ..connection import ConnectionManager, DeviceIdentity, NotConnected
from ..link import monotonic_ms
from ..protocol import (
    CommandRejected,
    Configure,
    DeviceMessage,
    DeviceState,
    Event,
    HostMessage,
    RejectReason,
    StateReport,
    Unlock,
)
from .checks import describe_rejection, make_configure
from .model import CommandRefused, PatientSettings

__all__ = ["COMMAND_TIMEOUT_S", "DeviceControl"]

log = logging.getLogger(__name__)

COMMAND_TIMEOUT_S = 2.0  # a command's outcome, retransmissions included


class DeviceControl:
    """The gateway's view of the device and its commands, shared by the job
    runner and the jog. A connection listener."""

    def __init__(self, connection: ConnectionManager) -> None:
        self.connection = connection
        self.report: StateReport | None = None
        self.identity: DeviceIdentity | None = None
        self.owner: str | None = None  # "job" or "jog": who moves the leg now
        self.rejections: deque[tuple[int, CommandRejected]] = deque(maxlen=64)  # (seen count, event)
        self._rejections_seen = 0
        self._waiters: list[asyncio.Future] = []
        self._report_listeners: list[Callable[[StateReport], None]] = []
        # per report listener: (gate, handler or None) for the link's reader thread, or None (loop only)
        self._report_off_loop: list[tuple[Callable[[StateReport], bool], Callable[[StateReport], None] | None] | None] = []
        self._event_listeners: list[Callable[[Event], None]] = []
        self._link_listeners: list[Callable[[str, object], None]] = []
        self._next_segment_id = 1
        self.last_event_index = 0
        self.events_missed = 0
        connection.add_listener(self)

    # listeners ---------------------------------------------------------

    def on_report(self, fn: Callable[[StateReport], None], *,
                  off_loop: Callable[[StateReport], None] | None = None,
                  off_loop_gate: Callable[[StateReport], bool] | None = None) -> None:
        """``fn(report)`` on the event loop for every report. A listener with
        ``off_loop`` or ``off_loop_gate`` lets reports skip the loop: for a
        report that ``off_loop_gate`` (default: always) passes — called on
        the link's reader thread, it must only look — ``off_loop(report)``
        runs there instead of ``fn`` (a gate alone: such a report needs
        nothing from this listener). One listener with neither keeps every
        report on the loop (so does a command waiting for a report)."""
        self._report_listeners.append(fn)
        if off_loop is None and off_loop_gate is None:
            self._report_off_loop.append(None)
        else:
            self._report_off_loop.append((off_loop_gate or (lambda report: True), off_loop))

    def on_event(self, fn: Callable[[Event], None]) -> None:
        self._event_listeners.append(fn)

    def on_link(self, fn: Callable[[str, object], None]) -> None:
        """``fn(kind, detail)``: "connected" (identity, new_boot), "disconnected" (reason), "host_stall" (gap)."""
        self._link_listeners.append(fn)

    # ConnectionListener -------------------------------------------------

    def on_connected(self, identity: DeviceIdentity, new_boot: bool | None) -> None:
        if self.identity is None or identity.boot_id != self.identity.boot_id:
            self._next_segment_id = 1
            self.last_event_index = 0
        self.identity = identity
        self.report = None
        for fn in list(self._link_listeners):
            fn("connected", (identity, new_boot))

    def on_disconnected(self, reason: str) -> None:
        self.report = None
        for waiter in self._waiters:
            if not waiter.done():
                waiter.set_exception(NotConnected(reason))
                waiter.exception()
        self._waiters.clear()
        for fn in list(self._link_listeners):
            fn("disconnected", reason)

    def on_host_stall(self, gap_ms: int) -> None:
        for fn in list(self._link_listeners):
            fn("host_stall", gap_ms)

    def on_message(self, message: DeviceMessage, now_ms: int) -> None:
        if isinstance(message, StateReport):
            self.report = message
            for fn in list(self._report_listeners):
                fn(message)
            waiters, self._waiters = self._waiters, []
            for waiter in waiters:
                if not waiter.done():
                    waiter.set_result(message)
        elif isinstance(message, Event):
            if message.event_index > self.last_event_index + 1 and self.last_event_index:
                self.events_missed += message.event_index - self.last_event_index - 1
            self.last_event_index = max(self.last_event_index, message.event_index)
            if isinstance(message, CommandRejected):
                self._rejections_seen += 1
                self.rejections.append((self._rejections_seen, message))
                log.info("%s", describe_rejection(message))
            for fn in list(self._event_listeners):
                fn(message)

    def accepts_off_loop(self, message: DeviceMessage) -> bool:
        """On the reader thread: may ``message`` skip the loop? Reports,
        when nothing waits for one and every report listener agrees; never
        events; heartbeats and acks (nothing here uses them)."""
        if isinstance(message, StateReport):
            if self._waiters or self.report is None:
                return False
            for entry in self._report_off_loop:
                if entry is None or not entry[0](message):
                    return False
            return True
        return not isinstance(message, Event)

    def on_message_off_loop(self, message: DeviceMessage, now_ms: int) -> None:
        if isinstance(message, StateReport):
            self.report = message
            for entry in list(self._report_off_loop):
                if entry is not None and entry[1] is not None:
                    entry[1](message)

    # commands ----------------------------------------------------------

    @property
    def connected(self) -> bool:
        return self.connection.connected

    @property
    def state(self) -> DeviceState | None:
        return None if self.report is None else DeviceState(self.report.state)

    def submit(self, message: HostMessage) -> int:
        try:
            return self.connection.submit(message)
        except NotConnected as exc:
            raise CommandRefused("not_connected", f"the device is not connected ({exc})") from None

    async def next_report(self, timeout_s: float = 1.0) -> StateReport:
        future = asyncio.get_running_loop().create_future()
        self._waiters.append(future)
        try:
            async with asyncio.timeout(timeout_s):
                return await future
        except NotConnected as exc:
            raise CommandRefused("not_connected", f"the device was lost ({exc})") from None
        except (TimeoutError, asyncio.TimeoutError):
            raise CommandRefused("timeout", f"no state report for {timeout_s:g} s") from None

    async def current_report(self, timeout_s: float = 1.0) -> StateReport:
        if not self.connected:
            raise CommandRefused("not_connected", f"the device is not connected ({self.connection.state.value})")
        return self.report if self.report is not None else await self.next_report(timeout_s)

    async def command(self, message: HostMessage, done: Callable[[StateReport], bool], *,
                      timeout_s: float = COMMAND_TIMEOUT_S, settle: bool = False) -> StateReport:
        """Sends ``message`` and waits for its outcome: the first report that
        acknowledges it and satisfies ``done``. A ``command_rejected`` for it
        (or the sticky counter rising, if the event was lost) refuses it.
        With ``settle``, ``done`` may become true only later (a cancel's
        smooth stop); otherwise the acknowledging report decides."""
        seen_before = self._rejections_seen
        baseline = self.report.commands_rejected if self.report is not None else None
        ticket = self.submit(message)
        deadline = monotonic_ms() + int(timeout_s * 1000)
        acked_report: StateReport | None = None
        while True:
            remaining = (deadline - monotonic_ms()) / 1000
            if remaining <= 0:
                what = "acknowledged" if acked_report is None else "carried out"
                raise CommandRefused("timeout", f"{message.NAME} not {what} within {timeout_s:g} s")
            report = await self.next_report(remaining)
            if not self.connection.acknowledged(ticket):
                continue
            rejection = self._rejection_since(seen_before, message.TYPE)
            if rejection is not None:
                raise CommandRefused(f"device_{RejectReason(rejection.reason).name.lower()}" if rejection.reason in RejectReason._value2member_map_ else "device_refused",
                                     describe_rejection(rejection))
            if done(report):
                return report
            if acked_report is None:
                acked_report = report
                if baseline is not None and (report.commands_rejected - baseline) & 0xFFFFFFFF:
                    # The refusal's event was lost; the counter says it happened.
                    raise CommandRefused("device_refused", f"the device refused {message.NAME} (its reason was lost on the line)")
            if not settle:
                # One more report's grace: a refusal's event precedes the report, so it would be here.
                if report is not acked_report:
                    raise CommandRefused("unexpected_state", f"{message.NAME} acknowledged but the device is {DeviceState(report.state).name}")

    def _rejection_since(self, seen_before: int, message_type: int) -> CommandRejected | None:
        for seen, event in self.rejections:
            if seen > seen_before and event.rejected_type == message_type:
                return event
        return None

    async def configure_and_unlock(self, limits: Limits, patient: PatientSettings) -> tuple[Configure, StateReport]:
        """Configures the device for this patient and unlocks it; returns the
        configure and the report that shows the device IDLE under it."""
        configure = make_configure(limits, patient)
        report = await self.command(configure, lambda r: r.config_crc == configure.config_crc)
        if report.state == DeviceState.LOCKED:
            report = await self.command(Unlock(config_crc=configure.config_crc), lambda r: r.state == DeviceState.IDLE)
        if report.state != DeviceState.IDLE or report.config_crc != configure.config_crc:
            raise CommandRefused("unexpected_state", f"the device is {DeviceState(report.state).name} after configure")
        return configure, report

    def allocate_segment_ids(self, count: int) -> int:
        """The first of ``count`` fresh segment ids: above anything the device
        reports, so a previous session's completions never count as ours."""
        floor = 0
        if self.report is not None:
            floor = max(self.report.last_completed_segment_id, self.report.segment_id)
        first = max(self._next_segment_id, floor + 1)
        self._next_segment_id = first + count
        return first
