"""Teach mode: ``/api/teach/*`` for the console, ``/teach/`` (viser, proxied).

Everything here is the therapist's: teach mode writes routine lines, and an
observer or admin is refused (403), HTTP and WebSocket alike. Each
``POST /api/teach/session`` opens a teach view (or reloads one of the
caller's, given its ``view``) with its own leg, lines and replay; the other
calls name it (``view``), and only the user who opened it reaches it (404
otherwise). Its viser page is ``/teach/v/<view>/``.
See webapp/README.md, "Teach mode".
"""

from __future__ import annotations

import asyncio
from dataclasses import asdict
from typing import Annotated, Any, Callable

from fastapi import APIRouter, Depends, Query, Request, WebSocket, WebSocketException, status
from fastapi.responses import RedirectResponse, Response
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy.orm import Session

from rehap_routines import Pose

from ..auth import Principal, Require, DB
from ..capacity import link_lengths
from ..errors import ApiError
from ..teach import TeachPatient, TeachServer, TeachView
from ..teach.proxy import proxy_http, proxy_websocket
from ..threads import on_worker_thread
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


def _view(request: Request | WebSocket, who: Principal, view_id: str) -> TeachView:
    try:
        return _teach(request).view(who.name, view_id)
    except LookupError as exc:
        raise ApiError(404, str(exc)) from None


VIEW_ID = dict(min_length=8, max_length=64, pattern=r"^[A-Za-z0-9_-]+$",
               description="the teach view (from POST /api/teach/session)")
ViewId = Annotated[str, Field(**VIEW_ID)]


class PoseIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    femur_deg: float = Field(allow_inf_nan=False)
    tibia_deg: float = Field(allow_inf_nan=False)


class ViewPoseIn(PoseIn):
    view: ViewId


class ViewIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    view: ViewId


class SessionIn(BaseModel):
    model_config = ConfigDict(extra="forbid")
    patient_id: int
    routine_text: str = Field(default="", max_length=MAX_ROUTINE_CHARS)
    start: PoseIn | None = Field(default=None, description="where the routine starts (default 0, 0)")
    device_id: str | None = Field(default=None, max_length=200, description="show this device's measured pose beside")
    view: ViewId | None = Field(default=None, description="reload this view of yours (default: a new view)")


TAUGHT_THROUGH = Field(default=None, ge=0, le=2**63 - 1,
                       description="the seq of the newest taught line the text has (from /api/teach/lines): "
                                   "a text older than a taught line does not move where the next one starts")


class RoutineIn(ViewIn):
    routine_text: str = Field(max_length=MAX_ROUTINE_CHARS)
    taught_through: int | None = TAUGHT_THROUGH


class ReplayIn(ViewIn):
    routine_text: str | None = Field(default=None, max_length=MAX_ROUTINE_CHARS)
    taught_through: int | None = TAUGHT_THROUGH
    speed: float = Field(default=1.0, ge=0.1, le=20.0)


# ---------------------------------------------------------------------- the console's API


@router.post("/api/teach/session")
async def open_session(body: SessionIn, request: Request, who: Principal = Depends(THERAPIST),
                       db: Session = DB) -> dict[str, Any]:
    """Opens a teach view for a patient (link lengths, limits) with the editor's routine."""

    def chosen_patient() -> TeachPatient:  # on a thread: a pool checkout or a query must not hold the event loop
        patient = get_patient(db, body.patient_id)
        lengths = link_lengths(patient.height_m)
        return TeachPatient(patient.id, patient.name, lengths["femur"], lengths["tibia"], patient_limits(patient))

    chosen = await _in_thread(chosen_patient)
    start = Pose(body.start.femur_deg, body.start.tibia_deg) if body.start else None
    try:
        view = await _in_thread(lambda: _teach(request).open_view(
            who.name, chosen, body.routine_text, start=start, device_id=body.device_id, view_id=body.view))
    except LookupError as exc:
        raise ApiError(404, str(exc)) from None
    return view.state()


@router.get("/api/teach/session")
async def read_session(request: Request, view: str = Query(**VIEW_ID), who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    return _view(request, who, view).state()


@router.post("/api/teach/routine")
async def load_routine(body: RoutineIn, request: Request, who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """The editor's text changed: replays use it, and the next line starts where it ends."""
    view = _view(request, who, body.view)
    await _in_thread(lambda: view.set_routine(body.routine_text, body.taught_through))
    return view.state()


@router.post("/api/teach/pose")
async def set_pose(body: ViewPoseIn, request: Request, who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """Moves the virtual leg, clamped to the patient's range (what dragging the rings does)."""
    view = _view(request, who, body.view)
    pose = await _in_thread(lambda: view.set_pose(body.femur_deg, body.tibia_deg))
    clamped = (pose.femur_deg, pose.tibia_deg) != (body.femur_deg, body.tibia_deg)
    return {"pose": {"femur_deg": pose.femur_deg, "tibia_deg": pose.tibia_deg}, "clamped": clamped}


@router.post("/api/teach/add", status_code=status.HTTP_201_CREATED)
async def add_position(body: ViewIn, request: Request, who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """Appends the leg's position as a ``t`` line (what "Add position" and Enter do); 409 if it cannot."""
    view = _view(request, who, body.view)
    try:
        line = await _in_thread(view.add_position)
    except ValueError as exc:
        raise ApiError(409, str(exc)) from None
    return asdict(line)


@router.get("/api/teach/lines")
async def lines(request: Request, view: str = Query(**VIEW_ID), after: int = Query(default=0, ge=0),
                wait_s: float = Query(default=0.0, ge=0.0, le=25.0),
                who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """The ``t`` lines taught after ``after`` (a ``seq``); with ``wait_s``, waits that long for one."""
    found_view = _view(request, who, view)
    found = await found_view.wait_lines(after, wait_s) if wait_s > 0 else found_view.lines_after(after)
    return {"view": found_view.id, "session": found_view.session, "lines": found, "closed": found_view.closed,
            "last_seq": found[-1]["seq"] if found else after}


@router.post("/api/teach/replay")
async def replay(body: ReplayIn, request: Request, who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    """Plays the routine on the virtual leg (rehap_routines' trajectory) at ``speed`` times real time."""
    view = _view(request, who, body.view)
    try:
        await _in_thread(lambda: view.start_replay(body.speed, body.routine_text, body.taught_through))
    except ValueError as exc:
        raise ApiError(422, str(exc), errors=view.routine_errors) from None
    return view.state()


@router.post("/api/teach/replay/stop")
async def stop_replay(body: ViewIn, request: Request, who: Principal = Depends(THERAPIST)) -> dict[str, Any]:
    view = _view(request, who, body.view)
    await _in_thread(view.stop_replay)
    return view.state()


# ---------------------------------------------------------------------- viser, through the proxy


def _ws_view(websocket: WebSocket, who: Principal, view_id: str) -> str:
    try:
        return _teach(websocket).view(who.name, view_id).id
    except LookupError as exc:
        raise WebSocketException(code=4404, reason=str(exc)[:120]) from None


@router.get("/teach", include_in_schema=False)
@on_worker_thread
def teach_root(_who: Principal = Depends(THERAPIST)) -> Response:
    return RedirectResponse("/teach/", status_code=status.HTTP_307_TEMPORARY_REDIRECT)


@router.get("/teach/v/{view_id}", include_in_schema=False)
@on_worker_thread
def teach_view_root(view_id: str, _who: Principal = Depends(THERAPIST)) -> Response:
    return RedirectResponse(f"/teach/v/{view_id}/", status_code=status.HTTP_307_TEMPORARY_REDIRECT)


@router.get("/teach/v/{view_id}/{path:path}", include_in_schema=False)
async def teach_view_page(view_id: str, path: str, request: Request, who: Principal = Depends(THERAPIST)) -> Response:
    _view(request, who, view_id)
    return await proxy_http(_teach(request), path, request.url.query, request.headers.get("accept-encoding"))


@router.get("/teach/{path:path}", include_in_schema=False)
async def teach_page(path: str, request: Request, _who: Principal = Depends(THERAPIST)) -> Response:
    return await proxy_http(_teach(request), path, request.url.query, request.headers.get("accept-encoding"))


@router.websocket("/teach/v/{view_id}")
async def teach_view_socket(websocket: WebSocket, view_id: str, who: Principal = Depends(THERAPIST)) -> None:
    await proxy_websocket(websocket, _teach(websocket), _ws_view(websocket, who, view_id))


@router.websocket("/teach")
async def teach_socket(websocket: WebSocket, _who: Principal = Depends(THERAPIST)) -> None:
    await proxy_websocket(websocket, _teach(websocket))


@router.websocket("/teach/")
async def teach_socket_slash(websocket: WebSocket, _who: Principal = Depends(THERAPIST)) -> None:
    await proxy_websocket(websocket, _teach(websocket))


async def _in_thread(call: Callable[[], Any]) -> Any:
    """Teach calls may start viser (seconds) and take its lock: not on the event loop."""
    return await asyncio.to_thread(call)
