"""Authorization, derived from the app's route table (not a list written here).

Every route's access is the ``Require`` dependency it declares; these tests
read it from ``app.routes`` and show each route refusing an anonymous
request (401), every role it does not name (403, by session and by token),
and a cookie-authenticated state-changing request without the CSRF header.
"""

from __future__ import annotations

import re

import pytest
from fastapi.routing import APIRoute, APIWebSocketRoute, iter_route_contexts
from fastapi.testclient import TestClient
from starlette.websockets import WebSocketDisconnect

from rehap_webapp.auth import Require
from rehap_webapp.db.models import ROLES

UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}


def _requirement(dependant) -> Require | None:
    for dependency in dependant.dependencies:
        if isinstance(dependency.call, Require):
            return dependency.call
        found = _requirement(dependency)
        if found is not None:
            return found
    return None


def _routes(app):
    """(method, path, kind, Require or None) for every route the app serves."""
    docs = {app.openapi_url, app.docs_url, app.redoc_url, app.swagger_ui_oauth2_redirect_url}
    for context in iter_route_contexts(app.routes):  # included routers flattened, prefixes applied
        route = context.original_route
        if isinstance(route, APIRoute):
            for method in sorted(context.methods):
                yield method, context.path, "http", _requirement(route.dependant)
        elif isinstance(route, APIWebSocketRoute):
            yield "WS", context.path, "ws", _requirement(route.dependant)
        else:
            assert context.path in docs, f"a route of an unexpected kind: {route!r}"


def _url(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "1", path)


def _call(client: TestClient, method: str, path: str, kind: str):
    """The status (http) or the close code (ws) the route answers with."""
    if kind == "ws":
        with pytest.raises(WebSocketDisconnect) as closed:
            # wss: the session cookie is Secure (TestClient's default ws:// would leave it out)
            with client.websocket_connect("wss://testserver" + _url(path)) as ws:
                ws.receive_text()
        return closed.value.code
    return client.request(method, _url(path), json={} if method in UNSAFE else None).status_code


def test_only_login_and_the_landing_page_are_public(web) -> None:
    public = {(m, p) for m, p, _, need in _routes(web.app) if need is None}
    assert public == {("POST", "/api/auth/login"), ("GET", "/")}


def test_every_protected_route_refuses_an_anonymous_request(web) -> None:
    checked = 0
    for method, path, kind, need in _routes(web.app):
        if need is None:
            continue
        assert _call(web.anon, method, path, kind) == (4401 if kind == "ws" else 401), (method, path)
        checked += 1
    assert checked >= 25


@pytest.mark.parametrize("via", ["session", "token"])
def test_every_route_refuses_the_roles_it_does_not_name(web, via) -> None:
    clients = {}
    for role in ROLES:
        if via == "session":
            clients[role] = web.client(role)
        else:
            clients[role] = TestClient(web.app, base_url="https://testserver",
                                       headers={"Authorization": f"Bearer {web.token(role, f'{role}-sys')}"})
    refused = 0
    for method, path, kind, need in _routes(web.app):
        for role in ROLES:
            if need is None or role in need.roles:
                continue
            code = _call(clients[role], method, path, kind)
            assert code == (4403 if kind == "ws" else 403), (method, path, role, code)
            refused += 1
    assert refused >= 20


def test_limb_moving_routes_need_the_therapist_and_e_stop_is_for_everyone(web) -> None:
    needs = {(m, p): n for m, p, _, n in _routes(web.app)}
    for route in ("/api/devices/{device_id}/runs", "/api/runs/{run_id}/resume", "/api/runs/{run_id}/hold",
                  "/api/runs/{run_id}/cancel"):
        assert needs[("POST", route)].roles == {"therapist"}
    assert needs[("POST", "/api/devices/{device_id}/estop")].roles == set(ROLES)
    assert needs[("POST", "/api/auth/tokens")].roles == {"admin"}


def test_every_state_changing_route_needs_the_csrf_header_with_the_cookie(web) -> None:
    for role in ROLES:
        web.client(role)
    checked = 0
    for method, path, kind, need in _routes(web.app):
        if need is None or method not in UNSAFE:
            continue
        role = sorted(need.roles)[0]
        client = TestClient(web.app, base_url="https://testserver", cookies=web.client(role).cookies)
        reply = client.request(method, _url(path), json={})
        assert reply.status_code == 403 and "X-CSRF-Token" in reply.json()["detail"], (method, path)
        checked += 1
    assert checked >= 10
