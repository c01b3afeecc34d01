"""Teach mode: ``/api/teach/*`` for the console, ``/teach/`` (viser, proxied).

Everything here is the therapist's: teach mode writes routine lines, and an
observer or admin is refused (403), HTTP and WebSocket alike. The viser view
is one scene per webapp process (the last ``POST /api/teach/session`` wins).
See webapp/README.md, "Teach mode".
"""

from __future__ import annotations

import asyncio
from typing import Any, Callable

from fastapi import APIRouter, Depends, Query, Request, WebSocket, status
from fastapi.responses import RedirectResponse, Response
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy.orm import Session

from rehap_routines import Pose

from ..auth import Principal, Require, db_session
from ..capacity import link_lengths
from ..errors import ApiError
from ..teach import TeachPatient, TeachServer
from ..teach.proxy import proxy_http, proxy_websocket
from .patients import get_patient, patient_limits

router = APIRouter(tags=["teach"])
THERAPIST = Require("therapist")
MAX_ROUTINE_CHARS = 1024 * 1024


def device_pose_reader(hub: Any) -> Callable[[str], Pose | None] | None:
    """The measured pose of a device from the hub's latest state (read-only), for the view."""
    if hub is None:
        return None

    def read(device_id: str) -> Pose | None:
        view = hub.view(device_id)
        state = view.state if view is not None and view.present else None
        return Pose(state.femur.position_deg, state.tibia.position_deg) if state is not None else None

    return read


def _teach(request: Request | WebSocket) -> TeachServer:
    return request.app.state.teach


class PoseIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    femur_deg: float = Field(allow_inf_nan=False)
    tibia_deg: float = Field(allow_inf_nan=False)


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    patient_id: int
    routine_text: str = Field(default="", max_length=MAX_ROUTINE_CHARS)
    start: PoseIn | None = Field(default=None, description="where the routine starts (default 0, 0)")
    device_id: str | None = Field(default=None, max_length=200, description="show this device's measured pose beside")


class RoutineIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    routine_text: str = Field(max_length=MAX_ROUTINE_CHARS)


class ReplayIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    routine_text: str | None = Field(default=None, max_length=MAX_ROUTINE_CHARS)
    speed: float = Field(default=1.0, ge=0.1, le=20.0)


# ---------------------------------------------------------------------- the console's API


@router.post("/api/teach/session")
async def open_session(body: SessionIn, request: Request, who: Principal = Depends(THERAPIST),
                       db: Session = Depends(db_session)) -> dict[str, Any]:
    """Selects the patient for the view (link lengths, limits) and loads the editor's routine."""
    patient = get_patient(db, body.patient_id)
    lengths = link_lengths(patient.height_m)
    chosen = TeachPatient(patient.id, patient.name, lengths["femur"], lengths["tibia"], patient_limits(patient))
    start = Pose(body.start.femur_deg, body.start.tibia_deg) if body.start else None
    return await _in_thread(lambda: _teach(request).load(chosen, body.routine_text, start=start,
                                                         device_id=body.device_id, owner=who.name))


@router.get("/api/teach/session")
async def read_session(request: Request, _who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    return await _in_thread(_teach(request).state)


@router.post("/api/teach/routine")
async def load_routine(body: RoutineIn, request: Request, _who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """The editor's text changed: replays use it, and the next line starts where it ends."""
    teach = _teach(request)
    await _in_thread(lambda: teach.set_routine(body.routine_text))
    return teach.state()


@router.post("/api/teach/pose")
async def set_pose(body: PoseIn, request: Request, _who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """Moves the virtual leg, clamped to the patient's range (what dragging the rings does)."""
    pose = await _in_thread(lambda: _teach(request).set_pose(body.femur_deg, body.tibia_deg))
    clamped = (pose.femur_deg, pose.tibia_deg) != (body.femur_deg, body.tibia_deg)
    return {"pose": {"femur_deg": pose.femur_deg, "tibia_deg": pose.tibia_deg}, "clamped": clamped}


@router.post("/api/teach/add", status_code=status.HTTP_201_CREATED)
async def add_position(request: Request, _who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """Appends the leg's position as a ``t`` line (what "Add position" does); 409 if it cannot."""
    try:
        line = await _in_thread(_teach(request).add_position)
    except ValueError as exc:
        raise ApiError(409, str(exc)) from None
    return {"seq": line.seq, "session": line.session, "text": line.text, "duration_s": line.duration_s,
            "femur_deg": line.femur_deg, "tibia_deg": line.tibia_deg, "at_s": line.at_s}


@router.get("/api/teach/lines")
async def lines(request: Request, after: int = Query(default=0, ge=0),
                wait_s: float = Query(default=0.0, ge=0.0, le=25.0),
                _who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """The ``t`` lines taught after ``after`` (a ``seq``); with ``wait_s``, waits that long for one."""
    teach = _teach(request)
    found = await teach.wait_lines(after, wait_s) if wait_s > 0 else teach.lines_after(after)
    return {"session": teach.session, "lines": found,
            "last_seq": found[-1]["seq"] if found else after}


@router.post("/api/teach/replay")
async def replay(body: ReplayIn, request: Request, _who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """Plays the routine on the virtual leg (rehap_routines' trajectory) at ``speed`` times real time."""
    try:
        return await _in_thread(lambda: _teach(request).start_replay(body.speed, body.routine_text))
    except ValueError as exc:
        raise ApiError(422, str(exc), errors=_teach(request).routine_errors) from None


@router.post("/api/teach/replay/stop")
async def stop_replay(request: Request, _who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    teach = _teach(request)
    await _in_thread(teach.stop_replay)
    return teach.state()


# ---------------------------------------------------------------------- viser, through the proxy


@router.get("/teach", include_in_schema=False)
def teach_root(_who: Principal = Depends(THERAPIST)) -> Response:
    return RedirectResponse("/teach/", status_code=status.HTTP_307_TEMPORARY_REDIRECT)


@router.get("/teach/{path:path}", include_in_schema=False)
async def teach_page(path: str, request: Request, _who: Principal = Depends(THERAPIST)) -> Response:
    return await proxy_http(_teach(request), path, request.url.query, request.headers.get("accept-encoding"))


@router.websocket("/teach")
async def teach_socket(websocket: WebSocket, _who: Principal = Depends(THERAPIST)) -> None:
    await proxy_websocket(websocket, _teach(websocket))


@router.websocket("/teach/")
async def teach_socket_slash(websocket: WebSocket, _who: Principal = Depends(THERAPIST)) -> None:
    await proxy_websocket(websocket, _teach(websocket))


async def _in_thread(call: Callable[[], Any]) -> Any:
    """Teach calls may start viser (seconds) and take its lock: not on the event loop."""
    return await asyncio.to_thread(call)
