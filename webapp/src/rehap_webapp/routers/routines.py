"""``/api/routines``: routines with versions; ``POST /api/routines/check`` for unsaved text.

A save is refused unless the text compiles against the device envelope
(``rehap_routines``); a run checks it again against the patient's limits,
and the gateway once more. Every save adds a version and keeps the ones
before; a run names the version it ran.
"""

from __future__ import annotations

import time

from fastapi import APIRouter, Depends, status
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import func, select
from sqlalchemy.exc import IntegrityError
from sqlalchemy.orm import Session

from rehap_routines import ENVELOPE, CompiledRoutine, Limits, RoutineError, check

from ..auth import ANY_ROLE, Principal, Require, DB
from ..db.models import Routine, RoutineVersion, Run
from ..errors import ApiError, routine_errors
from ..threads import on_worker_thread
from .patients import get_patient, patient_limits

router = APIRouter(prefix="/api/routines", tags=["routines"])

MAX_TEXT = 1024 * 1024  # the language's own cap (LANGUAGE.md)
#: the webapp's caps on a routine, so that compiling it (here, and in the gateway within its command
#: timeout) stays far below a second: at most this many lines, and this many motion segments
MAX_LINES = 20_000
MAX_SEGMENTS = 20_000


class RoutineIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=200)
    description: str = Field(default="", max_length=5000)
    text: str = Field(max_length=MAX_TEXT)


class RoutineUpdate(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str | None = Field(default=None, min_length=1, max_length=200)
    description: str | None = Field(default=None, max_length=5000)
    text: str = Field(max_length=MAX_TEXT)


class CheckIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    text: str = Field(max_length=MAX_TEXT)
    patient_id: int | None = Field(default=None, description="check against this patient's limits (default: the envelope)")


class RoutineError_(BaseModel):
    line: int
    col: int
    message: str


class CheckOut(BaseModel):
    ok: bool
    errors: list[RoutineError_]
    segments: int
    duration_s: float
    limits: str  # what it was checked against


class VersionOut(BaseModel):
    version: int
    text: str
    created_s: float
    created_by: str
    segments: int
    duration_s: float


class RoutineOut(BaseModel):
    id: int
    name: str
    description: str
    created_s: float
    latest_version: int
    latest: VersionOut


def compile_text(text: str, limits: Limits = ENVELOPE) -> CompiledRoutine:
    """The compiled routine, or ApiError 422 with every error's line, col and message
    (also for a routine over :data:`MAX_LINES` lines or :data:`MAX_SEGMENTS` segments)."""
    _check_lines(text)
    try:
        compiled = check(text, "routine", limits)
    except RoutineError as error:
        errors = routine_errors(error)
        first = errors[0] if errors else {"line": 0, "col": 0, "message": str(error)}
        raise ApiError(422, f"the routine has {error.total} error(s); first at line {first['line']}, "
                            f"col {first['col']}: {first['message']}", errors=errors) from None
    _check_segments(compiled)
    return compiled


def _size_error(message: str) -> ApiError:
    return ApiError(422, message, errors=[{"line": 0, "col": 0, "message": message}])


def _check_lines(text: str) -> None:
    lines = text.count("\n") + 1
    if lines > MAX_LINES:
        raise _size_error(f"the routine has {lines} lines; at most {MAX_LINES} are allowed (split it into routines)")


def _check_segments(compiled: CompiledRoutine) -> None:
    if len(compiled.segments) > MAX_SEGMENTS:
        raise _size_error(f"the routine has {len(compiled.segments)} motion segments; at most {MAX_SEGMENTS} are allowed "
                          "(split it into routines)")


def _version_out(version: RoutineVersion) -> VersionOut:
    # compiled against the envelope when it was saved (migration 0004 for the older ones): never here
    return VersionOut(version=version.version, text=version.text, created_s=version.created_s,
                      created_by=version.created_by, segments=version.segments or 0,
                      duration_s=version.duration_s or 0.0)


def _out(routine: Routine, db: Session) -> RoutineOut:
    return RoutineOut(id=routine.id, name=routine.name, description=routine.description, created_s=routine.created_s,
                      latest_version=routine.latest_version, latest=_version_out(get_version(db, routine.id, None)))


def get_routine(db: Session, routine_id: int) -> Routine:
    routine = db.get(Routine, routine_id)
    if routine is None:
        raise ApiError(404, f"no routine {routine_id}")
    return routine


def get_version(db: Session, routine_id: int, version: int | None) -> RoutineVersion:
    routine = get_routine(db, routine_id)
    number = routine.latest_version if version is None else version
    found = db.scalar(select(RoutineVersion).where(RoutineVersion.routine_id == routine_id,
                                                   RoutineVersion.version == number))
    if found is None:
        raise ApiError(404, f"routine {routine_id} has no version {number} (versions 1..{routine.latest_version})")
    return found


def _name_taken(db: Session, name: str, other_than: int | None = None) -> None:
    existing = db.scalar(select(Routine).where(Routine.name == name))
    if existing is not None and existing.id != other_than:
        raise ApiError(409, f"a routine named {name!r} already exists (id {existing.id})")


@router.post("/check", response_model=CheckOut)
@on_worker_thread
def check_text(body: CheckIn, _who: Principal = Depends(Require(*ANY_ROLE)), db: Session = DB) -> CheckOut:
    """Checks unsaved text; errors are in the answer (200), not an error status."""
    limits, against = ENVELOPE, "the device envelope"
    if body.patient_id is not None:
        limits, against = patient_limits(get_patient(db, body.patient_id)), f"patient {body.patient_id}'s limits"
    try:
        compiled = compile_text(body.text, limits)
    except ApiError as error:
        return CheckOut(ok=False, errors=error.extra.get("errors", []), segments=0, duration_s=0.0, limits=against)
    return CheckOut(ok=True, errors=[], segments=len(compiled.segments), duration_s=compiled.duration_s, limits=against)


@router.get("", response_model=list[RoutineOut])
@on_worker_thread
def list_routines(_who: Principal = Depends(Require(*ANY_ROLE)), db: Session = DB) -> list[RoutineOut]:
    return [_out(r, db) for r in db.scalars(select(Routine).order_by(Routine.id))]


@router.post("", response_model=RoutineOut, status_code=status.HTTP_201_CREATED)
@on_worker_thread
def create_routine(body: RoutineIn, who: Principal = Depends(Require("therapist")),
                   db: Session = DB) -> RoutineOut:
    compiled = compile_text(body.text)
    _name_taken(db, body.name)
    now = time.time()
    routine = Routine(name=body.name, description=body.description, created_s=now, latest_version=1)
    routine.versions.append(RoutineVersion(version=1, text=body.text, created_s=now, created_by=who.name,
                                           segments=len(compiled.segments), duration_s=compiled.duration_s))
    db.add(routine)
    try:
        db.commit()
    except IntegrityError:  # a concurrent save took the name
        db.rollback()
        raise ApiError(409, f"a routine named {body.name!r} already exists") from None
    return _out(routine, db)


@router.get("/{routine_id}", response_model=RoutineOut)
@on_worker_thread
def read_routine(routine_id: int, _who: Principal = Depends(Require(*ANY_ROLE)),
                 db: Session = DB) -> RoutineOut:
    return _out(get_routine(db, routine_id), db)


@router.put("/{routine_id}", response_model=RoutineOut)
@on_worker_thread
def save_routine(routine_id: int, body: RoutineUpdate, who: Principal = Depends(Require("therapist")),
                 db: Session = DB) -> RoutineOut:
    """Saves a new version (the previous ones are kept)."""
    routine = get_routine(db, routine_id)
    compiled = compile_text(body.text)
    if body.name is not None:
        _name_taken(db, body.name, other_than=routine_id)
        routine.name = body.name
    if body.description is not None:
        routine.description = body.description
    routine.latest_version += 1
    routine.versions.append(RoutineVersion(version=routine.latest_version, text=body.text, created_s=time.time(),
                                           created_by=who.name, segments=len(compiled.segments),
                                           duration_s=compiled.duration_s))
    try:
        db.commit()
    except IntegrityError:
        db.rollback()
        raise ApiError(409, "another save of this routine happened at the same time; reload and save again") from None
    return _out(routine, db)


@router.get("/{routine_id}/versions", response_model=list[VersionOut])
@on_worker_thread
def list_versions(routine_id: int, _who: Principal = Depends(Require(*ANY_ROLE)),
                  db: Session = DB) -> list[VersionOut]:
    return [_version_out(v) for v in get_routine(db, routine_id).versions]


@router.get("/{routine_id}/versions/{version}", response_model=VersionOut)
@on_worker_thread
def read_version(routine_id: int, version: int, _who: Principal = Depends(Require(*ANY_ROLE)),
                 db: Session = DB) -> VersionOut:
    return _version_out(get_version(db, routine_id, version))


@router.delete("/{routine_id}", status_code=status.HTTP_204_NO_CONTENT)
@on_worker_thread
def delete_routine(routine_id: int, _who: Principal = Depends(Require("therapist")),
                   db: Session = DB) -> None:
    routine = get_routine(db, routine_id)
    runs = db.scalar(select(func.count()).select_from(Run).where(Run.routine_id == routine_id))
    if runs:
        raise ApiError(409, f"routine {routine_id} was run {runs} times; a routine with a history is kept")
    db.delete(routine)
    db.commit()
