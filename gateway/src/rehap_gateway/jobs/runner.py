"""The job runner: one routine run on the patient, from text to the end.

A job takes routine text, the patient's limits and the controller, and:

1. compiles it with ``rehap_routines`` from the device's **measured**
   position (a routine that cannot run is refused before anything is sent;
   so is any job while the device does not know its joint angles);
2. checks every segment again here (:func:`.checks.check_segments`), so a
   segment the device would refuse is refused before motion starts — and
   the device checks once more;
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

The job's state machine (``model.JobState``) is driven from here, by what
the device reports. An interrupted job is never resumed, and after a
reconnect the gateway only ever takes motion away (it cancels what an
interrupted job left queued on the device). One job at a time; a second
start is refused with the reason. The commands that act on a running job
(hold, resume, cancel, e-stop, ...) are in ``commands.py``.
"""

from __future__ import annotations

import asyncio
import itertools
import logging
import secrets
from collections import deque
from typing import Callable

from rehap_routines import CompiledRoutine, Pose, RoutineError, check

from ..link import monotonic_ms
from ..protocol import (
    Cancel,
    CommandRejected,
    DeviceState,
    Event,
    MessageType,
    QueueSegment,
    ResistanceDetected,
    StateReport,
    fault_name,
)
from .checks import POSITION_UNKNOWN_HINT, check_segments, describe_rejection
from .control import DeviceControl
from .model import CommandRefused, Job, JobRequest, JobState

__all__ = ["JobRunner", "MAX_UNACKED_SEGMENTS", "PROGRESS_PERIOD_MS", "new_instance_id"]

log = logging.getLogger(__name__)

MAX_UNACKED_SEGMENTS = 4  # of the 8-frame window: a stop never waits behind segments
CREDIT_RESERVE = 1  # one queue slot kept free: a rounding of ours never costs a queue_full
PROGRESS_PERIOD_MS = 100  # job progress is published at most this often (and at every transition)


def new_instance_id() -> str:
    """A random name for one runner (one gateway process): its job ids are
    ``job-<instance>-<n>``, so they never repeat after a restart."""
    return secrets.token_hex(6)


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
        self.instance_id = new_instance_id()  # job ids: job-<instance>-<n>, unique across restarts
        self._forbidden: dict[str, None] = {}  # caller job ids cancelled before they started (oldest first)
        self._task: asyncio.Task | None = None
        self._last_progress_ms = 0
        self._host_stall = False
        self._resistance_seen = False
        self._stale_motion = False
        self._followed: tuple | None = None  # _follow_key after the last report _on_report took
        control.on_report(self._on_report, off_loop_gate=self._idle_for)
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
        if not report.position_valid:
            raise CommandRefused("position_unknown", f"cannot start a job: {POSITION_UNKNOWN_HINT}")
        if state not in (DeviceState.LOCKED, DeviceState.IDLE):
            raise CommandRefused("device_busy", f"the device is {state.name}: cancel what it is doing first")
        job_id = self._job_id_for(request)
        start = Pose(report.femur_position_deg, report.tibia_position_deg)
        compiled = self._compile(request, start)
        job = Job(job_id, request, compiled)
        self.job = job
        control.owner = "job"
        self.history.append(job)
        self._host_stall = self._resistance_seen = False
        self._publish(job, True)
        self._task = asyncio.get_running_loop().create_task(self._run(job), name=job.job_id)
        return job

    def _job_id_for(self, request: JobRequest) -> str:
        """The caller's job id (``run_id``) if it gave one — it must be
        globally unique, and one this runner has used is refused — else
        ``job-<instance>-<n>``."""
        if request.run_id:
            if request.run_id in self._forbidden:
                raise CommandRefused("wrong_state", f"job {request.run_id} was cancelled before it started")
            if any(j.job_id == request.run_id for j in self.history):
                raise CommandRefused("wrong_state", f"job id {request.run_id!r} was already used: job ids are never reused")
            return request.run_id
        return f"job-{self.instance_id}-{next(self._ids)}"

    def forbid(self, job_id: str) -> None:
        """A cancel came for ``job_id`` before any such job: never start it."""
        self._forbidden[job_id] = None
        while len(self._forbidden) > 1000:
            del self._forbidden[next(iter(self._forbidden))]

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
        self._follow(report)
        job = self.job
        link = self.control.connection.link
        self._followed = None if job is None or link is None else self._follow_key(job, report, link.acked_at_message)

    def _follow(self, report: StateReport) -> None:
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
        job.update_progress(report.segment_id, report.segment_elapsed_ms, report.last_completed_segment_id)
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
            # acknowledged as of this report's frame (not as of now): the
            # acks read after it are of segments its credits do not count
            self._stream(job, report, link.acked_at_message)
        now = monotonic_ms()
        if now - self._last_progress_ms >= PROGRESS_PERIOD_MS:
            self._last_progress_ms = now
            self._publish(job, False)

    def _idle_for(self, report: StateReport) -> bool:
        """On the link's reader thread: True if :meth:`_on_report` would do
        nothing with ``report``, so it may skip the loop: no stale motion to
        cancel, and no job streaming or following the device — or one that
        is, but for which nothing that :meth:`_follow` acts on moved since
        the last report it took (:meth:`_follow_key`: the device's state,
        configuration, queue credits, segments, the acks, the job's own
        state and requests) and no progress is due. What such a report
        carries besides (elapsed time, angles) only feeds the progress,
        which the next report taken brings up to date: progress is due every
        :data:`PROGRESS_PERIOD_MS`, so a running job takes 10-25 reports a
        second (one per progress period, one at every segment, credit or
        ack that moved) rather than 100, and every change at once. It only
        looks, and never while the loop still has a report to deliver (the
        link asks only when all it posted was delivered), so ``_followed``
        is the key of the report just before this one that the loop took;
        a value the loop changes meanwhile makes the keys differ (the
        report goes to the loop) or is seen one report later."""
        if self._stale_motion:
            return False
        job = self.job
        if job is None or job.state.final or job.first_segment_id == 0:
            return True
        link = self.control.connection.link
        if link is None or monotonic_ms() - self._last_progress_ms >= PROGRESS_PERIOD_MS:
            return False
        # the sender's acks now, not at this report's frame: never older, so a
        # change is never missed (it only sends a report to the loop sooner)
        return self._follow_key(job, report, link.sender.acknowledged_through) == self._followed

    @staticmethod
    def _follow_key(job: Job, report: StateReport, acked_through: int) -> tuple:
        """Everything :meth:`_follow` decides on besides the progress."""
        return (job.job_id, job.state, job.cancel_requested, job.hold_requested, job.sent,
                report.state, report.config_crc, report.queue_credits, report.segment_id,
                report.last_completed_segment_id, acked_through)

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
        self._followed = None  # a new link's sender counts its acks from 0 again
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


    async def wait_final(self, job: Job, timeout_s: float) -> Job:
        async with asyncio.timeout(timeout_s):
            while not job.state.final:
                await asyncio.sleep(0.01)
        return job

