"""``/api/runs``: the runs, their control (hold, resume, cancel), telemetry, report and FHIR export."""

from __future__ import annotations

import csv
import io
import json
from datetime import datetime
from typing import Any, Literal

from fastapi import APIRouter, Depends, Query, Request
from fastapi.responses import JSONResponse, Response
from pydantic import BaseModel
from sqlalchemy import select
from sqlalchemy.orm import Session

from rehap_gateway.api.models import TERMINAL_JOB_STATES, Cancel, Hold, Resume

from ..auth import ANY_ROLE, Principal, Require, DB
from ..control import hub_of, send
from ..db.models import Patient, Routine, Run
from ..errors import ApiError
from ..fhir import run_bundle
from ..report import TELEMETRY_COLUMNS, telemetry_rows
from ..threads import COMMANDS, STOPS, on_worker_thread

router = APIRouter(prefix="/api/runs", tags=["runs"])


class RunOut(BaseModel):
    id: int
    job_id: str
    device_id: str
    patient_id: int
    routine_id: int
    routine_version: int
    controller: str
    limits: dict[str, Any]
    state: str
    reason: str | None
    progress: float
    planned_s: float
    segments_total: int
    created_by: str
    created_s: float
    ended_s: float | None


def run_out(run: Run) -> RunOut:
    return RunOut.model_validate(run, from_attributes=True)


def get_run(db: Session, run_id: int) -> Run:
    run = db.get(Run, run_id)
    if run is None:
        raise ApiError(404, f"no run {run_id}")
    return run


def _timestamp(text: str | None, name: str) -> float | None:
    if text is None:
        return None
    try:
        return datetime.fromisoformat(text).timestamp()
    except ValueError:
        raise ApiError(422, f"{name}: {text!r} is not an ISO 8601 date or date-time (e.g. 2026-05-01 or "
                            "2026-05-01T14:30:00+02:00)") from None


@router.get("", response_model=list[RunOut])
@on_worker_thread
def list_runs(patient_id: int | None = None, device_id: str | None = Query(default=None, max_length=64),
              since: str | None = Query(default=None, description="ISO 8601: runs started at or after"),
              until: str | None = Query(default=None, description="ISO 8601: runs started before"),
              limit: int = Query(default=100, ge=1, le=1000), offset: int = Query(default=0, ge=0),
              _who: Principal = Depends(Require(*ANY_ROLE)), db: Session = DB) -> list[RunOut]:
    query = select(Run).order_by(Run.id.desc())
    if patient_id is not None:
        query = query.where(Run.patient_id == patient_id)
    if device_id is not None:
        query = query.where(Run.device_id == device_id)
    since_s, until_s = _timestamp(since, "since"), _timestamp(until, "until")
    if since_s is not None:
        query = query.where(Run.created_s >= since_s)
    if until_s is not None:
        query = query.where(Run.created_s < until_s)
    return [run_out(r) for r in db.scalars(query.limit(limit).offset(offset))]


@router.get("/{run_id}", response_model=RunOut)
@on_worker_thread
def read_run(run_id: int, _who: Principal = Depends(Require(*ANY_ROLE)), db: Session = DB) -> RunOut:
    return run_out(get_run(db, run_id))


def _control(request: Request, db: Session, who: Principal, run_id: int, kind: Any) -> RunOut:
    """A hold / resume / cancel that names the run's job: the gateway refuses it unless that job is
    the one running, so it never reaches another patient's job."""
    run = get_run(db, run_id)
    command = kind(job_id=run.job_id)
    verb = command.command
    if run.state in TERMINAL_JOB_STATES:
        raise ApiError(409, f"run {run_id} is {run.state}: there is nothing to {verb}")
    view = hub_of(request).view(run.device_id)
    current = view.job.job_id if view is not None and view.job is not None else None
    if current is not None and current != run.job_id:
        raise ApiError(409, f"device {run.device_id} is running another job ({current}), not run {run_id}")
    send(request, db, who, run.device_id, command, patient_id=run.patient_id, run_id=run.id)
    db.refresh(run)
    return run_out(run)


@router.post("/{run_id}/hold", response_model=RunOut)
@STOPS.run
def hold(run_id: int, request: Request, who: Principal = Depends(STOPS.require("therapist")),
         db: Session = DB) -> RunOut:
    return _control(request, db, who, run_id, Hold)


@router.post("/{run_id}/resume", response_model=RunOut)
@COMMANDS.run
def resume(run_id: int, request: Request, who: Principal = Depends(COMMANDS.require("therapist")),
           db: Session = DB) -> RunOut:
    return _control(request, db, who, run_id, Resume)


@router.post("/{run_id}/cancel", response_model=RunOut)
@STOPS.run
def cancel(run_id: int, request: Request, who: Principal = Depends(STOPS.require("therapist")),
           db: Session = DB) -> RunOut:
    return _control(request, db, who, run_id, Cancel)


@router.post("/{run_id}/discomfort")
@STOPS.run
def run_discomfort(run_id: int, request: Request, who: Principal = Depends(STOPS.require(*ANY_ROLE)),
                   db: Session = DB) -> dict[str, Any]:
    """The patient's "stop, it hurts": the device backs off and holds. Any signed-in user may
    press it (a patient's discomfort must always be reportable); audited with the angles."""
    from .capture import discomfort  # here: capture imports devices, which imports this module

    run = get_run(db, run_id)
    return discomfort(request, db, who, run.device_id, run)


@router.get("/{run_id}/telemetry", response_model=None)
@on_worker_thread
def telemetry(run_id: int, format: Literal["json", "csv"] = "json",
              max_points: int | None = Query(default=None, ge=2, le=1_000_000,
                                             description="decimate to about this many rows (default: every state)"),
              _who: Principal = Depends(Require(*ANY_ROLE)), db: Session = DB) -> Any:
    """Every state report of the run (100 Hz), or every k-th with ``max_points``; JSON or CSV."""
    get_run(db, run_id)
    rows, total = telemetry_rows(db, run_id, max_points)
    if format == "csv":
        out = io.StringIO()
        writer = csv.writer(out, lineterminator="\n")
        writer.writerow(TELEMETRY_COLUMNS)
        writer.writerows(rows)
        return Response(out.getvalue(), media_type="text/csv",
                        headers={"Content-Disposition": f'attachment; filename="run-{run_id}-telemetry.csv"'})
    # rendered as it is (plain numbers and strings): FastAPI's jsonable_encoder walked every value,
    # 5.7 of 6.2 ms for a 500-point plot, seconds for a whole run
    return JSONResponse({"run_id": run_id, "total": total, "decimated": len(rows) < total,
                         "columns": list(TELEMETRY_COLUMNS), "rows": rows})


@router.get("/{run_id}/report")
@on_worker_thread
def run_report(run_id: int, request: Request, _who: Principal = Depends(Require(*ANY_ROLE)),
               db: Session = DB) -> dict[str, Any]:
    """Repetitions, range of motion reached and tracking error per link, faults, duration."""
    return request.app.state.reports.report(db, get_run(db, run_id))


@router.get("/{run_id}/fhir")
@on_worker_thread
def run_fhir(run_id: int, request: Request, _who: Principal = Depends(Require(*ANY_ROLE)),
             db: Session = DB) -> Response:
    """The run as an HL7 FHIR R4 Bundle (Patient, Device, Procedure, Observations)."""
    run = get_run(db, run_id)
    patient = db.get(Patient, run.patient_id)
    routine = db.get(Routine, run.routine_id)
    bundle = run_bundle(run, patient, request.app.state.reports.report(db, run), routine.name if routine else f"#{run.routine_id}")
    return Response(json.dumps(bundle), media_type="application/fhir+json")
