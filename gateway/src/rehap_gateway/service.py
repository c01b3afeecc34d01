"""GatewayService: the device side of the gateway, as one domain interface.

The Zenoh server (``api/server.py``) calls only this:

- ``await command(request) -> CommandReply`` for every command model of
  ``api/models.py`` (start_job, hold, resume, cancel, estop, clear_fault,
  discomfort, jog, jog_keepalive, set_position): ``accepted``, or ``refused`` with a
  :data:`~api.models.RefusalCode` and a sentence saying why;
- ``subscribe(listener) -> unsubscribe``: the listener gets every device
  report as a :class:`~api.live_state.LiveState` (its JSON is exactly the
  :class:`~api.models.State`'s; ``.model()`` builds the model), every event (device
  events, state changes, connection changes, job transitions) and
  :class:`~api.models.JobProgress` (at most every 100 ms and at every job
  transition);
- ``snapshot()``: a dict of everything current, for a status view.

Underneath: ``connection.py`` (the link, reconnects, supervision),
``jobs/`` (the job runner, the device commands and the shared device
control) and ``jog.py``.
"""

from __future__ import annotations

import dataclasses

import logging
import time
from typing import Any, Callable

from rehap_routines import DEFAULT_LIMITS

from .api import models as api
from .api.live_state import LiveState
from .connection import ConnectionManager, DeviceIdentity
from .jobs import CommandRefused, DeviceCommands, DeviceControl, Job, JobRequest, JobRunner, PatientSettings, describe_rejection
from .jog import Jogger
from .protocol import (
    CommandRejected,
    Controller,
    DeviceState,
    Event,
    FaultRaised,
    HoldReached,
    PositionSet,
    ResistanceDetected,
    SegmentCompleted,
    StateReport,
)
from .protocol.messages import FEMUR_MASK, TIBIA_MASK

__all__ = ["GatewayService"]

log = logging.getLogger(__name__)

# jobs.py / jog.py refusal codes -> the API's RefusalCode
_REFUSAL = {
    "busy": "job_active",
    "job_active": "job_active",
    "device_busy": "wrong_state",
    "device_fault": "wrong_state",
    "wrong_job_state": "wrong_state",
    "wrong_state": "wrong_state",
    "unexpected_state": "device_rejected",
    "no_fault": "wrong_state",
    "no_job": "no_job",
    "not_connected": "not_connected",
    "routine_invalid": "routine_error",
    "routine_empty": "routine_error",
    "limits": "out_of_limits",
    "out_of_limits": "out_of_limits",
    "timeout": "device_rejected",
    "position_unknown": "position_unknown",
    "device_position_unknown": "position_unknown",
}


class GatewayService:
    """One device: ``await start()``, serve, ``await stop()``."""

    def __init__(self, serial_url: str, *, device_id: str = "rehap", **connection_options: Any) -> None:
        self.device_id = device_id
        self.connection = ConnectionManager(serial_url, **connection_options)
        self.control = DeviceControl(self.connection)
        self.runner = JobRunner(self.control, self._on_job)
        self.commands = DeviceCommands(self.control, self.runner)
        self.jogger = Jogger(self.control, self.runner)
        #: configure's controller and patient for capture mode (a Jog command
        #: names targets and limits, and may name the patient's height and weight)
        self.jog_patient = PatientSettings()
        self._listeners: list[Callable[[Any], Any]] = []
        self._device_state: DeviceState | None = None
        self._job_states: dict[str, str] = {}
        self._time_base_us = 0
        self._last_raw_time_us: int | None = None
        self.control.on_report(self._on_report, off_loop=self._emit_state, off_loop_gate=self._same_device_state)
        self.control.on_event(self._on_device_event)
        self.control.on_link(self._on_link)

    async def start(self) -> None:
        await self.connection.start()

    async def stop(self) -> None:
        await self.connection.stop()

    # ------------------------------------------------------------ subscribe

    def subscribe(self, listener: Callable[[Any], Any]) -> Callable[[], None]:
        self._listeners.append(listener)

        def unsubscribe() -> None:
            if listener in self._listeners:
                self._listeners.remove(listener)

        return unsubscribe

    def _emit(self, message: Any) -> None:
        message.device_id = self.device_id
        for listener in list(self._listeners):
            try:
                listener(message)
            except Exception:  # noqa: BLE001 - a subscriber's bug never reaches the device loop
                log.exception("service listener failed")

    @property
    def _job_id(self) -> str | None:
        return self.runner.job.job_id if self.runner.active else None

    # ------------------------------------------------------------ commands

    async def command(self, request: Any) -> api.CommandReply:
        name = getattr(request, "command", "unknown")
        handler = getattr(self, f"_cmd_{name}", None)
        if handler is None:
            return self._reply(api.CommandReply.refuse(request, "invalid_request", f"unknown command {name!r}"))
        try:
            fields = await handler(request) or {}
        except CommandRefused as exc:
            refusal = _REFUSAL.get(exc.code) or ("device_rejected" if exc.code.startswith("device") else "internal_error")
            reply = api.CommandReply.refuse(request, refusal, exc.reason, job_id=self._job_id)
            if exc.code in ("routine_invalid", "limits"):
                reply.detail = {"errors": exc.reason.splitlines()}
            return self._reply(reply)
        except Exception as exc:  # noqa: BLE001 - every command gets an answer
            log.exception("command %s", name)
            return self._reply(api.CommandReply.refuse(request, "internal_error", f"{type(exc).__name__}: {exc}"))
        fields.setdefault("job_id", self._job_id)
        return self._reply(api.CommandReply.accept(request, **fields))

    def _reply(self, reply: api.CommandReply) -> api.CommandReply:
        reply.device_id = self.device_id
        return reply

    async def _cmd_start_job(self, request: api.StartJob) -> dict:
        patient = PatientSettings(
            controller=Controller[request.controller.upper()], height_m=request.patient_height_m,
            weight_kg=request.patient_weight_kg, resistance_sensitivity=request.resistance_sensitivity,
        )
        job = await self.runner.start(JobRequest(request.routine, request.limits, patient, run_id=request.job_id or ""))
        return {"job_id": job.job_id, "detail": {"total_s": job.total_ms / 1000, "segments": len(job.compiled.segments)}}

    async def _cmd_hold(self, request: api.Hold) -> dict:
        job = await self.commands.hold()
        return {"job_id": job.job_id}

    async def _cmd_resume(self, request: api.Resume) -> dict:
        job = await self.commands.resume()
        return {"job_id": job.job_id}

    async def _cmd_cancel(self, request: api.Cancel) -> dict:
        job = await self.commands.cancel()
        return {"job_id": job.job_id}

    async def _cmd_estop(self, request: api.Estop) -> dict:
        job = await self.commands.estop()
        return {"job_id": job.job_id if job else None}

    async def _cmd_clear_fault(self, request: api.ClearFault) -> dict:
        await self.commands.clear_fault(request.fault_code)
        return {}

    async def _cmd_set_position(self, request: api.SetPosition) -> dict:
        report, event = await self.commands.set_position(request.femur_deg, request.tibia_deg)
        detail = {"femur_deg": report.femur_position_deg, "tibia_deg": report.tibia_position_deg,
                  "position_valid": bool(report.position_valid)}
        if event is not None:
            detail.update(femur_was_deg=event.femur_was_deg, tibia_was_deg=event.tibia_was_deg)
        return {"detail": detail}

    async def _cmd_discomfort(self, request: api.Discomfort) -> dict:
        job = await self.commands.discomfort()
        self._emit(api.DiscomfortEvent(issued_by=request.issued_by, job_id=self._job_id,
                                       message="discomfort: the device backs off and holds"))
        return {"job_id": job.job_id if job else None}

    async def _cmd_jog(self, request: api.Jog) -> dict:
        patient = self.jog_patient
        if request.patient_height_m is not None and request.patient_weight_kg is not None:
            patient = dataclasses.replace(patient, height_m=request.patient_height_m, weight_kg=request.patient_weight_kg)
        await self.jogger.jog(request.femur_deg, request.tibia_deg, request.limits, patient)
        return {"detail": self.jogger.snapshot()}

    async def _cmd_jog_keepalive(self, request: api.JogKeepalive) -> dict:
        self.jogger.keepalive()
        return {}

    # ------------------------------------------------------------ device -> subscribers

    def _device_time(self, raw_us: int) -> int:
        if self._last_raw_time_us is not None and raw_us < self._last_raw_time_us and self._last_raw_time_us - raw_us > 1 << 31:
            self._time_base_us += 1 << 32
        self._last_raw_time_us = raw_us
        return self._time_base_us + raw_us

    def _on_report(self, report: StateReport) -> None:
        state = DeviceState(report.state)
        if state != self._device_state:
            previous, self._device_state = self._device_state, state
            self._emit(api.StateChangeEvent(
                previous=None if previous is None else api.device_state_name(previous), current=api.device_state_name(state),
                device_time_us=self._device_time(report.device_time_us), job_id=self._job_id,
                message=f"device {state.name.lower()}",
            ))
        self._emit_state(report)

    def _same_device_state(self, report: StateReport) -> bool:
        """On the link's reader thread: no state change to announce, so the
        report's State can be emitted there (:meth:`_emit_state`)."""
        current = self._device_state
        return current is not None and report.state == current

    def _emit_state(self, report: StateReport) -> None:
        self._emit(LiveState(report, device_id=self.device_id, device_time_us=self._device_time(report.device_time_us),
                             job_id=self._job_id))

    def _on_device_event(self, event: Event) -> None:
        common = {"device_time_us": self._device_time(event.device_time_us), "event_index": event.event_index,
                  "job_id": self._job_id}
        if isinstance(event, FaultRaised):
            info = api.fault_info(int(event.fault_code)) or api.FaultInfo(code=0, name="none", summary="")
            self._emit(api.FaultEvent(fault=info, femur_deg=event.femur_deg, tibia_deg=event.tibia_deg,
                                      message=f"fault: {info.name}", **common))
        elif isinstance(event, ResistanceDetected):
            self._emit(api.ResistanceEvent(femur=bool(event.link_mask & FEMUR_MASK), tibia=bool(event.link_mask & TIBIA_MASK),
                                           femur_deg=event.femur_deg, tibia_deg=event.tibia_deg,
                                           message="patient resistance: backed off and held", **common))
        elif isinstance(event, HoldReached):
            self._emit(api.HoldReachedEvent(femur_deg=event.femur_deg, tibia_deg=event.tibia_deg, message="hold reached", **common))
        elif isinstance(event, SegmentCompleted):
            self._emit(api.SegmentCompletedEvent(segment_id=event.segment_id, **common))
        elif isinstance(event, PositionSet):
            self._emit(api.PositionSetEvent(
                femur_deg=event.femur_deg, tibia_deg=event.tibia_deg, femur_was_deg=event.femur_was_deg,
                tibia_was_deg=event.tibia_was_deg, **common,
                message=f"position set: femur {event.femur_deg:.2f} deg (was {event.femur_was_deg:.2f}), "
                        f"tibia {event.tibia_deg:.2f} deg (was {event.tibia_was_deg:.2f})",
            ))
        elif isinstance(event, CommandRejected):
            reason = _reject_name(event.reason)
            self._emit(api.CommandRejectedEvent(rejected_type=event.rejected_type, reason=reason, detail=event.detail,
                                                message=describe_rejection(event), **common))

    def _on_link(self, kind: str, detail: object) -> None:
        url = self.connection.url
        if kind == "connected":
            identity, new_boot = detail  # type: ignore[misc]
            assert isinstance(identity, DeviceIdentity)
            self._last_raw_time_us = None
            if new_boot:
                self._emit(api.ConnectionEvent(status="device_reset", boot_id=identity.boot_id, firmware_version=identity.firmware_version,
                                               serial_url=url, message=f"device reset (boot id 0x{identity.boot_id:08x})"))
            self._emit(api.ConnectionEvent(status="connected", boot_id=identity.boot_id, firmware_version=identity.firmware_version,
                                           serial_url=url, position_valid=identity.position_valid,
                                           message=f"connected: {identity.firmware_version}"
                                           + ("" if identity.position_valid else " (position unknown: set_position needed)")))
        elif kind == "disconnected":
            self._device_state = None
            self._emit(api.ConnectionEvent(status="lost", serial_url=url, message=f"link lost: {detail}"))

    def _on_job(self, job: Job, transition: bool) -> None:
        if transition:
            previous = self._job_states.get(job.job_id)
            if previous != job.state.value:
                self._job_states[job.job_id] = job.state.value
                self._emit(api.JobTransitionEvent(job_id=job.job_id, previous=previous, current=job.state.value,
                                                  reason=job.reason or None, message=f"job {job.state.value}" + (f": {job.reason}" if job.reason else "")))
        self._emit(api.JobProgress(
            job_id=job.job_id, state=job.state.value, progress=job.progress, elapsed_s=job.executed_ms / 1000,
            remaining_s=job.time_left_ms / 1000, total_s=job.total_ms / 1000,
            segment_id=(job.first_segment_id + job.segment_index) if job.segment_index is not None and job.first_segment_id else 0,
            segments_total=len(job.compiled.segments), reason=job.reason or None,
        ))

    # ------------------------------------------------------------ snapshot

    def snapshot(self) -> dict:
        c = self.connection
        report = self.control.report
        job = self.runner.job
        return {
            "device_id": self.device_id,
            "time_s": time.time(),
            "connection": {
                "state": c.state.value, "url": c.url, "last_error": c.last_error,
                "identity": None if c.identity is None else {
                    "boot_id": c.identity.boot_id, "firmware_version": c.identity.firmware_version,
                    "queue_capacity": c.identity.queue_capacity, "position_valid": c.identity.position_valid},
                "sessions": c.stats.sessions, "disconnects": c.stats.disconnects, "reboots_seen": c.stats.reboots_seen,
                "host_stalls": c.host_stalls,
            },
            "device": None if report is None else api.State.from_report(report, device_id=self.device_id).model_dump(),
            "job": None if job is None else job.snapshot(),
            "jog": self.jogger.snapshot(),
            "limits_default": DEFAULT_LIMITS.model_dump(),
        }


def _reject_name(reason: int) -> str:
    from .protocol import RejectReason

    try:
        return RejectReason(reason).name.lower()
    except ValueError:
        return str(reason)
