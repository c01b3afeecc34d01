"""Every route refuses whoever may not use it: read from the app's route
table (``routes``, from tests/webapp/test_web_authorization.py), so a route
added tomorrow is covered without a line here.

tests/webapp/test_web_authorization.py shows, in-process, each route
refusing an anonymous request and every role it does not name (session and
token). Here, over the real server (uvicorn on 127.0.0.1): credentials that
look right but no longer hold — a revoked or expired token, a logged-out
session, a disabled user, a malformed Authorization header — open no route,
HTTP or WebSocket; and the route table's reading really sees a new route.
"""

from __future__ import annotations

import re
import time

import pytest
from sqlalchemy import update
from websockets.exceptions import InvalidStatus
from websockets.sync.client import connect

from rehap_webapp.db.models import ApiToken, User

from fuzz_test_fixtures import PATIENT, routes

UNSAFE = {"POST", "PUT", "PATCH", "DELETE"}


def _url(path: str) -> str:
    return re.sub(r"\{[^}]+\}", "1", path)


def _dead_credentials(served) -> dict[str, dict[str, str]]:
    """Header sets that each name someone, none of which holds any more."""
    revoked, expired = served.token("therapist"), served.token("admin")
    session = served.session()
    cookie, csrf = served.login("therapist")
    assert session.post(f"{served.url}/api/auth/logout", timeout=30,
                        headers={"Cookie": f"rehap_session={cookie}", "X-CSRF-Token": csrf}).status_code == 204
    disabled_cookie, disabled_csrf = served.login("observer")
    with served.app.state.db.sessions() as db:
        from rehap_webapp.auth import hash_secret

        db.execute(update(ApiToken).where(ApiToken.secret_hash == hash_secret(revoked)).values(revoked=True))
        db.execute(update(ApiToken).where(ApiToken.secret_hash == hash_secret(expired)).values(expires_s=time.time() - 1))
        db.execute(update(User).where(User.username == "observer").values(disabled=True))
        db.commit()
    return {
        "revoked token": {"Authorization": f"Bearer {revoked}"},
        "expired token": {"Authorization": f"Bearer {expired}"},
        "logged-out session": {"Cookie": f"rehap_session={cookie}", "X-CSRF-Token": csrf},
        "disabled user": {"Cookie": f"rehap_session={disabled_cookie}", "X-CSRF-Token": disabled_csrf},
        "basic auth": {"Authorization": "Basic YWRtaW46YWRtaW4="},
        "empty bearer": {"Authorization": "Bearer "},
        "token as cookie": {"Cookie": f"rehap_session={expired}"},
    }


def _refused(served, method: str, path: str, kind: str, headers: dict[str, str]) -> bool:
    if kind == "ws":
        url = served.url.replace("http://", "ws://") + _url(path)
        try:
            with connect(url, additional_headers={**headers, "Origin": served.url}, open_timeout=30, proxy=None) as ws:
                ws.recv(timeout=10)
        except InvalidStatus as refused:  # the handshake is answered with an HTTP refusal
            return refused.response.status_code in (401, 403)
        return False
    reply = served.session().request(method, served.url + _url(path), headers=headers, timeout=30,
                                     json={} if method in UNSAFE else None)
    return reply.status_code == 401


def test_credentials_that_no_longer_hold_open_no_route(served) -> None:
    table = [(m, p, k) for m, p, k, need in routes(served.app) if need is not None]
    assert len(table) >= 40
    failures = []
    for name, headers in _dead_credentials(served).items():
        for method, path, kind in table:
            if not _refused(served, method, path, kind, headers):
                failures.append(f"{name}: {method} {path}")
    assert not failures, failures


def test_the_route_table_reading_sees_a_route_added_without_a_requirement(web) -> None:
    """What makes the access tests automatic: a new route is found, and found public."""
    before = {(m, p) for m, p, _, need in routes(web.app) if need is None}
    web.app.get("/api/patients-export")(lambda: [PATIENT])
    after = {(m, p) for m, p, _, need in routes(web.app) if need is None}
    assert after - before == {("GET", "/api/patients-export")}


@pytest.mark.parametrize("path", ["/openapi.json", "/docs", "/redoc"])
def test_the_api_description_is_public_but_holds_no_data(served, path) -> None:
    """The docs routes are FastAPI's own (not in the route table's Require reading): they describe the
    API, which is no secret, and serve nothing stored."""
    stored = served.session().post(f"{served.url}/api/patients", json=PATIENT, timeout=30,
                                   headers={"Authorization": f"Bearer {served.token('therapist')}"})
    assert stored.status_code == 201
    reply = served.session().get(served.url + path, timeout=30)
    assert reply.status_code == 200
    assert PATIENT["name"] not in reply.text and "password-1" not in reply.text
