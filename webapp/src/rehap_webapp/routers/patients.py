"""``/api/patients``: height, weight, side, notes, per-link range and speed limits.

Limits must lie inside the device envelope (``rehap_routines.limits``) and
keep the leg's gravity torque inside the actuators' (``capacity.py``); a
patient who does not fit is refused with the reason. Link lengths are
computed from height (femur 0.245 H, tibia 0.285 H, clamped to 0.3–0.5 m).
"""

from __future__ import annotations

import time
from typing import Literal

from fastapi import APIRouter, Depends, status
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select
from sqlalchemy.orm import Session

from rehap_routines.limits import DEFAULT_LIMITS, Limits

from ..auth import ANY_ROLE, Principal, Require, DB
from ..capacity import assess
from ..db.models import Patient, Run
from ..errors import ApiError
from ..threads import on_worker_thread

router = APIRouter(prefix="/api/patients", tags=["patients"])


class PatientIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=200)
    identifier: str | None = Field(default=None, max_length=100, description="the clinic's record number")
    height_m: float = Field(gt=0.5, lt=2.5, allow_inf_nan=False)
    weight_kg: float = Field(gt=10.0, lt=300.0, allow_inf_nan=False)
    side: Literal["left", "right"]
    notes: str = Field(default="", max_length=20_000)
    limits: Limits = Field(default=DEFAULT_LIMITS, description="range of motion and speed per link (inside the envelope)")


class PatientOut(PatientIn):
    id: int
    created_s: float
    updated_s: float
    link_lengths_m: dict[str, float]
    peak_gravity_torque_nm: dict[str, float]
    capacity_nm: dict[str, float]
    warnings: list[str]


def patient_limits(patient: Patient) -> Limits:
    return Limits.model_validate(patient.limits)


def out(patient: Patient) -> PatientOut:
    limits = patient_limits(patient)
    capacity = assess(patient.height_m, patient.weight_kg, limits)
    return PatientOut(id=patient.id, name=patient.name, identifier=patient.identifier, height_m=patient.height_m,
                      weight_kg=patient.weight_kg, side=patient.side, notes=patient.notes,  # type: ignore[arg-type]
                      limits=limits, created_s=patient.created_s, updated_s=patient.updated_s, **capacity.as_dict())


def _checked(body: PatientIn) -> None:
    capacity = assess(body.height_m, body.weight_kg, body.limits)
    if not capacity.ok:
        raise ApiError(422, "the device cannot move this patient's leg within these limits: " + "; ".join(capacity.problems),
                       problems=capacity.problems, **capacity.as_dict())


def get_patient(db: Session, patient_id: int) -> Patient:
    patient = db.get(Patient, patient_id)
    if patient is None:
        raise ApiError(404, f"no patient {patient_id}")
    return patient


@router.get("", response_model=list[PatientOut])
@on_worker_thread
def list_patients(_who: Principal = Depends(Require(*ANY_ROLE)), db: Session = DB) -> list[PatientOut]:
    return [out(p) for p in db.scalars(select(Patient).order_by(Patient.id))]


@router.post("", response_model=PatientOut, status_code=status.HTTP_201_CREATED)
@on_worker_thread
def create_patient(body: PatientIn, _who: Principal = Depends(Require("therapist")),
                   db: Session = DB) -> PatientOut:
    _checked(body)
    now = time.time()
    patient = Patient(name=body.name, identifier=body.identifier, height_m=body.height_m, weight_kg=body.weight_kg,
                      side=body.side, notes=body.notes, limits=body.limits.model_dump(), created_s=now, updated_s=now)
    db.add(patient)
    db.commit()
    return out(patient)


@router.get("/{patient_id}", response_model=PatientOut)
@on_worker_thread
def read_patient(patient_id: int, _who: Principal = Depends(Require(*ANY_ROLE)),
                 db: Session = DB) -> PatientOut:
    return out(get_patient(db, patient_id))


@router.put("/{patient_id}", response_model=PatientOut)
@on_worker_thread
def update_patient(patient_id: int, body: PatientIn, _who: Principal = Depends(Require("therapist")),
                   db: Session = DB) -> PatientOut:
    patient = get_patient(db, patient_id)
    _checked(body)
    for field in ("name", "identifier", "height_m", "weight_kg", "side", "notes"):
        setattr(patient, field, getattr(body, field))
    patient.limits = body.limits.model_dump()
    patient.updated_s = time.time()
    db.commit()
    return out(patient)


@router.delete("/{patient_id}", status_code=status.HTTP_204_NO_CONTENT)
@on_worker_thread
def delete_patient(patient_id: int, _who: Principal = Depends(Require("therapist")),
                   db: Session = DB) -> None:
    patient = get_patient(db, patient_id)
    runs = db.scalar(select(func.count()).select_from(Run).where(Run.patient_id == patient_id))
    if runs:
        raise ApiError(409, f"patient {patient_id} has {runs} recorded runs; a patient with a history is kept")
    db.delete(patient)
    db.commit()
