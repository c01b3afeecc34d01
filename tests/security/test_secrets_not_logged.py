"""Passwords, their hashes, session ids, CSRF tokens and API tokens never
reach a log or an answer that should not carry them.

Everything the webapp's code and its libraries log is captured with the root
logger at DEBUG, the server being uvicorn at log level debug with its access
log on (more than any deployment runs), plus the process's stdout and stderr
(uvicorn's own handlers write there), while: a user is added with ``rehap users add`` (the only way to
register; there is no password change yet), logins succeed and fail, an admin
issues, lists, uses and revokes a token, and a session logs out. Nothing
secret may appear in any of it, nor in a refusal's body; the database keeps
only hashes of session ids and tokens.
"""

from __future__ import annotations

import logging
import subprocess
import sys

import pytest
from sqlalchemy import select

from rehap_webapp.db.models import ApiToken, User, WebSession

from fuzz_test_fixtures import PASSWORDS, Served

NEW_PASSWORD = "new-user-secret-pass-42"
WRONG_PASSWORD = "wrong-password-guess-77"


@pytest.fixture
def verbose(tmp_path):
    served = Served(tmp_path / "verbose", log_level="debug", access_log=True)
    yield served
    served.close()


@pytest.fixture
def everything_logged():
    records: list[str] = []

    class Keep(logging.Handler):
        def emit(self, record: logging.LogRecord) -> None:
            records.append(self.format(record))

    handler = Keep(level=logging.DEBUG)
    handler.setFormatter(logging.Formatter("%(name)s %(levelname)s %(message)s"))
    root = logging.getLogger()
    old_level = root.level
    root.addHandler(handler)
    root.setLevel(logging.DEBUG)
    try:
        yield records
    finally:
        root.removeHandler(handler)
        root.setLevel(old_level)


def test_no_secret_is_logged_or_echoed(verbose, everything_logged, capfd, tmp_path) -> None:
    served = verbose
    added = subprocess.run([sys.executable, "-m", "rehap_webapp.cli", "users", "add", "newcomer", "--role", "therapist",
                            "--password-stdin", "--data-dir", str(tmp_path / "cli")],
                           input=NEW_PASSWORD + "\n", capture_output=True, text=True, timeout=120)
    assert added.returncode == 0, added.stderr
    secrets_seen: list[str] = [NEW_PASSWORD, WRONG_PASSWORD, *PASSWORDS.values()]
    answers: list[str] = [added.stdout, added.stderr]
    http = served.session()

    def call(method: str, path: str, **kwargs):
        reply = http.request(method, served.url + path, timeout=30, **kwargs)
        answers.append(reply.text)
        return reply

    assert call("POST", "/api/auth/login", json={"username": "therapist", "password": WRONG_PASSWORD}).status_code == 401
    assert call("POST", "/api/auth/login", json={"username": "nobody", "password": WRONG_PASSWORD}).status_code == 401
    too_long = "p" * 1025 + WRONG_PASSWORD
    secrets_seen.append(too_long)
    assert call("POST", "/api/auth/login", json={"username": "admin", "password": too_long}).status_code == 422
    login = call("POST", "/api/auth/login", json={"username": "admin", "password": PASSWORDS["admin"]})
    cookie, csrf = login.cookies["rehap_session"], login.json()["csrf_token"]
    secrets_seen += [cookie]
    admin = {"Cookie": f"rehap_session={cookie}", "X-CSRF-Token": csrf}
    issued = call("POST", "/api/auth/tokens", json={"name": "lab-system", "role": "observer"}, headers=admin)
    assert issued.status_code == 201
    token = issued.json()["token"]
    secrets_seen.append(token)
    assert call("GET", "/api/auth/me", headers={"Authorization": f"Bearer {token}"}).status_code == 200
    listed = call("GET", "/api/auth/tokens", headers=admin)
    assert listed.status_code == 200 and token not in listed.text
    assert call("DELETE", f"/api/auth/tokens/{issued.json()['id']}", headers=admin).status_code == 204
    assert call("GET", "/api/auth/me", headers={"Authorization": f"Bearer {token}"}).status_code == 401
    assert call("POST", "/api/auth/logout", headers=admin).status_code == 204

    with served.app.state.db.sessions() as db:
        hashes = list(db.scalars(select(User.password_hash)))
        stored = [*db.scalars(select(WebSession.secret_hash)), *db.scalars(select(ApiToken.secret_hash))]
    assert hashes and all(h.startswith("$argon2") for h in hashes)
    assert token not in stored and cookie not in stored  # only their SHA-256
    out, err = capfd.readouterr()
    logged = "\n".join(everything_logged) + out + err
    assert everything_logged and '"POST /api/auth/login HTTP/1.1" 200' in logged, "the capture itself is broken"
    for secret in [*secrets_seen, *hashes, csrf]:
        assert secret not in logged, f"a secret was logged: {secret[:12]}..."
    assert "$argon2" not in logged
    # answers may carry what they are for (the login's csrf token, the issued token, once); nothing else
    for text in answers:
        for secret in [*hashes, NEW_PASSWORD, WRONG_PASSWORD, too_long, *PASSWORDS.values()]:
            assert secret not in text, f"an answer carried a secret: {text[:200]}"
