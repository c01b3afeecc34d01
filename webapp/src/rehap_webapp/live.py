"""``/api/live``: a WebSocket pushing device state, job progress and events.

    ws://127.0.0.1:8080/api/live?devices=rig-1&state_hz=10

Authenticated like the rest: the session cookie (then the ``Origin`` must be
this site's, or one of ``allowed_origins``) or ``Authorization: Bearer``.
Messages are JSON: first ``{"topic": "hello", "state_hz", "devices"}``, then
the gateway's records as published (``topic`` ``state`` / ``job`` /
``event``, gateway/README.md) and ``{"topic": "presence", "device_id",
"present"}``. State and job progress are throttled to ``state_hz`` per
device (the latest wins; a job's change of state is sent at once); events
are never dropped unless the client falls more than 1000 behind. The client
may send ``{"state_hz": 5}`` or ``{"devices": ["rig-1"]}`` at any time; a
message it cannot read is answered with ``{"topic": "error"}``, and a binary
frame (1003) or a text frame over ``MAX_MESSAGE_CHARS`` (1009) closes the socket.

The hub keeps the newest state and job record per device, set from Zenoh's
threads without waking the event loop; each client's beat sends those newer
than what it last sent, as the gateway published them (no re-serialising).
Only what is sent at once (events, a job's change of state, presence)
crosses into the event loop (``call_soon_threadsafe``), a few per run.
"""

from __future__ import annotations

import asyncio
import json
import logging
import time
from typing import Any

from fastapi import APIRouter, Depends, Query, WebSocket, WebSocketDisconnect

from .auth import ANY_ROLE, Principal, Require, authenticate
from .records import GatewayRecord

__all__ = ["LiveHub", "router"]

log = logging.getLogger(__name__)
router = APIRouter(tags=["live"])
MAX_QUEUED = 1000
MAX_MESSAGE_CHARS = 64 * 1024  # a settings message is tens of bytes; a long device list fits
UNSUPPORTED_DATA, MESSAGE_TOO_BIG = 1003, 1009  # RFC 6455 close codes


class _Client:
    def __init__(self, hub: "LiveHub", websocket: WebSocket, devices: set[str] | None, state_hz: float) -> None:
        self.hub = hub
        self.websocket = websocket
        self.devices = devices
        self.state_hz = state_hz
        #: (device, topic) -> the state / job record last sent (or current when the client came: not sent)
        self.sent: dict[tuple[str, str], GatewayRecord] = hub.latest.copy()
        self.queue: asyncio.Queue[str] = asyncio.Queue(MAX_QUEUED)
        self.dropped = 0

    def offer(self, device_id: str, item: GatewayRecord | dict[str, Any]) -> None:
        """On the event loop: a message to send at once."""
        if self.devices is not None and device_id not in self.devices:
            return
        if isinstance(item, dict):  # presence
            self._put(json.dumps({"topic": "presence", "device_id": device_id, "present": item["presence"]}))
            return
        if item.topic == "job":  # a change of state: its progress is not sent again on the beat
            self.sent[(device_id, "job")] = item
        self._put(item.payload)

    def _put(self, message: str) -> None:
        if self.queue.full():
            self.queue.get_nowait()
            self.dropped += 1
        self.queue.put_nowait(message)

    async def send_loop(self) -> None:
        next_due = time.monotonic()
        while True:
            wait = max(0.0, next_due - time.monotonic())
            try:
                message = await asyncio.wait_for(self.queue.get(), timeout=wait)
                await self.websocket.send_text(message)
            except asyncio.TimeoutError:
                pass
            now = time.monotonic()
            if now >= next_due:
                for key, record in self.hub.latest.copy().items():  # copy(): Zenoh's threads add devices
                    if self.sent.get(key) is not record and (self.devices is None or key[0] in self.devices):
                        self.sent[key] = record
                        await self.websocket.send_text(record.payload)
                # on a fixed beat from the last due time, so sending takes no
                # share of the rate; a client more than a period behind
                # starts a new beat instead of getting a burst
                period = 1.0 / self.state_hz
                next_due = next_due + period if now - next_due < period else now + period


class LiveHub:
    """The clients connected now and the newest state and job per device, fed from Zenoh's threads."""

    def __init__(self) -> None:
        self.loop: asyncio.AbstractEventLoop | None = None
        self.clients: set[_Client] = set()
        self.latest: dict[tuple[str, str], GatewayRecord] = {}  # (device, "state" | "job") -> newest
        self._jobs: dict[str, tuple[str | None, str | None]] = {}  # device -> (job id, state) last seen

    def attach(self, loop: asyncio.AbstractEventLoop) -> None:
        self.loop = loop

    def publish(self, device_id: str, item: GatewayRecord | dict[str, Any]) -> None:
        """From any thread: a record, or ``{"presence": bool}``."""
        if not isinstance(item, dict):
            topic = item.topic
            if topic == "state":
                self.latest[(device_id, topic)] = item
                return
            if topic == "job":
                self.latest[(device_id, topic)] = item
                job = (item.job_id, item.state)
                if self._jobs.get(device_id) == job:
                    return  # progress: the beat sends the newest
                self._jobs[device_id] = job
        loop = self.loop
        if loop is not None and self.clients and not loop.is_closed():
            loop.call_soon_threadsafe(self._fan_out, device_id, item)

    def _fan_out(self, device_id: str, item: GatewayRecord | dict[str, Any]) -> None:
        for client in list(self.clients):
            client.offer(device_id, item)


SIGNED_OUT = 4401  # the close code once the session or token behind a socket no longer holds


def _still_signed_in(websocket: WebSocket) -> bool:
    """The socket's credentials (cookie or Bearer token, as at the handshake) hold now: not logged
    out, expired, revoked or disabled (a worker thread: it reads the database)."""
    with websocket.app.state.db.sessions() as db:
        return authenticate(websocket, db) is not None


async def _signed_out(websocket: WebSocket) -> bool:
    """True (and the socket closed with 4401) if its session or token no longer holds."""
    if await asyncio.to_thread(_still_signed_in, websocket):
        return False
    try:
        await websocket.close(code=SIGNED_OUT, reason="signed out: the session or token has ended")
    except RuntimeError:  # already closed
        pass
    return True


async def _recheck(websocket: WebSocket, interval_s: float) -> None:
    while True:
        await asyncio.sleep(interval_s)
        if await _signed_out(websocket):
            return


def _parse_devices(text: str | None) -> set[str] | None:
    return {d.strip() for d in text.split(",") if d.strip()} if text else None


@router.websocket("/api/live")
async def live(websocket: WebSocket, devices: str | None = Query(default=None, max_length=2000),
               state_hz: float = Query(default=2.0, gt=0, le=100),
               _who: Principal = Depends(Require(*ANY_ROLE))) -> None:
    settings = websocket.app.state.settings
    hub: LiveHub = websocket.app.state.live
    await websocket.accept()
    client = _Client(hub, websocket, _parse_devices(devices), min(state_hz, settings.ws_max_state_hz))
    hub.clients.add(client)
    sender = asyncio.create_task(client.send_loop())
    checker = asyncio.create_task(_recheck(websocket, settings.ws_recheck_s))  # logout, expiry, revoke: 4401
    try:
        await websocket.send_text(json.dumps({"topic": "hello", "state_hz": client.state_hz,
                                              "devices": sorted(client.devices) if client.devices else None}))
        while True:
            message = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                break
            text = message.get("text")
            if text is None:
                await websocket.close(code=UNSUPPORTED_DATA, reason="this socket takes JSON text messages only")
                break
            if len(text) > MAX_MESSAGE_CHARS:
                await websocket.close(code=MESSAGE_TOO_BIG, reason=f"a message is at most {MAX_MESSAGE_CHARS} characters")
                break
            if await _signed_out(websocket):
                break
            try:
                request = json.loads(text)
                if not isinstance(request, dict):
                    raise ValueError('expected a JSON object such as {"state_hz": 5}')
                if "state_hz" in request:
                    rate = float(request["state_hz"])
                    if not 0 < rate <= 100:
                        raise ValueError("state_hz must be above 0 and at most 100")
                    client.state_hz = min(rate, settings.ws_max_state_hz)
                if "devices" in request:
                    devices = request["devices"]
                    if devices is not None and not (isinstance(devices, list) and all(isinstance(d, str) for d in devices)):
                        raise ValueError("devices must be a list of device ids or null")
                    client.devices = set(devices) if devices else None
                client._put(json.dumps({"topic": "settings", "state_hz": client.state_hz,
                                        "devices": sorted(client.devices) if client.devices else None}))
            except (ValueError, TypeError, AttributeError, RecursionError) as error:  # RecursionError: [[[[…
                client._put(json.dumps({"topic": "error", "detail": f"not understood: {error}"}))
    except WebSocketDisconnect:
        pass
    except RuntimeError:  # the checker closed it while this waited
        if not checker.done():
            raise
    finally:
        hub.clients.discard(client)
        sender.cancel()
        checker.cancel()
