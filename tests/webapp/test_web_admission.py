"""The admission door (admission.py): at most so many /api/ requests inside at once, the rest wait;
the stops (e-stop, hold, cancel, discomfort), WebSockets and pages outside /api/ are never counted."""

from __future__ import annotations

import asyncio

import pytest

from rehap_webapp.admission import Admission, admission_limit
from rehap_webapp.threads import ESTOP, STOPS

NEVER_COUNTED = ["/api/devices/rig-1/estop", "/api/devices/rig-1/discomfort", "/api/runs/7/hold",
                 "/api/runs/7/cancel", "/api/runs/7/discomfort", "/", "/teach/"]
COUNTED = ["/api/runs/7", "/api/runs/7/resume", "/api/devices/rig-1/runs", "/api/devices/rig-1/jog",
           "/api/runs/7/hold/x", "/api/devices/rig-1/estop/x", "/api/patients", "/api/patients/1/discomfort"]


def test_the_limit_leaves_the_uncounted_their_connections(web) -> None:
    assert admission_limit(50, 16) == 34 and admission_limit(10, 16) == 1 and admission_limit(None, 16) is None
    door = next(m for m in web.app.user_middleware if m.cls is Admission)
    assert door.kwargs["limit"] == web.app.state.db.connections - ESTOP.count - STOPS.count


@pytest.mark.parametrize("path", NEVER_COUNTED + COUNTED)
def test_with_the_door_full_only_the_counted_wait(path: str) -> None:
    async def scenario() -> bool:
        inside = asyncio.Event()
        release = asyncio.Event()

        async def app(scope, receive, send) -> None:
            if scope["path"] == "/api/busy":
                inside.set()
                await release.wait()

        door = Admission(app, limit=1)
        busy = asyncio.create_task(door({"type": "http", "path": "/api/busy"}, None, None))
        await inside.wait()  # the one place taken
        request = asyncio.create_task(door({"type": "http", "path": path}, None, None))
        await asyncio.sleep(0.05)
        answered = request.done()
        assert door.waiting == (0 if answered else 1)
        release.set()
        await asyncio.wait_for(asyncio.gather(busy, request), 5)
        return answered

    assert asyncio.run(scenario()) == (path in NEVER_COUNTED)
