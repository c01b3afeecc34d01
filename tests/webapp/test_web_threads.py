"""Where endpoints run (rehap_webapp.threads): every endpoint is async for FastAPI (its answer is
checked on the event loop: one hand-off to a thread per request, not two); the command endpoints run,
sign-in included, on the command threads and the stops (hold, cancel, discomfort) on theirs, so each
answers while every thread of the shared pool is taken, and a stop while every command thread is."""

from __future__ import annotations

import inspect
import threading
import time
from concurrent.futures import ThreadPoolExecutor
from types import SimpleNamespace

from fastapi.routing import APIRoute, iter_route_contexts

from rehap_gateway.api.models import CommandReply
from rehap_webapp import threads
from rehap_webapp.auth import RequireOnOwnThreads

from test_web_authorization import _requirement

# The command endpoints, on which threads, with a body each can be answered for here.
COMMANDS = {
    ("POST", "/api/devices/{device_id}/runs"): ("rehap-command", {"routine_id": 1, "patient_id": 1}),
    ("POST", "/api/runs/{run_id}/resume"): ("rehap-command", None),
    ("POST", "/api/devices/{device_id}/jog"): ("rehap-command", {"patient_id": 1, "femur_deg": 10.0}),
    ("POST", "/api/devices/{device_id}/jog/keepalive"): ("rehap-command", None),
    ("POST", "/api/runs/{run_id}/hold"): ("rehap-stop", None),
    ("POST", "/api/runs/{run_id}/cancel"): ("rehap-stop", None),
    ("POST", "/api/runs/{run_id}/discomfort"): ("rehap-stop", None),
    ("POST", "/api/devices/{device_id}/discomfort"): ("rehap-stop", None),
}


def _api_routes(app):
    for context in iter_route_contexts(app.routes):
        if isinstance(context.original_route, APIRoute):
            for method in sorted(context.methods):
                yield method, context.path, context.original_route


def test_every_endpoint_is_async_for_fastapi(web) -> None:
    sync = [(m, p) for m, p, route in _api_routes(web.app) if not inspect.iscoroutinefunction(route.endpoint)]
    assert not sync, f"sync endpoints (decorate them with threads.on_worker_thread): {sync}"


def test_the_command_endpoints_check_their_sign_in_on_their_threads(web) -> None:
    pools = {"rehap-command": threads.COMMANDS.executor, "rehap-stop": threads.STOPS.executor}
    found = {}
    for method, path, route in _api_routes(web.app):
        requirement = _requirement(route.dependant)
        if isinstance(requirement, RequireOnOwnThreads):
            found[(method, path)] = requirement.executor
    assert found == {**{key: pools[name] for key, (name, _) in COMMANDS.items()},
                     ("POST", "/api/devices/{device_id}/estop"): threads.ESTOP.executor}


class _Hub:
    """A hub whose device is present and whose gateway answers every command, noting on which thread."""

    connected = True

    def __init__(self) -> None:
        self.threads: list[str] = []
        self.timeouts: dict[str, float] = {}

    def view(self, device_id):
        return SimpleNamespace(device_id=device_id, present=True, state=None, job=None)

    def command(self, device_id, command, timeout_s):
        self.threads.append(threading.current_thread().name)
        self.timeouts[command.command] = timeout_s
        return CommandReply(device_id=device_id, command=command.command, status="accepted", job_id="job-1")

    def close(self) -> None:  # the app closes its hub as it stops
        pass


def _answer(call, timeout_s: float):
    """call() on a thread: its answer (what it raised, raised here), or None if it had none in timeout_s."""
    outcome: list = []

    def attempt() -> None:
        try:
            outcome.append((True, call()))
        except BaseException as error:  # noqa: BLE001 - handed to the test's thread
            outcome.append((False, error))

    thread = threading.Thread(target=attempt, daemon=True)
    thread.start()
    thread.join(timeout_s)
    if not outcome:
        return None
    ok, value = outcome[0]
    if not ok:
        raise value
    return value


def _url(path: str, run_id: int) -> str:
    return path.replace("{device_id}", "rig-1").replace("{run_id}", str(run_id))


def _started_run(web, patient_id: int, routine_id: int) -> int:
    """A run stored as the start would (no Zenoh in this app), for hold / resume / cancel / discomfort."""
    from rehap_webapp.db.models import Run

    with web.app.state.db.sessions() as session:
        run = Run(job_id="job-1", device_id="rig-1", patient_id=patient_id, routine_id=routine_id, routine_version=1,
                  controller="paper", limits={}, state="running", progress=0.0, planned_s=2.0, segments_total=1,
                  created_by="t", created_s=time.time(), gaps=[])
        session.add(run)
        session.commit()
        return run.id


def test_commands_run_on_their_threads_and_answer_while_the_shared_pool_is_taken(web, patient_id, routine_id,
                                                                                  monkeypatch) -> None:
    run_id = _started_run(web, patient_id, routine_id)
    hub = _Hub()
    monkeypatch.setattr(web.app.state, "hub", hub)
    token = web.token("therapist")  # a token is never cached: its sign-in is read on a thread each time
    auth = {"Authorization": f"Bearer {token}"}
    with web.shared_pool_taken():
        for (method, path), (pool, body) in COMMANDS.items():
            if body is not None and "patient_id" in body:
                body = {**body, "patient_id": patient_id, **({"routine_id": routine_id} if "routine_id" in body else {})}
            hub.threads.clear()
            reply = _answer(lambda: web.anon.request(method, _url(path, run_id), headers=auth, json=body), 10.0)
            assert reply is not None, f"{method} {path} did not answer with the shared pool taken"
            assert reply.status_code < 300, (path, reply.status_code, reply.text)
            assert hub.threads and all(name.startswith(pool) for name in hub.threads), (path, hub.threads)
            unsigned = _answer(lambda: web.anon.request(method, _url(path, run_id), json=body), 10.0)
            assert unsigned is not None and unsigned.status_code == 401
    assert web.anon.get("/api/patients", headers=auth).status_code == 200
    assert hub.timeouts["jog_keepalive"] <= 0.5  # never held longer than the gateway's dead-man


def test_a_stop_answers_while_every_command_thread_waits_for_its_gateway(web, patient_id, routine_id,
                                                                         monkeypatch) -> None:
    run_id = _started_run(web, patient_id, routine_id)
    monkeypatch.setattr(web.app.state, "hub", _Hub())
    monkeypatch.setattr(threads.COMMANDS, "executor", ThreadPoolExecutor(max_workers=1))
    gate = threading.Event()
    threads.COMMANDS.executor.submit(gate.wait, 30)  # the command threads all taken (by one slow gateway)
    try:
        therapist = web.client("therapist")
        for path in ("/api/runs/{run_id}/hold", "/api/runs/{run_id}/discomfort", "/api/devices/{device_id}/discomfort",
                     "/api/runs/{run_id}/cancel"):
            reply = _answer(lambda: therapist.post(_url(path, run_id)), 10.0)
            assert reply is not None and reply.status_code < 300, path
        resumed: list = []
        resuming = threading.Thread(target=lambda: resumed.append(therapist.post(_url("/api/runs/{run_id}/resume",
                                                                                     run_id))))
        resuming.start()
        resuming.join(1.0)
        assert not resumed  # a command waits for a command thread
    finally:
        gate.set()
    resuming.join(10.0)
    assert resumed and resumed[0].status_code < 300  # and gets one once it is free
    threads.COMMANDS.executor.shutdown(wait=True)
