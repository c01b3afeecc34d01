"""Capture mode and the patient's "discomfort" button, for the console.

- ``POST /api/devices/{id}/jog {patient_id, femur_deg?, tibia_deg?}`` (therapist,
  audited): move the real leg towards these targets through the gateway's
  ``jog``, rate-limited to the patient's limits, which the gateway enforces.
- ``POST /api/devices/{id}/jog/keepalive`` (therapist): the dead-man. The
  console sends one every 150 ms only while a slider is held; without a jog
  or a keep-alive for 500 ms the gateway holds the leg. Keep-alives move
  nothing and are not audited (a refused one is).
- ``POST /api/devices/{id}/discomfort`` (any signed-in user, like e-stop):
  the device backs off and holds; audited with the angles of the latest state.
- ``GET /api/patients/{id}/discomfort``: the patient's discomfort reports with
  their angles, to set the next session's limits from.
- ``POST /api/capture/line {patient_id, from, to}``: the ``t`` line that moves
  from one captured pose to the next as fast as the patient's speed limits
  allow (rounded up to a tenth of a second, at least 1 s), checked by the
  routines package from ``from``.
"""

from __future__ import annotations

import math
from typing import Any

from fastapi import APIRouter, Depends, Request
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import select
from sqlalchemy.orm import Session

from rehap_gateway.api.models import Discomfort, Jog, JogKeepalive
from rehap_routines import ENVELOPE, Pose, RoutineError, check
from rehap_routines.trajectory import shortest_duration

from .. import audit
from ..auth import ANY_ROLE, Principal, Require, DB
from ..control import hub_of, send
from ..db.models import AuditEntry, Run
from ..errors import ApiError, refusal_error, routine_errors
from ..threads import COMMANDS, STOPS, on_worker_thread
from .devices import _device_id
from .patients import get_patient, patient_limits

router = APIRouter(tags=["capture"])

KEEPALIVE_MS = 150  # what the console sends while a slider is held; the gateway's dead-man is 500 ms
KEEPALIVE_TIMEOUT_S = 0.5  # an answer later than the dead-man keeps nothing alive: the thread is not held longer


class JogIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    patient_id: int = Field(description="the patient on the device: the jog is limited to their range and speed")
    femur_deg: float | None = Field(default=None, allow_inf_nan=False)
    tibia_deg: float | None = Field(default=None, allow_inf_nan=False)


class PoseIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    femur_deg: float = Field(allow_inf_nan=False)
    tibia_deg: float = Field(allow_inf_nan=False)


class LineIn(BaseModel):
    model_config = ConfigDict(extra="forbid", populate_by_name=True)
    patient_id: int | None = None
    start: PoseIn = Field(alias="from")
    to: PoseIn


def latest_angles(request: Request, device_id: str) -> dict[str, float | None]:
    view = hub_of(request).view(device_id)
    state = view.state if view is not None else None
    return {"femur_deg": state.femur.position_deg if state else None,
            "tibia_deg": state.tibia.position_deg if state else None}


def discomfort(request: Request, db: Session, who: Principal, device_id: str, run: Run | None) -> dict[str, Any]:
    """Relays ``discomfort``; the audit entry carries the angles the leg was at."""
    angles = latest_angles(request, device_id)
    if run is None:
        view = hub_of(request).view(device_id)
        job_id = view.state.job_id if view is not None and view.state is not None else None
        if job_id:
            run = db.scalar(select(Run).where(Run.device_id == device_id, Run.job_id == job_id))
    reply = send(request, db, who, device_id, Discomfort(), run_id=run.id if run else None,
                 patient_id=run.patient_id if run else None, **angles)
    return {"device_id": device_id, "status": reply.status, "job_id": reply.job_id,
            "run_id": run.id if run else None, **angles}


@router.post("/api/devices/{device_id}/jog")
@COMMANDS.run
def jog(device_id: str, body: JogIn, request: Request, who: Principal = Depends(COMMANDS.require("therapist")),
        db: Session = DB) -> dict[str, Any]:
    """Moves towards the targets (absent = keep that link); starts a jog if none runs."""
    device_id = _device_id(device_id)
    if body.femur_deg is None and body.tibia_deg is None:
        raise ApiError(422, "a jog needs femur_deg, tibia_deg or both")
    patient = get_patient(db, body.patient_id)
    command = Jog(femur_deg=body.femur_deg, tibia_deg=body.tibia_deg, limits=patient_limits(patient),
                  patient_height_m=patient.height_m, patient_weight_kg=patient.weight_kg)
    reply = send(request, db, who, device_id, command, patient_id=patient.id,
                 femur_deg=body.femur_deg, tibia_deg=body.tibia_deg)
    return {"device_id": device_id, "status": reply.status, "keepalive_ms": KEEPALIVE_MS}


@router.post("/api/devices/{device_id}/jog/keepalive")
@COMMANDS.run
def jog_keepalive(device_id: str, request: Request, who: Principal = Depends(COMMANDS.require("therapist")),
                  db: Session = DB) -> dict[str, Any]:
    device_id = _device_id(device_id)
    command = JogKeepalive(issued_by=who.name)
    reply = hub_of(request).command(device_id, command,
                                    timeout_s=min(request.app.state.settings.command_timeout_s, KEEPALIVE_TIMEOUT_S))
    if not reply.accepted:
        audit.record(db, who, command.command, reply.status, device_id=device_id, refusal=reply.refusal,
                     reason=reply.reason)
        db.commit()
        raise refusal_error(reply)
    return {"device_id": device_id, "status": reply.status}


@router.post("/api/devices/{device_id}/discomfort")
@STOPS.run
def device_discomfort(device_id: str, request: Request, who: Principal = Depends(STOPS.require(*ANY_ROLE)),
                      db: Session = DB) -> dict[str, Any]:
    """The patient's stop: the device backs off and holds. Any signed-in user may press it."""
    return discomfort(request, db, who, _device_id(device_id), None)


@router.get("/api/patients/{patient_id}/discomfort")
@on_worker_thread
def patient_discomfort(patient_id: int, _who: Principal = Depends(Require(*ANY_ROLE)),
                       db: Session = DB) -> list[dict[str, Any]]:
    """Every discomfort reported during this patient's runs, newest first, with the angles."""
    get_patient(db, patient_id)
    entries = db.scalars(select(AuditEntry).where(AuditEntry.action == "discomfort",
                                                  AuditEntry.patient_id == patient_id).order_by(AuditEntry.id.desc()))
    return [{"at_s": e.at_s, "by": e.actor, "device_id": e.device_id, "run_id": e.run_id, "outcome": e.outcome,
             "femur_deg": e.detail.get("femur_deg"), "tibia_deg": e.detail.get("tibia_deg")} for e in entries]


@router.post("/api/capture/line")
@on_worker_thread
def capture_line(body: LineIn, _who: Principal = Depends(Require(*ANY_ROLE)),
                 db: Session = DB) -> dict[str, Any]:
    """The ``t`` line to the captured pose, as fast as the patient's speed limits allow."""
    limits = patient_limits(get_patient(db, body.patient_id)) if body.patient_id is not None else ENVELOPE
    femur, tibia = round(body.to.femur_deg, 1), round(body.to.tibia_deg, 1)
    shortest = max(shortest_duration(femur - body.start.femur_deg, limits.femur.max_speed_deg_s),
                   shortest_duration(tibia - body.start.tibia_deg, limits.tibia.max_speed_deg_s))
    duration = max(1.0, math.ceil(shortest * 10 - 1e-9) / 10)
    line = f"t{duration:g}a{femur:g}b{tibia:g}"
    try:  # the language's own rules, from where the previous line left the leg
        check(line + "\n", "capture", limits, Pose(body.start.femur_deg, body.start.tibia_deg))
    except RoutineError as error:
        raise ApiError(422, f"{line} does not check: {routine_errors(error)[0]['message']}",
                       errors=routine_errors(error)) from None
    return {"line": line, "duration_s": duration, "femur_deg": femur, "tibia_deg": tibia}
