"""Every API answer says how long the webapp took for it: ``Server-Timing: app;dur=MS``.

Measured from the request's arrival at the app (before the admission door)
to the start of its response, so a client, a proxy or bench/scale can tell
the webapp's own time from what was spent before it and on the way back
(the client's loop, the host's scheduler, the network). The standard
header (W3C Server Timing), shown by browsers' developer tools. Outermost
middleware: ``/api/`` HTTP requests only.
"""

from __future__ import annotations

import time
from typing import Any

__all__ = ["ServerTiming", "server_time_ms"]


def server_time_ms(header: str | None) -> float | None:
    """The ``app`` duration of a ``Server-Timing`` header, or None."""
    for metric in (header or "").split(","):
        name, _, params = metric.strip().partition(";")
        if name.strip() == "app":
            for param in params.split(";"):
                key, _, value = param.strip().partition("=")
                if key == "dur":
                    try:
                        return float(value)
                    except ValueError:
                        return None
    return None


class ServerTiming:
    def __init__(self, app: Any) -> None:
        self.app = app

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        if scope["type"] != "http" or not scope.get("path", "").startswith("/api/"):
            await self.app(scope, receive, send)
            return
        arrived = time.perf_counter()

        async def timed_send(message: dict) -> None:
            if message["type"] == "http.response.start":
                took_ms = (time.perf_counter() - arrived) * 1000
                message = {**message, "headers": [*message.get("headers", ()), (b"server-timing", f"app;dur={took_ms:.1f}".encode())]}
            await send(message)

        await self.app(scope, receive, timed_send)
