"""The device-control commands: hold, resume, cancel, e-stop, discomfort,
clear_fault and set_position.

Each checks that it makes sense now (the job's state, the device's state)
and refuses with a reason (:class:`CommandRefused`) where it does not;
otherwise it sends the realtime command and waits for its outcome
(:meth:`DeviceControl.command`). The ones that act on a job mark it
(``hold_requested``, ``cancel_requested``) so that the runner, which follows
the device's reports, names the transition that follows. None of them ever
starts motion: resume only continues a held job the person asked to hold or
the device held, and ``set_position`` applies only to a LOCKED device.
"""

from __future__ import annotations

from ..protocol import (
    Cancel,
    ClearFault,
    DeviceState,
    Discomfort,
    Estop,
    Event,
    Hold,
    PositionSet,
    Resume,
    SetPosition,
    StateReport,
    describe_fault,
    fault_name,
)
from .checks import check_envelope
from .control import DeviceControl
from .model import CommandRefused, Job, JobState
from .runner import JobRunner

__all__ = ["DeviceCommands", "SETTLE_TIMEOUT_S"]

SETTLE_TIMEOUT_S = 3.0  # a cancel's smooth stop (0.5 s ramp) and then IDLE


class DeviceCommands:
    """The commands for the device behind ``control`` and the job ``runner`` runs on it."""

    def __init__(self, control: DeviceControl, runner: JobRunner) -> None:
        self.control = control
        self.runner = runner
        #: the latest ``position_set`` event and how many were seen
        self.last_position_set: PositionSet | None = None
        self._positions_set = 0
        control.on_event(self._on_event)

    def _on_event(self, event: Event) -> None:
        if isinstance(event, PositionSet):
            self.last_position_set = event
            self._positions_set += 1

    def _require_job(self, *states: JobState) -> Job:
        job = self.runner.job
        if job is None or job.state.final:
            raise CommandRefused("no_job", "no job is running")
        if job.state not in states:
            raise CommandRefused("wrong_job_state", f"job {job.job_id} is {job.state.value}")
        return job

    def require_job_id(self, job_id: str | None, *, cancel: bool = False) -> None:
        """A hold, resume or cancel that names its job acts on that job only:
        refused (``no_job`` with no job running, ``wrong_state`` with another
        one) unless ``job_id`` is the job running now. None: no check. A
        refused ``cancel`` also forbids the id: a start_job that comes after
        it (one whose reply the caller gave up on) is refused."""
        if job_id is None:
            return
        job = self.runner.job if self.runner.active else None
        if cancel and (job is None or job.job_id != job_id):
            self.runner.forbid(job_id)
        if job is None:
            raise CommandRefused("no_job", f"job {job_id} is not running: no job is running")
        if job.job_id != job_id:
            raise CommandRefused("wrong_state", f"job {job_id} is not running: the device runs job {job.job_id}")

    # ------------------------------------------------------------ a job's commands

    async def hold(self) -> Job:
        job = self.runner.job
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
        job = self.runner.job if self.runner.active else None
        if job is not None and job.state in (JobState.RUNNING, JobState.HELD):
            job.hold_requested = "patient discomfort"
        self.control.submit(Discomfort())
        return job

    async def resume(self) -> Job:
        job = self.runner.job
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
            return job  # not streaming yet: the runner ends it as cancelled before any motion
        await self.control.command(Cancel(), lambda r: r.state in (DeviceState.IDLE, DeviceState.FAULT),
                                   timeout_s=SETTLE_TIMEOUT_S, settle=True)
        return job

    async def estop(self) -> Job | None:
        """Motors off at once. Accepted in every state while connected."""
        job = self.runner.job if self.runner.active else None
        if job is not None:
            job.hold_requested = "emergency stop"
        await self.control.command(Estop(), lambda r: r.state == DeviceState.FAULT)
        return job

    # ------------------------------------------------------------ the device's

    async def clear_fault(self, fault_code: int | None = None) -> StateReport:
        """Clears the latched fault (only if it is ``fault_code``, when given):
        the device goes LOCKED. It never restores a lost position."""
        report = await self.control.current_report()
        if report.state != DeviceState.FAULT:
            raise CommandRefused("no_fault", f"the device is {DeviceState(report.state).name}: no fault to clear")
        if fault_code is not None and fault_code != report.fault_code:
            raise CommandRefused("wrong_state", f"the latched fault is {report.fault_code} "
                                 f"({describe_fault(report.fault_code).name}), not {fault_code}")
        return await self.control.command(ClearFault(fault_code=report.fault_code),
                                          lambda r: r.state == DeviceState.LOCKED)

    async def set_position(self, femur_deg: float, tibia_deg: float) -> tuple[StateReport, PositionSet | None]:
        """Re-references the joint angles: the therapist confirmed the leg is
        at these angles now (device/FAULTS.md, "Position"). Only with no job
        or jog, inside the hard envelope, and with the device LOCKED (motors
        off: after a fault was cleared, or a reset). Returns the report that
        shows the position valid and the device's ``position_set`` event
        (the angles before and after) if it was seen."""
        runner = self.runner
        if runner.active:
            raise CommandRefused("job_active", f"job {runner.job.job_id} is {runner.job.state.value}: "
                                 "the position is set only with no job")
        if self.control.owner is not None:
            raise CommandRefused("job_active", f"the device is in use by the {self.control.owner}")
        problems = check_envelope(femur_deg, tibia_deg)
        if problems:
            raise CommandRefused("out_of_limits", "; ".join(problems))
        report = await self.control.current_report()
        state = DeviceState(report.state)
        if state == DeviceState.FAULT:
            raise CommandRefused("device_fault", f"the device has a latched fault ({fault_name(report.fault_code)}): "
                                 "clear it first; the position is set with the device LOCKED")
        if state != DeviceState.LOCKED:
            raise CommandRefused("wrong_state", f"the device is {state.name}: the position is set only while it is "
                                 "LOCKED with the motors off (after a fault is cleared, or a reset)")
        seen_before = self._positions_set
        report = await self.control.command(SetPosition(femur_deg=femur_deg, tibia_deg=tibia_deg),
                                            lambda r: bool(r.position_valid))
        event = self.last_position_set if self._positions_set > seen_before else None
        return report, event
