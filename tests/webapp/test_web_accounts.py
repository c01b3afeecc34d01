"""Accounts: login, sessions, CSRF, tokens, throttling, `rehap users`, the first admin."""

from __future__ import annotations

import io
import sys

from fastapi.testclient import TestClient
from sqlalchemy import func, select

from rehap_routines.command_line import main
from rehap_webapp.auth import create_first_admin, verify_password
from rehap_webapp.db.engine import Database
from rehap_webapp.db.models import ApiToken, User, WebSession

from conftest import PASSWORDS, make_web


def test_login_sets_a_strict_httponly_secure_cookie_and_a_csrf_token(web) -> None:
    reply = web.anon.post("/api/auth/login", json={"username": "therapist", "password": PASSWORDS["therapist"]})
    assert reply.status_code == 200
    body = reply.json()
    assert body["role"] == "therapist" and len(body["csrf_token"]) > 20
    cookies = [h.lower() for h in reply.headers.get_list("set-cookie")]
    session = next(c for c in cookies if c.startswith("rehap_session="))
    assert "httponly" in session and "samesite=strict" in session and "secure" in session
    csrf = next(c for c in cookies if c.startswith("rehap_csrf="))
    assert "httponly" not in csrf
    me = web.anon.get("/api/auth/me")
    assert me.json() == {"name": "therapist", "role": "therapist", "via": "session"}


def test_passwords_are_stored_as_argon2_hashes(web) -> None:
    with web.app.state.db.sessions() as session:
        user = session.scalar(select(User).where(User.username == "observer"))
    assert user.password_hash.startswith("$argon2id$") and PASSWORDS["observer"] not in user.password_hash
    assert verify_password(user.password_hash, PASSWORDS["observer"])
    assert not verify_password(user.password_hash, "wrong")


def test_bad_logins_are_refused_clearly(web) -> None:
    wrong = web.anon.post("/api/auth/login", json={"username": "therapist", "password": "nope-nope-nope"})
    assert wrong.status_code == 401 and wrong.json()["detail"] == "wrong user name or password"
    unknown = web.anon.post("/api/auth/login", json={"username": "nobody", "password": "whatever-long"})
    assert unknown.status_code == 401 and unknown.json()["detail"] == wrong.json()["detail"]
    missing = web.anon.post("/api/auth/login", json={"username": "therapist"})
    assert missing.status_code == 422 and "body.password" in missing.json()["detail"]
    not_json = web.anon.post("/api/auth/login", content=b"{", headers={"content-type": "application/json"})
    assert not_json.status_code == 422
    with web.app.state.db.sessions() as session:
        assert session.scalar(select(func.count()).select_from(WebSession)) == 0  # nothing half-written


def test_login_is_throttled_after_repeated_failures(tmp_path) -> None:
    web = make_web(tmp_path, login_max_failures=3, login_lockout_s=60)
    try:
        for _ in range(3):
            assert web.anon.post("/api/auth/login", json={"username": "admin", "password": "bad-bad-bad"}).status_code == 401
        locked = web.anon.post("/api/auth/login", json={"username": "admin", "password": PASSWORDS["admin"]})
        assert locked.status_code == 429 and "too many failed logins" in locked.json()["detail"]
        assert locked.json()["retry_after_s"] > 0
    finally:
        web.close()


def test_a_state_changing_request_with_the_cookie_needs_the_csrf_header(web, therapist) -> None:
    token = therapist.headers.pop("X-CSRF-Token")
    try:
        refused = therapist.post("/api/routines/check", json={"text": "a10"})
        assert refused.status_code == 403 and "X-CSRF-Token" in refused.json()["detail"]
        therapist.headers["X-CSRF-Token"] = "forged"
        assert therapist.post("/api/routines/check", json={"text": "a10"}).status_code == 403
        assert therapist.get("/api/patients").status_code == 200  # reads need none
    finally:
        therapist.headers["X-CSRF-Token"] = token
    assert therapist.post("/api/routines/check", json={"text": "a10"}).status_code == 200


def test_logout_ends_the_session(web) -> None:
    client = TestClient(web.app, base_url="https://testserver")
    csrf = client.post("/api/auth/login", json={"username": "observer", "password": PASSWORDS["observer"]}).json()["csrf_token"]
    cookie = client.cookies.get("rehap_session")
    assert client.post("/api/auth/logout", headers={"X-CSRF-Token": csrf}).status_code == 204
    replay = TestClient(web.app, base_url="https://testserver", cookies={"rehap_session": cookie})
    assert replay.get("/api/auth/me").status_code == 401  # the old cookie is dead server-side


def test_a_logout_signed_in_by_a_token_ends_the_session_of_its_cookie_too(web) -> None:
    client = TestClient(web.app, base_url="https://testserver")
    assert client.post("/api/auth/login", json={"username": "observer", "password": PASSWORDS["observer"]}).status_code == 200
    cookie = client.cookies.get("rehap_session")
    token = web.token("observer")
    assert client.post("/api/auth/logout", headers={"Authorization": f"Bearer {token}"}).status_code == 204
    replay = TestClient(web.app, base_url="https://testserver", cookies={"rehap_session": cookie})
    assert replay.get("/api/auth/me").status_code == 401
    bearer = TestClient(web.app, base_url="https://testserver", headers={"Authorization": f"Bearer {token}"})
    assert bearer.get("/api/auth/me").status_code == 200  # a token is revoked by DELETE /api/auth/tokens/{id}


def test_an_admin_issues_tokens_shown_once_and_revocable(web) -> None:
    admin = web.client("admin")
    issued = admin.post("/api/auth/tokens", json={"name": "clinic-emr", "role": "observer", "expires_days": 30})
    assert issued.status_code == 201
    secret = issued.json()["token"]
    bearer = TestClient(web.app, base_url="https://testserver", headers={"Authorization": f"Bearer {secret}"})
    assert bearer.get("/api/auth/me").json() == {"name": "token:clinic-emr", "role": "observer", "via": "token"}
    assert bearer.post("/api/routines/check", json={"text": "a10"}).status_code == 200  # no CSRF for Bearer
    listed = admin.get("/api/auth/tokens").json()
    assert [t["name"] for t in listed] == ["clinic-emr"] and "token" not in listed[0]
    with web.app.state.db.sessions() as session:
        assert secret not in session.scalar(select(ApiToken.secret_hash))
    assert admin.post("/api/auth/tokens", json={"name": "clinic-emr"}).status_code == 409
    assert admin.post("/api/auth/tokens", json={"name": "bad name!"}).status_code == 422
    assert admin.post("/api/auth/tokens", json={"name": "x", "role": "root"}).status_code == 422
    assert admin.delete(f"/api/auth/tokens/{listed[0]['id']}").status_code == 204
    assert admin.delete("/api/auth/tokens/999").status_code == 404
    assert bearer.get("/api/auth/me").status_code == 401
    garbage = TestClient(web.app, base_url="https://testserver", headers={"Authorization": "Basic abc"})
    assert garbage.get("/api/auth/me").status_code == 401


def test_the_first_admin_is_created_once_with_a_generated_password(tmp_path) -> None:
    db = Database(f"sqlite:///{tmp_path / 'w.sqlite3'}")
    db.migrate()
    with db.sessions() as session:
        password = create_first_admin(session)
        assert password and len(password) >= 16
        assert create_first_admin(session) is None
        admin = session.scalar(select(User))
        assert admin.role == "admin" and verify_password(admin.password_hash, password)
    db.close()


def _users(capsys, monkeypatch, *args: str, stdin: str = "") -> tuple[int, str, str]:
    monkeypatch.setattr(sys, "stdin", io.StringIO(stdin))
    code = main(["users", *args])
    out, err = capsys.readouterr()
    return code, out, err


def test_rehap_users_add_reads_the_password_from_stdin(tmp_path, capsys, monkeypatch) -> None:
    db = f"sqlite:///{tmp_path / 'w.sqlite3'}"
    code, out, err = _users(capsys, monkeypatch, "add", "maria", "--role", "therapist", "--password-stdin", "--db", db,
                            stdin="a-long-password\n")
    assert code == 0, err
    code, _, err = _users(capsys, monkeypatch, "add", "maria", "--role", "observer", "--password-stdin", "--db", db,
                          stdin="a-long-password\n")
    assert code == 2 and "already exists" in err
    code, _, err = _users(capsys, monkeypatch, "add", "pablo", "--role", "observer", "--password-stdin", "--db", db,
                          stdin="short\n")
    assert code == 2 and "at least 10 characters" in err
    code, out, _ = _users(capsys, monkeypatch, "list", "--db", db)
    assert out.split() == ["maria", "therapist"]
    web = make_web(tmp_path / "web", db_url=db)
    try:
        reply = web.anon.post("/api/auth/login", json={"username": "maria", "password": "a-long-password"})
        assert reply.status_code == 200 and reply.json()["role"] == "therapist"
    finally:
        web.close()
