"""What must hold whatever the load and the input: ids beyond 64 bits are a
422 on every route (derived from the route table), request bodies are capped
before parsing, routine reads never compile, routine size is capped, the
e-stop answers while the shared thread pool is exhausted, and a WebSocket
stops once its session or token has ended (4401).
"""

from __future__ import annotations

import re
import time
import typing

import pytest
from fastapi.routing import APIRoute, iter_route_contexts
from fastapi.testclient import TestClient
from pydantic import BaseModel
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

import rehap_webapp.routers.routines as routines_router
from rehap_webapp.db.models import AuditEntry

from conftest import PASSWORDS, SHORT_ROUTINE, make_web
from test_web_authorization import _requirement

HUGE = 2**63


def _is_int(annotation) -> bool:
    if annotation is int:
        return True
    return any(arg is int for arg in typing.get_args(annotation))


def _sample(model: type[BaseModel]) -> dict:
    """A payload for ``model``: every int field HUGE, the other required fields something plausible."""
    payload: dict = {}
    for name, field in model.model_fields.items():
        annotation = field.annotation
        args = [a for a in typing.get_args(annotation) if a is not type(None)] or [annotation]
        kind = args[0]
        if _is_int(annotation):
            payload[name] = HUGE
        elif not field.is_required():
            continue
        elif typing.get_origin(kind) is typing.Literal:
            payload[name] = typing.get_args(kind)[0]
        elif kind is str:
            payload[name] = "x"
        elif kind is float:
            payload[name] = 1.0
        elif kind is bool:
            payload[name] = False
        elif isinstance(kind, type) and issubclass(kind, BaseModel):
            payload[name] = _sample(kind)
        else:
            payload[name] = []
    return payload


def _id_routes(app):
    """(method, path, route) of every route with an int parameter in its path, query or body."""
    for context in iter_route_contexts(app.routes):
        route = context.original_route
        if not isinstance(route, APIRoute):
            continue
        dependant = route.dependant
        body = [p for p in dependant.body_params if isinstance(p.field_info.annotation, type)
                and issubclass(p.field_info.annotation, BaseModel)]
        ints = [p for p in dependant.path_params + dependant.query_params if _is_int(p.field_info.annotation)]
        if ints or any(_is_int(f.annotation) for p in body for f in p.field_info.annotation.model_fields.values()):
            for method in sorted(context.methods):
                yield method, context.path, route


def test_ids_beyond_64_bits_are_422_on_every_route_never_500(web) -> None:
    checked = []
    for method, path, route in _id_routes(web.app):
        requirement = _requirement(route.dependant)
        role = "therapist" if requirement is None or "therapist" in requirement.roles else sorted(requirement.roles)[0]
        client = web.client(role)
        client_no_raise = TestClient(web.app, base_url="https://testserver", raise_server_exceptions=False,
                                     cookies=client.cookies, headers=client.headers)
        dependant = route.dependant
        url = path
        for param in dependant.path_params:
            url = url.replace("{" + param.name + "}", str(HUGE) if _is_int(param.field_info.annotation) else "1")
        query = {p.name: HUGE for p in dependant.query_params if _is_int(p.field_info.annotation)}
        body = None
        for param in dependant.body_params:
            if isinstance(param.field_info.annotation, type) and issubclass(param.field_info.annotation, BaseModel):
                body = _sample(param.field_info.annotation)
        reply = client_no_raise.request(method, url, params=query, json=body if method != "GET" else None)
        assert reply.status_code != 500, (method, url, query, body, reply.text)
        if any(name.endswith("id") for name in query) or re.search(r"\{[a-z_]*id\}", path):
            assert reply.status_code in (404, 422, 503), (method, url, reply.status_code, reply.text)
        checked.append((method, path))
    assert ("GET", "/api/runs/{run_id}") in checked and ("PUT", "/api/routines/{routine_id}") in checked
    assert ("POST", "/api/devices/{device_id}/runs") in checked  # body ids
    assert ("GET", "/api/routines/{routine_id}/versions/{version}") in checked


def test_a_request_body_over_the_limit_is_413_before_parsing_signed_in_or_not(web) -> None:
    big = b'{"username": "' + b"x" * (3 * 1024 * 1024) + b'"}'
    reply = web.anon.post("/api/auth/login", content=big, headers={"content-type": "application/json"})
    assert reply.status_code == 413 and "larger than" in reply.json()["detail"]

    def chunks():  # no Content-Length: counted as it comes
        for _ in range(40):
            yield b"x" * (128 * 1024)

    reply = web.anon.post("/api/auth/login", content=chunks(), headers={"content-type": "application/json"})
    assert reply.status_code == 413
    assert web.client("therapist").post("/api/routines", content=big,
                                        headers={"content-type": "application/json"}).status_code == 413
    assert web.anon.post("/api/auth/login", json={"username": "therapist",
                                                  "password": PASSWORDS["therapist"]}).status_code == 200


def test_routine_reads_never_compile_and_the_size_is_capped(web, therapist, monkeypatch) -> None:
    created = therapist.post("/api/routines", json={"name": "r", "text": SHORT_ROUTINE}).json()
    assert created["latest"]["segments"] == 4 and created["latest"]["duration_s"] == 3.5

    def no_compiling(*args, **kwargs):
        raise AssertionError("a read compiled a routine")

    monkeypatch.setattr(routines_router, "check", no_compiling)
    for url in ("/api/routines", f"/api/routines/{created['id']}", f"/api/routines/{created['id']}/versions",
                f"/api/routines/{created['id']}/versions/1"):
        reply = therapist.get(url)
        assert reply.status_code == 200, (url, reply.text)
    assert therapist.get("/api/routines").json()[0]["latest"]["duration_s"] == 3.5
    monkeypatch.undo()
    too_long = "t1a1b1\n" * (routines_router.MAX_LINES + 1)
    refused = therapist.post("/api/routines", json={"name": "long", "text": too_long})
    assert refused.status_code == 422 and "at most 20000" in refused.json()["detail"]
    checked = therapist.post("/api/routines/check", json={"text": too_long}).json()
    assert not checked["ok"] and "at most 20000" in checked["errors"][0]["message"]


def test_e_stop_answers_while_every_thread_of_the_shared_pool_is_taken(web) -> None:
    token = web.token("observer")
    auth = {"Authorization": f"Bearer {token}"}
    with web.shared_pool_taken():
        started = time.monotonic()
        reply = web.anon.post("/api/devices/rig-1/estop", headers=auth)
        # no Zenoh in this app: the e-stop still authenticates and answers, off the exhausted pool
        assert reply.status_code == 503 and "Zenoh" in reply.json()["detail"]
        assert time.monotonic() - started < 2.0
        assert web.anon.post("/api/devices/rig-1/estop").status_code == 401  # still authenticated
    assert web.anon.get("/api/patients", headers=auth).status_code == 200


def test_a_websocket_is_closed_4401_after_logout_and_after_its_token_is_revoked(tmp_path) -> None:
    w = make_web(tmp_path / "ws", zenoh=None, ws_recheck_s=0.2)
    try:
        observer = w.client("observer")
        cookie = {"Cookie": f"rehap_session={observer.cookies['rehap_session']}", "Origin": "https://testserver"}
        with w.anon.websocket_connect("/api/live", headers=cookie) as ws:
            assert ws.receive_json()["topic"] == "hello"
            assert observer.post("/api/auth/logout").status_code == 204
            ws.send_json({"state_hz": 1})  # a message after logout: closed at once
            with pytest.raises(WebSocketDisconnect) as closed:
                while True:
                    ws.receive_json()
            assert closed.value.code == 4401
        token = w.token("observer", name="wall-display")
        tokens = w.client("admin").get("/api/auth/tokens").json()
        token_id = next(t["id"] for t in tokens if t["name"] == "wall-display")
        with w.anon.websocket_connect("/api/live", headers={"Authorization": f"Bearer {token}"}) as ws:
            assert ws.receive_json()["topic"] == "hello"
            assert w.client("admin").delete(f"/api/auth/tokens/{token_id}").status_code == 204
            started = time.monotonic()
            with pytest.raises(WebSocketDisconnect) as closed:  # no message from the client: the periodic check
                while True:
                    ws.receive_json()
            assert closed.value.code == 4401 and time.monotonic() - started < 5
    finally:
        w.close()


def test_the_recorder_never_follows_live_only_when_a_runs_start_cannot_be_found(web, patient_id, routine_id,
                                                                                monkeypatch) -> None:
    from rehap_gateway.api.models import HistoryReply
    from rehap_webapp import recorder as recorder_module
    from rehap_webapp.db.models import Run
    from rehap_webapp.recorder import RunRecorder

    monkeypatch.setattr(recorder_module.time, "sleep", lambda s: None)
    with web.app.state.db.sessions() as session:
        session.add(Run(job_id="web-x", device_id="rig-1", patient_id=patient_id, routine_id=routine_id,
                        routine_version=1, controller="paper", limits={}, state="running", progress=0.0,
                        planned_s=1.0, segments_total=1, created_by="t", created_s=time.time(), gaps=[]))
        session.commit()

    class Client:
        device_id = "rig-1"
        asked = 0
        follow_after: int | None = -1

        def history(self, query):
            Client.asked += 1
            return HistoryReply(device_id="rig-1", error="the recording is busy")

        def follow(self, callback, *, after_seq=None, on_gap=None, **feed):
            Client.follow_after = after_seq

    recorder = RunRecorder(web.app.state.db)
    recorder.start()
    try:
        recorder.attach(Client())
    finally:
        recorder.close()
    assert Client.asked == 3 and Client.follow_after == 0  # from the start of the recording, not live


def test_more_requests_than_pool_connections_all_answer_instead_of_waiting_out_the_pool_timeout(tmp_path, monkeypatch) -> None:
    """A sync endpoint's session keeps its connection until its response is
    validated on a worker thread; with every worker waiting for a connection
    nothing moved until the pool's 30 s timeout (every REST call hung at 20
    devices). Admitting fewer requests than the pool has connections keeps
    one free: 60 requests at once on a 2-connection pool all answer."""
    from concurrent.futures import ThreadPoolExecutor

    from rehap_webapp.db.engine import Database

    monkeypatch.setitem(Database.__init__.__kwdefaults__, "pool_size", 2)
    monkeypatch.setitem(Database.__init__.__kwdefaults__, "max_overflow", 0)
    w = make_web(tmp_path / "pool", zenoh=None)
    try:
        assert w.app.state.db.connections == 2
        auth = {"Authorization": f"Bearer {w.token('observer')}"}
        started = time.monotonic()
        with ThreadPoolExecutor(61) as pool:
            calls = [pool.submit(lambda: w.anon.get("/api/patients", headers=auth).status_code) for _ in range(60)]
            time.sleep(0.2)  # the requests are in; the e-stop does not queue behind them
            estop_started = time.monotonic()
            estop = pool.submit(lambda: w.anon.post("/api/devices/rig-1/estop", headers=auth)).result()
            estop_s = time.monotonic() - estop_started
            codes = [call.result() for call in calls]
        elapsed = time.monotonic() - started
        assert codes == [200] * 60, codes
        assert elapsed < 15, f"{elapsed:.1f} s: requests waited for the pool's timeout"
        assert estop.status_code == 503 and "Zenoh" in estop.json()["detail"]  # authenticated, answered (no Zenoh here)
        assert estop_s < 2.0, f"the e-stop took {estop_s:.1f} s"
    finally:
        w.close()


def test_api_answers_say_the_webapps_own_time_in_server_timing(tmp_path) -> None:
    """bench/scale tells the webapp's time from the client's and the host's by it."""
    from rehap_webapp.timing import server_time_ms

    w = make_web(tmp_path / "timing", zenoh=None)
    try:
        auth = {"Authorization": f"Bearer {w.token('observer')}"}
        started = time.perf_counter()
        answered = w.anon.get("/api/patients", headers=auth)
        elapsed_ms = (time.perf_counter() - started) * 1000
        took = server_time_ms(answered.headers.get("server-timing"))
        assert answered.status_code == 200 and took is not None and 0 < took <= elapsed_ms
        refused = w.anon.get("/api/patients")  # refused answers are timed too
        assert refused.status_code == 401 and server_time_ms(refused.headers.get("server-timing")) is not None
        assert "server-timing" not in w.anon.get("/").headers  # pages are not the API
    finally:
        w.close()
    assert server_time_ms("db;dur=3, app;desc=\"x\";dur=12.5") == 12.5
    assert server_time_ms("app") is None and server_time_ms(None) is None and server_time_ms("app;dur=x") is None
