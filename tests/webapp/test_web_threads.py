"""Where endpoints run (rehap_webapp.threads): every endpoint is async for FastAPI (its answer is
checked on the event loop: one hand-off to a thread per request, not two), and the endpoints that
send a device a command answer, sign-in included, while every thread of the shared pool is taken."""

from __future__ import annotations

import inspect
import threading
import time

from fastapi.routing import APIRoute, iter_route_contexts

from rehap_webapp.auth import RequireOnOwnThreads
from rehap_webapp.threads import COMMAND_THREADS

from test_web_authorization import _requirement

# The command endpoints, with a body each can be answered for in this app (no Zenoh: 503; no run: 404).
COMMANDS = {
    ("POST", "/api/devices/{device_id}/runs"): {"routine_id": 1, "patient_id": 1},
    ("POST", "/api/runs/{run_id}/hold"): None,
    ("POST", "/api/runs/{run_id}/resume"): None,
    ("POST", "/api/runs/{run_id}/cancel"): None,
    ("POST", "/api/runs/{run_id}/discomfort"): None,
    ("POST", "/api/devices/{device_id}/jog"): {"patient_id": 1, "femur_deg": 10.0},
    ("POST", "/api/devices/{device_id}/jog/keepalive"): None,
    ("POST", "/api/devices/{device_id}/discomfort"): None,
}


def _api_routes(app):
    for context in iter_route_contexts(app.routes):
        if isinstance(context.original_route, APIRoute):
            for method in sorted(context.methods):
                yield method, context.path, context.original_route


def test_every_endpoint_is_async_for_fastapi(web) -> None:
    sync = [(m, p) for m, p, route in _api_routes(web.app) if not inspect.iscoroutinefunction(route.endpoint)]
    assert not sync, f"sync endpoints (decorate them with threads.on_worker_thread): {sync}"


def test_the_command_endpoints_check_their_sign_in_on_the_command_threads(web) -> None:
    found = {}
    for method, path, route in _api_routes(web.app):
        requirement = _requirement(route.dependant)
        if isinstance(requirement, RequireOnOwnThreads) and "estop" not in path:
            found[(method, path)] = requirement
    assert set(found) == set(COMMANDS)
    assert {r.executor._max_workers for r in found.values()} == {COMMAND_THREADS}  # one executor, not the e-stop's


def _answered_within(call, timeout_s: float):
    """call() on a thread: its answer, or None if it had none within timeout_s (it hangs: left to end)."""
    answer = []
    thread = threading.Thread(target=lambda: answer.append(call()), daemon=True)
    thread.start()
    thread.join(timeout_s)
    return answer[0] if answer else None


def test_commands_answer_while_every_thread_of_the_shared_pool_is_taken(web) -> None:
    token = web.token("therapist")  # a token is never cached: its sign-in is read on a thread each time
    auth = {"Authorization": f"Bearer {token}"}
    with web.shared_pool_taken():
        for (method, path), body in COMMANDS.items():
            url = path.replace("{device_id}", "rig-1").replace("{run_id}", "999")
            started = time.monotonic()
            reply = _answered_within(lambda: web.anon.request(method, url, headers=auth, json=body), 10.0)
            assert reply is not None, f"{method} {path} did not answer with the shared pool taken"
            assert reply.status_code in (404, 503), (path, reply.status_code, reply.text)
            assert time.monotonic() - started < 5.0
            unsigned = _answered_within(lambda: web.anon.request(method, url, json=body), 10.0)
            assert unsigned is not None and unsigned.status_code == 401
    assert web.anon.get("/api/patients", headers=auth).status_code == 200
