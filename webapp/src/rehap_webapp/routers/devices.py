"""``/api/devices``: the devices present (Zenoh liveliness), starting runs, e-stop."""

from __future__ import annotations

import time
import uuid
from typing import Any, Literal

from fastapi import APIRouter, Depends, Request, status
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select, tuple_, update
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from rehap_gateway.api.keys import validate_device_id
from rehap_gateway.api.models import TERMINAL_JOB_STATES, Cancel, Estop, StartJob

from .. import audit
from ..auth import ANY_ROLE, Principal, Require, DB
from ..control import hub_of
from ..db.models import Run
from ..errors import ApiError, refusal_error
from ..gateways import DeviceView
from ..threads import COMMANDS, ESTOP, on_worker_thread
from .patients import get_patient, patient_limits
from .routines import compile_text, get_version
from .runs import RunOut, run_out

router = APIRouter(prefix="/api/devices", tags=["devices"])
CANCEL_TIMEOUT_S = 3.0  # at least this long for the cancel that follows an unanswered start


class DeviceOut(BaseModel):
    id: str
    present: bool
    state: str | None = Field(description="the device state: boot, locked, idle, running, held, fault")
    fault: dict[str, Any] | None
    femur_deg: float | None
    tibia_deg: float | None
    job: dict[str, Any] | None = Field(description="the current or last job: job_id, state, progress, run_id")
    last_seen_s: float | None
    unknown_job: str | None = Field(default=None, description="the latest job seen on the device that no run of this "
                                    "webapp is for (started elsewhere, or a start whose answer was lost)")


class RunStart(BaseModel):
    model_config = ConfigDict(extra="forbid")
    routine_id: int
    version: int | None = Field(default=None, ge=1, description="default: the routine's latest")
    patient_id: int
    controller: Literal["paper", "rehap"] = "rehap"
    resistance_sensitivity: float = Field(default=0.5, ge=0.0, le=1.0, allow_inf_nan=False)


def _device_id(device_id: str) -> str:
    try:
        return validate_device_id(device_id)
    except ValueError as error:
        raise ApiError(422, str(error)) from None


def _run_ids(db: Session, views: list[DeviceView]) -> dict[tuple[str, str], int]:
    """(device, job) -> run id for the views' current jobs, in one query (not one per device)."""
    keys = [(v.device_id, v.job.job_id) for v in views if v.job is not None]
    if not keys:
        return {}
    rows = db.execute(select(Run.device_id, Run.job_id, Run.id).where(tuple_(Run.device_id, Run.job_id).in_(keys)))
    return {(device_id, job_id): run_id for device_id, job_id, run_id in rows}


def _out(view: DeviceView, run_ids: dict[tuple[str, str], int], unknown_jobs: dict[str, str]) -> DeviceOut:
    state, job = view.state, view.job
    job_out = None
    if job is not None:
        job_out = {"job_id": job.job_id, "state": job.state, "progress": job.progress, "elapsed_s": job.elapsed_s,
                   "total_s": job.total_s, "run_id": run_ids.get((view.device_id, job.job_id))}
    return DeviceOut(id=view.device_id, present=view.present, state=state.state if state else None,
                     fault=state.fault.model_dump() if state and state.fault else None,
                     femur_deg=state.femur.position_deg if state else None,
                     tibia_deg=state.tibia.position_deg if state else None,
                     job=job_out, last_seen_s=view.last_seen_s, unknown_job=unknown_jobs.get(view.device_id))


def _present(request: Request, device_id: str) -> DeviceView:
    view = hub_of(request).view(_device_id(device_id))
    if view is None:
        raise ApiError(404, f"no device {device_id!r} has been seen (no gateway holds rehap/{device_id}/alive)")
    return view


@router.get("", response_model=list[DeviceOut])
@on_worker_thread
def list_devices(request: Request, _who: Principal = Depends(Require(*ANY_ROLE)),
                 db: Session = DB) -> list[DeviceOut]:
    views = hub_of(request).views()
    run_ids = _run_ids(db, views)
    return [_out(v, run_ids, request.app.state.recorder.unknown_jobs) for v in views]


@router.get("/{device_id}", response_model=DeviceOut)
@on_worker_thread
def read_device(device_id: str, request: Request, _who: Principal = Depends(Require(*ANY_ROLE)),
                db: Session = DB) -> DeviceOut:
    view = _present(request, device_id)
    return _out(view, _run_ids(db, [view]), request.app.state.recorder.unknown_jobs)


@router.post("/{device_id}/runs", response_model=RunOut, status_code=status.HTTP_201_CREATED)
@COMMANDS.run
def start_run(device_id: str, body: RunStart, request: Request, who: Principal = Depends(COMMANDS.require("therapist")),
              db: Session = DB) -> RunOut:
    """Runs a routine version for a patient, with the patient's limits (the gateway compiles it again).

    The webapp names the job (``web-<uuid>``) and stores the run (``starting``) before it asks the
    gateway, so the job's records always have a run to go to. A refusal removes the run again. A start
    with no answer (timeout) or an ``internal_error`` is cancelled by its job id at once, both audited,
    and the run keeps the outcome: ``failed`` if the gateway does not run it (the cancel also forbids a
    late start), else what the job does from there (the cancel ends it)."""
    view = _present(request, device_id)
    if not view.present:
        raise ApiError(409, f"device {device_id!r} is not present now (its gateway is gone)")
    patient = get_patient(db, body.patient_id)
    version = get_version(db, body.routine_id, body.version)
    limits = patient_limits(patient)
    compiled = compile_text(version.text, limits)
    hub = hub_of(request)
    job_id = f"web-{uuid.uuid4().hex}"
    command = StartJob(routine=version.text, limits=limits, controller=body.controller, job_id=job_id,
                       patient_height_m=patient.height_m, patient_weight_kg=patient.weight_kg,
                       resistance_sensitivity=body.resistance_sensitivity, issued_by=who.name)
    run = Run(job_id=job_id, device_id=device_id, patient_id=patient.id, routine_id=version.routine_id,
              routine_version=version.version, controller=body.controller, limits=limits.model_dump(),
              state="starting", progress=0.0, planned_s=compiled.duration_s, segments_total=len(compiled.segments),
              created_by=who.name, created_s=time.time(), gaps=[])
    db.add(run)
    db.commit()
    recorder = request.app.state.recorder
    recorder.bind(device_id, job_id, run.id, run.created_s)
    audit_detail = {"routine_id": version.routine_id, "routine_version": version.version, "controller": body.controller}
    timeout_s = request.app.state.settings.command_timeout_s
    reply = hub.command(device_id, command, timeout_s=timeout_s)
    if reply.accepted:
        try:
            audit.record(db, who, "start_job", "accepted", device_id=device_id, patient_id=patient.id, run_id=run.id,
                         job_id=job_id, **audit_detail)
            db.execute(update(Run).where(Run.id == run.id, Run.state == "starting").values(state="queued"))
            db.commit()
        except SQLAlchemyError as error:  # never a run that is not on record
            db.rollback()
            hub.command(device_id, Cancel(job_id=job_id, issued_by=who.name), timeout_s=timeout_s)
            raise ApiError(503, f"the database could not record start_job ({error.__class__.__name__}); "
                                "the started run was cancelled") from None
        db.refresh(run)
        return run_out(run)
    if reply.refusal not in ("timeout", "internal_error"):  # a plain refusal: nothing started
        recorder.unbind(device_id, job_id)
        db.delete(run)
        audit.record(db, who, "start_job", "refused", device_id=device_id, patient_id=patient.id, job_id=job_id,
                     refusal=reply.refusal, reason=reply.reason, **audit_detail)
        db.commit()
        raise refusal_error(reply)
    # No answer: the gateway may be running it. Cancel it by its id at once (the cancel waits a little longer).
    audit.record(db, who, "start_job", "unanswered", device_id=device_id, patient_id=patient.id, run_id=run.id,
                 job_id=job_id, refusal=reply.refusal, reason=reply.reason, **audit_detail)
    db.commit()
    cancel = hub.command(device_id, Cancel(job_id=job_id, issued_by=who.name), timeout_s=max(timeout_s, CANCEL_TIMEOUT_S))
    audit.record(db, who, "cancel", cancel.status, device_id=device_id, patient_id=patient.id, run_id=run.id,
                 job_id=job_id, refusal=cancel.refusal, reason=cancel.reason, after="start_job unanswered")
    why = f"start_job got no answer ({reply.refusal}: {reply.reason})"
    if cancel.accepted:
        outcome = {"reason": f"{why}; cancelled at once"}
    elif cancel.refusal in ("no_job", "wrong_state"):  # it does not run it, and never will (the cancel forbids it)
        outcome = {"state": "failed", "reason": f"{why}; the gateway does not run it: never started",
                   "ended_s": time.time()}
    else:
        outcome = {"reason": f"{why}; the cancel got no answer either ({cancel.refusal}): "
                             "checked again when the device is seen again"}
    db.execute(update(Run).where(Run.id == run.id, Run.state.not_in(TERMINAL_JOB_STATES)).values(**outcome))
    db.commit()
    raise ApiError(504 if reply.refusal == "timeout" else 502,
                   f"the gateway did not answer start_job ({reply.reason}); the job was cancelled by its id "
                   f"({cancel.status}{': ' + cancel.reason if cancel.reason else ''})",
                   refusal=reply.refusal, run_id=run.id, job_id=job_id)


@router.post("/{device_id}/estop")
async def estop(device_id: str, request: Request,
                who: Principal = Depends(ESTOP.require(*ANY_ROLE))) -> dict[str, Any]:
    """Emergency stop: motors off at once. Any signed-in user may press it.

    Async, on threads of its own (authentication included): it never waits for the pool the other
    endpoints share. The command goes to the gateway first; the run is looked up and the audit written
    after."""
    device_id = _device_id(device_id)
    hub = hub_of(request)
    view = hub.view(device_id)
    job_id = view.state.job_id if view is not None and view.state is not None else None
    timeout_s = request.app.state.settings.command_timeout_s
    reply = await ESTOP.call(hub.command, device_id, Estop(issued_by=who.name), timeout_s=timeout_s)
    run_id = await ESTOP.call(_audit_estop, request, who, device_id, reply.job_id or job_id, reply)
    if not reply.accepted:
        raise refusal_error(reply)
    return {"device_id": device_id, "status": reply.status, "job_id": reply.job_id, "run_id": run_id}


def _audit_estop(request: Request, who: Principal, device_id: str, job_id: str | None, reply: Any) -> int | None:
    with request.app.state.db.sessions() as db:
        run = db.scalar(select(Run).where(Run.device_id == device_id, Run.job_id == job_id)) if job_id else None
        audit.record(db, who, "estop", reply.status, device_id=device_id, patient_id=run.patient_id if run else None,
                     run_id=run.id if run else None, job_id=reply.job_id, refusal=reply.refusal, reason=reply.reason)
        db.commit()
        return run.id if run else None
