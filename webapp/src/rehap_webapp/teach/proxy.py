"""The only way to the teach-mode viser server: through the webapp, signed in.

HTTP: ``GET /teach/<path>`` is fetched from ``http://127.0.0.1:<viser port>/<path>``
(viser serves its page and assets on the same port as its WebSocket).

WebSocket: viser's page connects to the URL it was loaded from, without its
query (``wss://<webapp>/teach/v/<view id>`` for a view's page,
``/teach/v/<view id>/``); the webapp accepts it after the same checks as
every cookie WebSocket (session, role, ``Origin``; the view is the caller's)
and pumps frames both ways to a ``websockets`` client connection to viser at
``/v/<view id>`` (which is how viser's side knows the client's view), with
viser's version subprotocol (``viser-v<version>``) passed through. While it
is open, the session or token behind it is checked again every
``ws_recheck_s`` and on the browser's first frame after ``RECHECK_ON_FRAME_S``:
once it is logged out, expired or revoked the socket is closed with 4401
(and a new one is refused at its handshake). Every client -> server
frame is decoded (msgpack, a ``type`` field) and the ones in
``REFUSED_CLIENT_MESSAGES`` — viser's share-tunnel request and disconnect —
are dropped and logged; so are frames that are not viser messages at all,
or that viser could not build (a missing or unknown field).
"""

from __future__ import annotations

import asyncio
import logging
from typing import Any

import httpx
import websockets
from fastapi import WebSocket, WebSocketDisconnect
from starlette.responses import Response
from websockets.asyncio.client import connect
from websockets.typing import Subprotocol

from viser._messages import Message as ViserMessage  # what viser's server builds every client frame as

from ..live import _signed_out
from .server import REFUSED_CLIENT_MESSAGES, TeachServer, upstream_path

__all__ = ["client_message_type", "proxy_http", "proxy_websocket"]

log = logging.getLogger(__name__)

MAX_CLIENT_FRAME = 4 * 1024 * 1024  # teach mode has no uploads; viser's own limit is 50 MB
MAX_SERVER_FRAME = 64 * 1024 * 1024
RECHECK_ON_FRAME_S = 1.0  # a drag sends ~60 frames a second: not a database read for each
_PASSED_HEADERS = ("content-type", "content-encoding", "content-length", "last-modified", "etag")
SECURITY_HEADERS = {
    "Cache-Control": "no-store",
    "X-Content-Type-Options": "nosniff",
    "X-Frame-Options": "SAMEORIGIN",
    "Content-Security-Policy": "frame-ancestors 'self'",
    "Referrer-Policy": "same-origin",
}


def client_message_type(frame: bytes) -> str | None:
    """The ``type`` of a viser client -> server message, or None if it is not
    one viser can build. It is built here as viser's server would build it
    (a known type with exactly its fields): one it cannot build would make
    viser drop that browser's connection."""
    try:
        return type(ViserMessage.deserialize(frame)).__name__
    except Exception:  # noqa: BLE001 - anything viser could not build is not passed on
        return None


async def proxy_http(teach: TeachServer, path: str, query: str, accept_encoding: str | None) -> Response:
    port = await asyncio.to_thread(lambda: teach.port)
    url = f"http://127.0.0.1:{port}/{path}" + (f"?{query}" if query else "")
    headers = {"Accept-Encoding": accept_encoding} if accept_encoding else {}
    async with httpx.AsyncClient(timeout=10.0, trust_env=False) as client:
        async with client.stream("GET", url, headers=headers) as upstream:
            body = b"".join([chunk async for chunk in upstream.aiter_raw()])  # as sent: gzip stays gzip
    passed = {k: v for k, v in upstream.headers.items() if k.lower() in _PASSED_HEADERS}
    return Response(body, status_code=upstream.status_code, headers={**passed, **SECURITY_HEADERS})


async def proxy_websocket(websocket: WebSocket, teach: TeachServer, view_id: str | None = None) -> None:
    """Called after the route's authentication (and its check that ``view_id`` is the
    caller's); accepts, then pumps until either side closes or the sign-in ends."""
    port = await asyncio.to_thread(lambda: teach.port)
    offered = [p.strip() for h in websocket.headers.getlist("sec-websocket-protocol") for p in h.split(",")]
    viser_protocols = [Subprotocol(p) for p in offered if p.startswith("viser-v")]
    try:
        upstream = await connect(f"ws://127.0.0.1:{port}{upstream_path(view_id)}", subprotocols=viser_protocols or None,
                                 max_size=MAX_SERVER_FRAME, compression=None, open_timeout=10, close_timeout=2,
                                 proxy=None)
    except (OSError, websockets.exceptions.WebSocketException, asyncio.TimeoutError) as exc:
        log.warning("teach mode: viser did not take the connection: %s", exc)
        await websocket.close(code=1011, reason="teach mode is not available")
        return
    await websocket.accept(subprotocol=upstream.subprotocol)
    loop = asyncio.get_running_loop()
    checked = loop.time()

    async def from_browser() -> None:
        nonlocal checked
        while True:
            message: dict[str, Any] = await websocket.receive()
            if message["type"] == "websocket.disconnect":
                return
            if loop.time() - checked >= RECHECK_ON_FRAME_S:
                checked = loop.time()
                if await _signed_out(websocket):
                    return
            frame = message.get("bytes")
            if frame is None or len(frame) > MAX_CLIENT_FRAME:
                continue  # viser speaks binary msgpack only
            kind = client_message_type(frame)
            if kind is None:
                continue
            if kind in REFUSED_CLIENT_MESSAGES:
                teach.count_refused(kind)
                continue
            await upstream.send(frame)

    async def from_viser() -> None:
        async for frame in upstream:
            if isinstance(frame, bytes):
                await websocket.send_bytes(frame)
            else:
                await websocket.send_text(frame)

    async def recheck(interval_s: float) -> None:
        nonlocal checked
        while True:
            await asyncio.sleep(interval_s)
            checked = loop.time()
            if await _signed_out(websocket):
                return

    interval_s = websocket.app.state.settings.ws_recheck_s
    tasks = [asyncio.create_task(from_browser()), asyncio.create_task(from_viser()),
             asyncio.create_task(recheck(interval_s))]
    try:
        done, pending = await asyncio.wait(tasks, return_when=asyncio.FIRST_COMPLETED)
        for task in done:
            if task.exception() is not None and not isinstance(
                    task.exception(), (websockets.exceptions.ConnectionClosed, RuntimeError, WebSocketDisconnect)):
                log.warning("teach mode: proxy side ended: %r", task.exception())
    finally:
        try:
            for task in tasks:
                task.cancel()
            await asyncio.gather(*tasks, return_exceptions=True)
            try:
                await websocket.close()
            except (RuntimeError, WebSocketDisconnect):
                pass  # already closed by the browser
            await upstream.close()
        finally:
            upstream.transport.abort()  # if we were cancelled on the way: never leave viser a half-open socket
