"""The job runner: one routine run on the patient, from text to the end.

A job takes routine text, the patient's limits and the controller, and:

1. compiles it with ``rehap_routines`` from the device's **measured**
   position (a routine that cannot run is refused before anything is sent);
2. checks every segment again here, with the device's own numbers in its own
   float32 arithmetic (:func:`check_segments`: envelope, the patient's range
   and speed, continuity, duration), so a segment the device would refuse
   is refused before motion starts — and the device checks once more;
3. configures the device (limits, controller, patient, resistance) and
   unlocks it under that configuration's CRC; compiles again from the angle
   the device now holds if it differs from the measured one;
4. streams the segments with credit-based flow control: never more
   outstanding than the ``queue_credits`` of the last report minus the
   segments sent since (those the report's frame did not acknowledge yet),
   and never more than :data:`MAX_UNACKED_SEGMENTS` in the window, so a stop
   always finds room in it;
5. follows the device's reports: exact progress is the executed device time
   (the start of the executing segment, found by its id, plus its elapsed
   ms) over the routine's total; the job ends **completed** when the last
   segment is reported done and the device is IDLE.

Job states: ``queued`` (accepted, configuring) → ``running`` ⇄ ``held`` →
``completed`` | ``cancelled`` | ``failed`` (a fault, an e-stop, a refusal)
| ``interrupted`` (the link was lost or the device rebooted). The last four
are final: an interrupted job is never resumed, and after a reconnect the
gateway only ever takes motion away (it cancels what an interrupted job
left queued on the device). One job at a time; a second start is refused
with the reason.

:class:`DeviceControl` is what jobs and the jog share: the latest report,
command outcomes (the report that acknowledges a command reflects it,
because the device acts on a command before it reports; a refusal is a
``command_rejected`` event or, if that was lost, a rise of the sticky
``commands_rejected`` counter), who owns motion, and segment ids.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import math
import struct
from collections import deque
from dataclasses import dataclass, field
from enum import StrEnum
from typing import Callable

from rehap_routines import ENVELOPE, CompiledRoutine, Limits, Pose, RoutineError, Segment, check

from .connection import ConnectionManager, DeviceIdentity, NotConnected
from .link import monotonic_ms
from .protocol import (
    Cancel,
    ClearFault,
    CommandRejected,
    Configure,
    Controller,
    DeviceMessage,
    DeviceState,
    Discomfort,
    Estop,
    Event,
    Hold,
    HostMessage,
    MessageType,
    QueueSegment,
    RejectReason,
    ResistanceDetected,
    Resume,
    StateReport,
    Unlock,
    fault_name,
    seal_configure,
)

__all__ = [
    "CommandRefused",
    "DeviceControl",
    "Job",
    "JobRequest",
    "JobRunner",
    "JobState",
    "PatientSettings",
    "check_segments",
]

log = logging.getLogger(__name__)

MAX_UNACKED_SEGMENTS = 4  # of the 8-frame window: a stop never waits behind segments
CREDIT_RESERVE = 1  # one queue slot kept free: a rounding of ours never costs a queue_full
MAX_SEGMENT_MS = 600_000  # the device's own bound (core/device README)
CONTINUITY_DEG = 0.05  # the device's continuity tolerance
PEAK_SPEED_FACTOR_F32 = 2.6018242  # control::kPeakSpeedFactor, as the device has it
COMMAND_TIMEOUT_S = 2.0  # a command's outcome, retransmissions included
SETTLE_TIMEOUT_S = 3.0  # a cancel's smooth stop (0.5 s ramp) and then IDLE
PROGRESS_PERIOD_MS = 100  # job progress is published at most this often (and at every transition)


class JobState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    HELD = "held"
    COMPLETED = "completed"
    CANCELLED = "cancelled"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @property
    def final(self) -> bool:
        return self in _FINAL


_FINAL = {JobState.COMPLETED, JobState.CANCELLED, JobState.FAILED, JobState.INTERRUPTED}


class CommandRefused(Exception):
    """A command that was not carried out; ``code`` is a stable word for
    machines, the message the reason for people."""

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


@dataclass(frozen=True, slots=True)
class PatientSettings:
    """What ``configure`` carries besides the limits."""

    controller: Controller = Controller.REHAP
    height_m: float = 0.0  # 0: unknown, the device keeps its default leg model
    weight_kg: float = 0.0
    resistance_sensitivity: float = 0.5  # 0 = off .. 1 = most sensitive


@dataclass(frozen=True, slots=True)
class JobRequest:
    routine_text: str
    limits: Limits
    patient: PatientSettings = PatientSettings()
    filename: str = "<routine>"
    run_id: str = ""  # the caller's name for the run (the webapp's), echoed back


# ---------------------------------------------------------------- checks


def _f32(x: float) -> float:
    return struct.unpack("<f", struct.pack("<f", x))[0]


def check_segments(segments: tuple[Segment, ...] | list[Segment], limits: Limits, start: Pose) -> list[str]:
    """Every reason the device would refuse one of ``segments`` (empty if
    none), computed as the device computes it: the envelope, the patient's
    range, continuity within 0.05° from ``start``, the duration, and the peak
    speed in float32. The routine compiler checked the same in double; this
    is the gateway's own layer (DESIGN §9)."""
    problems: list[str] = []
    previous = {"femur": start.femur_deg, "tibia": start.tibia_deg}
    factor = _f32(PEAK_SPEED_FACTOR_F32)
    for segment in segments:
        where = f"segment {segment.index + 1} (line {segment.line})"
        if not 0 < segment.duration_ms <= MAX_SEGMENT_MS:
            problems.append(f"{where}: duration {segment.duration_ms} ms outside 1..{MAX_SEGMENT_MS}")
        duration_s = _f32(_f32(float(segment.duration_ms)) * _f32(0.001))
        for link in ("femur", "tibia"):
            a = _f32(getattr(segment, f"{link}_start_deg"))
            b = _f32(getattr(segment, f"{link}_end_deg"))
            hard, mine = ENVELOPE.link(link), limits.link(link)
            if not (math.isfinite(a) and math.isfinite(b)):
                problems.append(f"{where}: {link} angle not finite")
                continue
            if not abs(_f32(a - _f32(previous[link]))) <= CONTINUITY_DEG:
                problems.append(f"{where}: {link} starts at {a:.3f} deg, not where the previous move ended ({previous[link]:.3f})")
            for angle in (a, b):
                if not hard.min_deg <= angle <= hard.max_deg:
                    problems.append(f"{where}: {link} {angle:g} deg outside the device envelope {hard.range_text()}")
                elif not _f32(mine.min_deg) <= angle <= _f32(mine.max_deg):
                    problems.append(f"{where}: {link} {angle:g} deg outside the limits {mine.range_text()}")
            if duration_s > 0:
                peak = _f32(_f32(factor * abs(_f32(b - a))) / duration_s)
                limit = _f32(min(mine.max_speed_deg_s, hard.max_speed_deg_s))
                if peak > limit:
                    problems.append(f"{where}: {link} peaks at {peak:.3f} deg/s, above the limit {limit:g} deg/s")
            previous[link] = b
        if len(problems) > 20:
            problems.append("...")
            break
    return problems


def make_configure(limits: Limits, patient: PatientSettings) -> Configure:
    return seal_configure(Configure(
        femur_min_deg=limits.femur.min_deg, femur_max_deg=limits.femur.max_deg,
        femur_max_speed_deg_s=limits.femur.max_speed_deg_s,
        tibia_min_deg=limits.tibia.min_deg, tibia_max_deg=limits.tibia.max_deg,
        tibia_max_speed_deg_s=limits.tibia.max_speed_deg_s,
        controller=Controller(patient.controller),
        patient_height_m=patient.height_m, patient_weight_kg=patient.weight_kg,
        resistance_sensitivity=patient.resistance_sensitivity, config_crc=0,
    ))


_REFUSAL_DETAIL = {1: "wrong state", 2: "not configured", 3: "the cause persists", 4: "outside limits", 5: "busy (still stopping or backing off)"}


def describe_rejection(event: CommandRejected) -> str:
    try:
        kind = MessageType(event.rejected_type).name.lower()
    except ValueError:
        kind = f"0x{event.rejected_type:02x}"
    reason = RejectReason(event.reason).name.lower() if event.reason in RejectReason._value2member_map_ else str(event.reason)
    text = f"the device refused {kind}: {reason}"
    if event.rejected_type != MessageType.QUEUE_SEGMENT and event.detail in _REFUSAL_DETAIL:
        text += f" ({_REFUSAL_DETAIL[event.detail]})"
    elif event.detail:
        text += f" (detail {event.detail})"
    return text


# ---------------------------------------------------------------- device control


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
        self._event_listeners: list[Callable[[Event], None]] = []
        self._link_listeners: list[Callable[[str, object], None]] = []
        self._next_segment_id = 1
        self.last_event_index = 0
        self.events_missed = 0
        connection.add_listener(self)

    # listeners ---------------------------------------------------------

    def on_report(self, fn: Callable[[StateReport], None]) -> None:
        self._report_listeners.append(fn)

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


# ---------------------------------------------------------------- jobs


@dataclass(slots=True)
class Job:
    job_id: str
    request: JobRequest
    compiled: CompiledRoutine
    state: JobState = JobState.QUEUED
    reason: str = ""  # why the job is in its state (held, failed, ...)
    first_segment_id: int = 0
    sent: int = 0  # segments submitted
    tickets: list[int] = field(default_factory=list)
    executed_ms: int = 0
    segment_index: int | None = None  # executing, 0-based
    created_ms: int = field(default_factory=monotonic_ms)
    started_ms: int | None = None
    ended_ms: int | None = None
    cancel_requested: bool = False
    hold_requested: str = ""  # the name of the hold we asked for (hold, discomfort)
    config_crc: int = 0

    @property
    def total_ms(self) -> int:
        return self.compiled.duration_ms

    @property
    def progress(self) -> float:
        return 1.0 if self.total_ms == 0 and self.state is JobState.COMPLETED else (
            0.0 if self.total_ms == 0 else min(1.0, self.executed_ms / self.total_ms))

    @property
    def time_left_ms(self) -> int:
        return max(0, self.total_ms - self.executed_ms)

    @property
    def last_segment_id(self) -> int:
        return self.first_segment_id + len(self.compiled.segments) - 1

    def snapshot(self) -> dict:
        return {
            "job_id": self.job_id, "run_id": self.request.run_id, "state": self.state.value, "reason": self.reason,
            "progress": self.progress, "executed_ms": self.executed_ms, "total_ms": self.total_ms,
            "time_left_ms": self.time_left_ms, "segment_index": self.segment_index,
            "segments_total": len(self.compiled.segments), "segments_sent": self.sent,
        }


class JobRunner:
    """Runs one job at a time on the device behind ``control``.
    ``on_job(job, transition)`` hears every transition (``transition`` True)
    and progress at most every 100 ms (False)."""

    def __init__(self, control: DeviceControl, on_job: Callable[[Job, bool], None] | None = None) -> None:
        self.control = control
        self.job: Job | None = None
        self.history: deque[Job] = deque(maxlen=20)
        self._on_job = on_job or (lambda job, transition: None)
        self._ids = itertools.count(1)
        self._task: asyncio.Task | None = None
        self._last_progress_ms = 0
        self._host_stall = False
        self._resistance_seen = False
        self._stale_motion = False
        control.on_report(self._on_report)
        control.on_event(self._on_event)
        control.on_link(self._on_link)

    @property
    def active(self) -> bool:
        return self.job is not None and not self.job.state.final

    # ------------------------------------------------------------ start

    async def start(self, request: JobRequest) -> Job:
        """Accepts a job (``queued``) and runs it in the background; raises
        :class:`CommandRefused` with the reason if it cannot start."""
        control = self.control
        if self.active:
            raise CommandRefused("busy", f"job {self.job.job_id} is {self.job.state.value}: one job at a time")
        if control.owner is not None:
            raise CommandRefused("busy", f"the device is in use by the {control.owner}")
        if not control.connected:
            raise CommandRefused("not_connected", "the device is not connected")
        report = await control.current_report()
        state = DeviceState(report.state)
        if state == DeviceState.FAULT:
            raise CommandRefused("device_fault", f"the device has a latched fault ({fault_name(report.fault_code)}): clear it first")
        if state not in (DeviceState.LOCKED, DeviceState.IDLE):
            raise CommandRefused("device_busy", f"the device is {state.name}: cancel what it is doing first")
        start = Pose(report.femur_position_deg, report.tibia_position_deg)
        compiled = self._compile(request, start)
        job = Job(f"job-{next(self._ids)}", request, compiled)
        self.job = job
        control.owner = "job"
        self.history.append(job)
        self._host_stall = self._resistance_seen = False
        self._publish(job, True)
        self._task = asyncio.get_running_loop().create_task(self._run(job), name=job.job_id)
        return job

    def _compile(self, request: JobRequest, start: Pose) -> CompiledRoutine:
        try:
            compiled = check(request.routine_text, request.filename, request.limits, start=start)
        except RoutineError as exc:
            raise CommandRefused("routine_invalid", exc.report()) from None
        if not compiled.segments:
            raise CommandRefused("routine_empty", "the routine has no motion to run")
        problems = check_segments(compiled.segments, request.limits, start)
        if problems:
            raise CommandRefused("limits", "; ".join(problems))
        return compiled

    async def _run(self, job: Job) -> None:
        control = self.control
        try:
            configure, report = await control.configure_and_unlock(job.request.limits, job.request.patient)
            job.config_crc = configure.config_crc
            if job.state.final:
                return
            held = Pose(report.femur_reference_deg, report.tibia_reference_deg)
            if held != job.compiled.start:
                # Unlock holds the angle measured at that moment; start from it exactly.
                job.compiled = self._compile(job.request, held)
            if job.cancel_requested:
                self._finish(job, JobState.CANCELLED, "cancelled before motion started")
                return
            job.first_segment_id = control.allocate_segment_ids(len(job.compiled.segments))
            job.started_ms = monotonic_ms()
            self._transition(job, JobState.RUNNING, "")
            self._stream(job, report, control.connection.link.sender.acknowledged_through)
        except CommandRefused as exc:
            if not job.state.final:
                self._finish(job, JobState.FAILED, f"could not start: {exc.reason}")
        except Exception as exc:  # noqa: BLE001 - a bug here must still end the job
            log.exception("job %s", job.job_id)
            if not job.state.final:
                self._finish(job, JobState.FAILED, f"internal error: {exc}")

    # ------------------------------------------------------------ streaming

    def _stream(self, job: Job, report: StateReport, acked_through: int) -> None:
        if job.state not in (JobState.RUNNING, JobState.HELD) or job.cancel_requested or job.first_segment_id == 0:
            return
        segments = job.compiled.segments
        unacked = sum(1 for t in job.tickets if t > acked_through)
        free = report.queue_credits - CREDIT_RESERVE - unacked
        room = MAX_UNACKED_SEGMENTS - unacked
        while job.sent < len(segments) and free > 0 and room > 0:
            s = segments[job.sent]
            message = QueueSegment(
                segment_id=job.first_segment_id + job.sent, duration_ms=s.duration_ms,
                femur_start_deg=s.femur_start_deg, femur_end_deg=s.femur_end_deg,
                tibia_start_deg=s.tibia_start_deg, tibia_end_deg=s.tibia_end_deg,
            )
            try:
                job.tickets.append(self.control.submit(message))
            except CommandRefused:
                return  # the link went; _on_link ends the job
            job.sent += 1
            free -= 1
            room -= 1
        # Tickets the device has reported on are no longer needed.
        if len(job.tickets) > 64:
            job.tickets = [t for t in job.tickets if t > acked_through]

    # ------------------------------------------------------------ following the device

    def _on_report(self, report: StateReport) -> None:
        job = self.job
        if self._stale_motion:
            # The first report after a reconnect: what an interrupted job
            # left queued on the device must never run.
            self._stale_motion = False
            if report.state in (DeviceState.RUNNING, DeviceState.HELD) and self.control.owner is None:
                self._cancel_stale_motion(report)
        if job is None or job.state.final or job.first_segment_id == 0:
            return
        state = DeviceState(report.state)
        if report.config_crc != job.config_crc and state != DeviceState.FAULT:
            self._finish(job, JobState.FAILED, "the device's configuration changed under the job")
            self._cancel_device()
            return
        self._update_progress(job, report)
        if state == DeviceState.FAULT:
            code = report.fault_code
            reason = "emergency stop" if fault_name(code) == "emergency_stop" else f"device fault: {fault_name(code)}"
            self._finish(job, JobState.FAILED, reason)
            return
        if state == DeviceState.IDLE and job.sent == len(job.compiled.segments) and \
                report.last_completed_segment_id == job.last_segment_id:
            job.executed_ms = job.total_ms
            if job.cancel_requested:
                self._finish(job, JobState.CANCELLED, "cancelled at the very end")
            else:
                self._finish(job, JobState.COMPLETED, "")
            return
        if state == DeviceState.IDLE and job.cancel_requested:
            self._finish(job, JobState.CANCELLED, "cancelled")
            return
        if state == DeviceState.HELD and job.state is JobState.RUNNING and not job.cancel_requested:
            # (a cancel decelerates through HELD: the job stays running until IDLE)
            self._transition(job, JobState.HELD, self._hold_reason(job))
        elif state == DeviceState.RUNNING and job.state is JobState.HELD:
            job.hold_requested = ""
            self._transition(job, JobState.RUNNING, "")
        elif state == DeviceState.LOCKED:
            self._finish(job, JobState.FAILED, "the device locked during the job")
            return
        link = self.control.connection.link
        if link is not None:
            self._stream(job, report, link.sender.acknowledged_through)
        now = monotonic_ms()
        if now - self._last_progress_ms >= PROGRESS_PERIOD_MS:
            self._last_progress_ms = now
            self._publish(job, False)

    def _hold_reason(self, job: Job) -> str:
        if job.cancel_requested:
            return "cancelling"
        if job.hold_requested:
            return job.hold_requested
        if self._resistance_seen:
            return "the device held: patient resistance"
        if self._host_stall:
            return "the device held: the gateway fell silent"
        return "the device held on its own"

    def _update_progress(self, job: Job, report: StateReport) -> None:
        first, last = job.first_segment_id, job.last_segment_id
        segments = job.compiled.segments
        executed = job.executed_ms
        if first <= report.segment_id <= last:
            i = report.segment_id - first
            job.segment_index = i
            executed = segments[i].start_ms + min(report.segment_elapsed_ms, segments[i].duration_ms)
        elif first <= report.last_completed_segment_id <= last:
            i = report.last_completed_segment_id - first
            executed = segments[i].end_ms
        job.executed_ms = max(job.executed_ms, executed)  # device time only moves on

    def _on_event(self, event: Event) -> None:
        if isinstance(event, ResistanceDetected):
            self._resistance_seen = True
        job = self.job
        if job is None or job.state.final:
            return
        if isinstance(event, CommandRejected) and event.rejected_type == MessageType.QUEUE_SEGMENT \
                and job.first_segment_id <= event.detail <= job.last_segment_id:
            # A refused segment breaks the chain: stop the job, smoothly.
            self._finish(job, JobState.FAILED, describe_rejection(event))
            self._cancel_device()

    def _on_link(self, kind: str, detail: object) -> None:
        if kind == "disconnected":
            if self.control.owner == "job":
                self.control.owner = None
            if self.job is not None and not self.job.state.final:
                self._finish(self.job, JobState.INTERRUPTED, f"link lost: {detail}")
        elif kind == "connected":
            identity, new_boot = detail
            # Whatever an interrupted job left queued must never run: cancel
            # it as soon as a report shows the device RUNNING or HELD.
            self._stale_motion = True
            if new_boot and self.job is not None and not self.job.state.final:
                self._finish(self.job, JobState.INTERRUPTED, "the device rebooted")
        elif kind == "host_stall":
            self._host_stall = True

    def _cancel_stale_motion(self, report: StateReport) -> None:
        log.warning("the device is %s after a reconnect with no job: cancelling what is left", DeviceState(report.state).name)
        self._cancel_device()

    def _cancel_device(self) -> None:
        try:
            self.control.submit(Cancel())
        except CommandRefused:
            pass

    # ------------------------------------------------------------ transitions

    def _transition(self, job: Job, state: JobState, reason: str) -> None:
        if job.state is state and job.reason == reason:
            return
        job.state = state
        job.reason = reason
        log.info("%s %s%s", job.job_id, state.value, f": {reason}" if reason else "")
        self._publish(job, True)

    def _finish(self, job: Job, state: JobState, reason: str) -> None:
        job.ended_ms = monotonic_ms()
        if self.control.owner == "job":
            self.control.owner = None
        self._transition(job, state, reason)

    def _publish(self, job: Job, transition: bool) -> None:
        try:
            self._on_job(job, transition)
        except Exception:  # noqa: BLE001
            log.exception("job listener failed")

    # ------------------------------------------------------------ commands

    def _require_job(self, *states: JobState) -> Job:
        job = self.job
        if job is None or job.state.final:
            raise CommandRefused("no_job", "no job is running")
        if job.state not in states:
            raise CommandRefused("wrong_job_state", f"job {job.job_id} is {job.state.value}")
        return job

    async def hold(self) -> Job:
        job = self.job
        if job is not None and job.state is JobState.HELD:
            raise CommandRefused("wrong_job_state", f"job {job.job_id} is already held")
        if job is not None and job.state is JobState.QUEUED:
            raise CommandRefused("wrong_job_state", f"job {job.job_id} has not started moving: cancel it instead")
        job = self._require_job(JobState.RUNNING)
        job.hold_requested = "held by request"
        await self.control.command(Hold(), lambda r: r.state in (DeviceState.HELD, DeviceState.IDLE, DeviceState.FAULT))
        return job

    async def discomfort(self) -> Job | None:
        """The patient's stop: always sent (the device records it in every
        state); in a running job it backs off and holds."""
        job = self.job if self.active else None
        if job is not None and job.state in (JobState.RUNNING, JobState.HELD):
            job.hold_requested = "patient discomfort"
        self.control.submit(Discomfort())
        return job

    async def resume(self) -> Job:
        job = self.job
        if job is not None and job.state in (JobState.RUNNING, JobState.QUEUED):
            raise CommandRefused("wrong_job_state", f"job {job.job_id} is {job.state.value}, not held")
        job = self._require_job(JobState.HELD)
        if job.cancel_requested:
            raise CommandRefused("wrong_job_state", f"job {job.job_id} is being cancelled")
        await self.control.command(Resume(), lambda r: r.state in (DeviceState.RUNNING, DeviceState.IDLE))
        job.hold_requested = ""
        return job

    async def cancel(self) -> Job:
        job = self._require_job(JobState.QUEUED, JobState.RUNNING, JobState.HELD)
        if job.cancel_requested:
            raise CommandRefused("wrong_job_state", f"job {job.job_id} is already being cancelled")
        job.cancel_requested = True
        if job.first_segment_id == 0:
            return job  # not streaming yet: _run ends it as cancelled before any motion
        await self.control.command(Cancel(), lambda r: r.state in (DeviceState.IDLE, DeviceState.FAULT),
                                   timeout_s=SETTLE_TIMEOUT_S, settle=True)
        return job

    async def estop(self) -> Job | None:
        """Motors off at once. Accepted in every state while connected."""
        job = self.job if self.active else None
        if job is not None:
            job.hold_requested = "emergency stop"
        await self.control.command(Estop(), lambda r: r.state == DeviceState.FAULT)
        return job

    async def clear_fault(self) -> StateReport:
        report = await self.control.current_report()
        if report.state != DeviceState.FAULT:
            raise CommandRefused("no_fault", f"the device is {DeviceState(report.state).name}: no fault to clear")
        return await self.control.command(ClearFault(fault_code=report.fault_code),
                                          lambda r: r.state == DeviceState.LOCKED)

    async def wait_final(self, job: Job, timeout_s: float) -> Job:
        async with asyncio.timeout(timeout_s):
            while not job.state.final:
                await asyncio.sleep(0.01)
        return job

