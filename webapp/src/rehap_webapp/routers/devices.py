"""``/api/devices``: the devices present (Zenoh liveliness), starting runs, e-stop."""

from __future__ import annotations

import time
from typing import Any, Literal

from fastapi import APIRouter, Depends, Request, status
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select
from sqlalchemy.orm import Session

from rehap_gateway.api.keys import validate_device_id
from rehap_gateway.api.models import Estop, StartJob

from ..auth import ANY_ROLE, Principal, Require, db_session
from ..control import hub_of, send
from ..db.models import Run
from ..errors import ApiError
from ..gateways import DeviceView
from .patients import get_patient, patient_limits
from .routines import compile_text, get_version
from .runs import RunOut, run_out

router = APIRouter(prefix="/api/devices", tags=["devices"])


class DeviceOut(BaseModel):
    id: str
    present: bool
    state: str | None = Field(description="the device state: boot, locked, idle, running, held, fault")
    fault: dict[str, Any] | None
    femur_deg: float | None
    tibia_deg: float | None
    job: dict[str, Any] | None = Field(description="the current or last job: job_id, state, progress, run_id")
    last_seen_s: float | None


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


def _out(view: DeviceView, db: Session) -> DeviceOut:
    state, job = view.state, view.job
    job_out = None
    if job is not None:
        run_id = db.scalar(select(Run.id).where(Run.device_id == view.device_id, Run.job_id == job.job_id))
        job_out = {"job_id": job.job_id, "state": job.state, "progress": job.progress, "elapsed_s": job.elapsed_s,
                   "total_s": job.total_s, "run_id": run_id}
    return DeviceOut(id=view.device_id, present=view.present, state=state.state if state else None,
                     fault=state.fault.model_dump() if state and state.fault else None,
                     femur_deg=state.femur.position_deg if state else None,
                     tibia_deg=state.tibia.position_deg if state else None,
                     job=job_out, last_seen_s=view.last_seen_s)


def _present(request: Request, device_id: str) -> DeviceView:
    view = hub_of(request).view(_device_id(device_id))
    if view is None:
        raise ApiError(404, f"no device {device_id!r} has been seen (no gateway holds rehap/{device_id}/alive)")
    return view


@router.get("", response_model=list[DeviceOut])
def list_devices(request: Request, _who: Principal = Depends(Require(*ANY_ROLE)),
                 db: Session = Depends(db_session)) -> list[DeviceOut]:
    return [_out(v, db) for v in hub_of(request).views()]


@router.get("/{device_id}", response_model=DeviceOut)
def read_device(device_id: str, request: Request, _who: Principal = Depends(Require(*ANY_ROLE)),
                db: Session = Depends(db_session)) -> DeviceOut:
    return _out(_present(request, device_id), db)


@router.post("/{device_id}/runs", response_model=RunOut, status_code=status.HTTP_201_CREATED)
def start_run(device_id: str, body: RunStart, request: Request, who: Principal = Depends(Require("therapist")),
              db: Session = Depends(db_session)) -> RunOut:
    """Runs a routine version for a patient, with the patient's limits (the gateway compiles it again)."""
    view = _present(request, device_id)
    if not view.present:
        raise ApiError(409, f"device {device_id!r} is not present now (its gateway is gone)")
    patient = get_patient(db, body.patient_id)
    version = get_version(db, body.routine_id, body.version)
    limits = patient_limits(patient)
    compiled = compile_text(version.text, limits)
    command = StartJob(routine=version.text, limits=limits, controller=body.controller,
                       patient_height_m=patient.height_m, patient_weight_kg=patient.weight_kg,
                       resistance_sensitivity=body.resistance_sensitivity)

    def add_run(reply: Any) -> Run:
        if not reply.job_id:
            raise ApiError(502, "the gateway accepted the run but named no job")
        run = Run(job_id=reply.job_id, device_id=device_id, patient_id=patient.id, routine_id=version.routine_id,
                  routine_version=version.version, controller=body.controller, limits=limits.model_dump(),
                  state="queued", progress=0.0, planned_s=compiled.duration_s, segments_total=len(compiled.segments),
                  created_by=who.name, created_s=time.time(), gaps=[])
        db.add(run)
        return run

    recorder = request.app.state.recorder
    recorder.expect(device_id)  # the job's first records may come before the run row is committed
    try:
        reply = send(request, db, who, device_id, command, patient_id=patient.id, on_accepted=add_run,
                     routine_id=version.routine_id, routine_version=version.version, controller=body.controller)
    except BaseException:
        recorder.forget(device_id)
        raise
    run = db.scalar(select(Run).where(Run.device_id == device_id, Run.job_id == reply.job_id))
    recorder.bind(device_id, run.job_id, run.id)
    return run_out(run)


@router.post("/{device_id}/estop")
def estop(device_id: str, request: Request, who: Principal = Depends(Require(*ANY_ROLE)),
          db: Session = Depends(db_session)) -> dict[str, Any]:
    """Emergency stop: motors off at once. Any signed-in user may press it."""
    device_id = _device_id(device_id)
    run = None
    view = hub_of(request).view(device_id)
    if view is not None and view.state is not None and view.state.job_id:
        run = db.scalar(select(Run).where(Run.device_id == device_id, Run.job_id == view.state.job_id))
    run_id = run.id if run else None
    reply = send(request, db, who, device_id, Estop(), run_id=run_id, patient_id=run.patient_id if run else None)
    return {"device_id": device_id, "status": reply.status, "job_id": reply.job_id, "run_id": run_id}
