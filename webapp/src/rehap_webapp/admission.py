"""At most so many API requests inside the app at once; the rest wait at the door.

Why: a sync endpoint checks out a pool connection and keeps it, through its
database session, until FastAPI closes that session, which is after the
response is validated, and that validation runs on the same worker threads
as the endpoints. Under load every worker can then be waiting for a pool
connection while every connection is held by a request waiting for a worker
to validate its response: nothing moves until pool timeouts (30 s) break the
cycle. At 20 devices at 100 Hz every REST call hung for minutes, the
e-stop's sign-in check included (bench/scale, docs/SCALE.md).

Fewer requests admitted than the pool has connections breaks the cycle: a
connection is always free or held by a thread that is running, so a worker
that waits for one gets it. (Since threads.py the answers are checked on the
event loop, so that cycle no longer forms; the door still keeps the stops'
connections free of HTTP requests, and a burst from queuing for connections.)
The wait here is an ``asyncio.Semaphore`` (no thread, no connection); WebSockets (no response to validate), pages outside
``/api/`` and the stops (the e-stop, hold, cancel and discomfort: threads of
their own, and they must never queue behind anything) are not counted.
"""

from __future__ import annotations

import asyncio
import re
from typing import Any

__all__ = ["Admission", "admission_limit"]

# The stops: the e-stop, and hold, cancel and discomfort (threads.STOPS); each on threads of its own
_NOT_COUNTED = re.compile(r"^/api/devices/[^/]+/(estop|discomfort)$|^/api/runs/[^/]+/(hold|cancel|discomfort)$")


def admission_limit(connections: int | None, reserved: int) -> int | None:
    """Requests to admit for a pool of ``connections`` (None: no pool, no
    limit), leaving ``reserved`` to those not counted (the e-stop's threads)."""
    return None if connections is None else max(1, connections - reserved)


class Admission:
    def __init__(self, app: Any, limit: int | None) -> None:
        self.app = app
        self.limit = limit
        self._door: asyncio.Semaphore | None = None  # made in the server's loop, on first use
        self.waiting = 0  # requests at the door now (for tests and a look at a busy server)

    async def __call__(self, scope: dict, receive: Any, send: Any) -> None:
        path = scope.get("path", "")
        if self.limit is None or scope["type"] != "http" or not path.startswith("/api/") or _NOT_COUNTED.match(path):
            await self.app(scope, receive, send)
            return
        if self._door is None:
            self._door = asyncio.Semaphore(self.limit)
        self.waiting += 1
        try:
            await self._door.acquire()
        finally:
            self.waiting -= 1
        try:
            await self.app(scope, receive, send)
        finally:
            self._door.release()
