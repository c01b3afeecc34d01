"""Cross-site request forgery, over the real server (uvicorn on 127.0.0.1).

How the webapp protects itself (rehap_webapp.auth): the session cookie is
SameSite=Strict, HttpOnly and Secure, so a browser does not send it from
another site at all; and every state-changing request authenticated by the
cookie must repeat the session's own CSRF token in X-CSRF-Token, which a
page of another site can neither read nor set without a CORS preflight that
this app never answers with an allow. Bearer tokens need no CSRF token (a
browser never adds that header by itself). The per-route check that the
cookie alone is refused is tests/webapp/test_web_authorization.py's
``test_every_state_changing_route_needs_the_csrf_header_with_the_cookie``;
here, what a forging page can actually send.
"""

from __future__ import annotations

import json

import pytest

from fuzz_test_fixtures import PATIENT

EVIL = "https://evil.example"


@pytest.fixture
def browser(served):
    """The therapist's browser: its cookies as a forged request would carry them (if SameSite did not stop them)."""
    cookie, csrf = served.login("therapist")
    return {"Cookie": f"rehap_session={cookie}", "Origin": EVIL, "Referer": f"{EVIL}/page"}, csrf


def _patients(served, headers) -> int:
    return len(served.session().get(f"{served.url}/api/patients", headers=headers, timeout=30).json())


def test_the_session_cookie_is_strict_httponly_and_secure(served) -> None:
    reply = served.session().post(f"{served.url}/api/auth/login", json={"username": "observer", "password":
                                  "observer-password-1"}, timeout=30)
    cookies = {c.split("=", 1)[0]: c.lower() for c in reply.raw.headers.getlist("set-cookie")}
    for name in ("rehap_session", "rehap_csrf"):
        assert "samesite=strict" in cookies[name] and "secure" in cookies[name], cookies[name]
    assert "httponly" in cookies["rehap_session"] and "httponly" not in cookies["rehap_csrf"]


@pytest.mark.parametrize("content_type, body", [
    ("application/x-www-form-urlencoded", "name=Forged&identifier=X1&height_m=1.7&weight_kg=70&side=left"),
    ("text/plain", '{"name": "Forged", "identifier": "X1", "height_m": 1.7, "weight_kg": 70, "side": "left"}'),
    ("multipart/form-data; boundary=b", '--b\r\nContent-Disposition: form-data; name="name"\r\n\r\nForged\r\n--b--\r\n'),
    ("application/json", None),
])
def test_a_forged_state_changing_request_is_refused(served, browser, content_type, body) -> None:
    """What an HTML form or a no-preflight fetch on another site can send with the victim's cookie."""
    headers, _csrf = browser
    data = body if body is not None else json.dumps(PATIENT)
    reply = served.session().post(f"{served.url}/api/patients", data=data,
                                  headers={**headers, "Content-Type": content_type}, timeout=30)
    assert reply.status_code == 403 and "X-CSRF-Token" in reply.json()["detail"], reply.text
    assert _patients(served, {"Cookie": headers["Cookie"]}) == 0


def test_a_csrf_token_works_only_with_its_own_session(served, browser) -> None:
    headers, own = browser
    _other_cookie, others = served.login("therapist")  # an attacker's own session and token
    for token in (others, "", own[:-1], own + "x", "null"):
        reply = served.session().post(f"{served.url}/api/patients", json=PATIENT,
                                      headers={**headers, "X-CSRF-Token": token}, timeout=30)
        assert reply.status_code == 403, (token, reply.text)
    # double submit is checked against the session, not against the csrf cookie a subdomain could plant
    planted = {**headers, "Cookie": headers["Cookie"] + "; rehap_csrf=chosen", "X-CSRF-Token": "chosen"}
    assert served.session().post(f"{served.url}/api/patients", json=PATIENT, headers=planted,
                                 timeout=30).status_code == 403
    good = served.session().post(f"{served.url}/api/patients", json=PATIENT, headers={**headers, "X-CSRF-Token": own},
                                 timeout=30)
    assert good.status_code == 201, good.text


def test_a_forged_login_form_is_refused(served) -> None:
    """Login CSRF (signing the victim in as the attacker): the login takes JSON only."""
    for content_type, body in (("application/x-www-form-urlencoded", "username=observer&password=observer-password-1"),
                               ("text/plain", '{"username": "observer", "password": "observer-password-1"}')):
        reply = served.session().post(f"{served.url}/api/auth/login", data=body,
                                      headers={"Content-Type": content_type, "Origin": EVIL}, timeout=30)
        assert reply.status_code == 422 and "set-cookie" not in reply.headers, (content_type, reply.text)


def test_no_cross_origin_read_or_preflight_is_allowed(served, browser) -> None:
    headers, csrf = browser
    preflight = served.session().options(f"{served.url}/api/patients", timeout=30, headers={
        "Origin": EVIL, "Access-Control-Request-Method": "POST", "Access-Control-Request-Headers": "x-csrf-token"})
    read = served.session().get(f"{served.url}/api/patients", headers=headers, timeout=30)
    for reply in (preflight, read):
        assert not any(h.lower().startswith("access-control-allow") for h in reply.headers), reply.headers
