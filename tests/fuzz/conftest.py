"""Fixtures for the bad-input and security tests (tests/security/conftest.py
loads this file too). Test modules import its helpers as
``fuzz_test_fixtures`` (never ``from conftest import``: with several test
directories in one run, ``conftest`` is whichever pytest loaded last):

- the webapp's own fixtures (tests/webapp/conftest.py, loaded once under
  another name, as tests/teach does): ``web`` is the app in-process;
- ``routes(app)``: every route the app serves with the ``Require`` it declares,
  read from the route table by tests/webapp/test_web_authorization.py (one
  reading of the table for every access test);
- ``served``: the real app on real uvicorn on a free 127.0.0.1 port (its own
  thread, lifespan on, no Zenoh, a fresh SQLite database), one user per role,
  with helpers to mint a Bearer token or sign in over real HTTP.
"""

from __future__ import annotations

import secrets
import socket
import sys
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import pytest
import requests

from support.modules import load_module


def _load(name: str, path: str) -> Any:
    """A file of tests/ as module ``name``, loaded once."""
    return load_module(name, Path(__file__).parents[1] / path)


sys.modules.setdefault("fuzz_test_fixtures", sys.modules[__name__])
fixtures = _load("webapp_test_fixtures", "webapp/conftest.py")
routes = _load("webapp_authorization_tests", "webapp/test_web_authorization.py")._routes  # (method, path, kind, Require)
cheap_argon2 = fixtures.cheap_argon2  # autouse: argon2 at test costs
PASSWORDS = fixtures.PASSWORDS
PATIENT = fixtures.PATIENT


@pytest.fixture(autouse=True)
def cheap_dummy_hash(cheap_argon2, monkeypatch) -> None:
    """The hash an unknown user's login is checked against, at the same test costs."""
    import rehap_webapp.auth as auth

    monkeypatch.setattr(auth, "_DUMMY_HASH", auth._hasher.hash(secrets.token_urlsafe(16)))


@pytest.fixture
def web(tmp_path) -> Iterator[Any]:
    w = fixtures.make_web(tmp_path / "web", zenoh=None)
    yield w
    w.close()


class Served:
    """The app behind uvicorn on 127.0.0.1, as `rehap web --no-zenoh` runs it."""

    def __init__(self, data_dir: Path, log_level: str = "warning", access_log: bool = False, **settings: Any) -> None:
        import uvicorn

        from rehap_webapp.app import create_app
        from rehap_webapp.auth import create_user
        from rehap_webapp.settings import WebSettings

        self.app = create_app(WebSettings(data_dir=data_dir, zenoh_enabled=False, **settings), None)
        with self.app.state.db.sessions() as db:
            for role, password in PASSWORDS.items():
                create_user(db, role, role, password)
            db.commit()
        self.listener = socket.create_server(("127.0.0.1", 0))
        self.port = self.listener.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}"
        self.server = uvicorn.Server(uvicorn.Config(self.app, log_level=log_level, access_log=access_log,
                                                    ws="websockets-sansio", lifespan="on"))
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.listener]}, daemon=True)
        self.thread.start()
        deadline = time.monotonic() + 60
        while not self.server.started:
            assert self.thread.is_alive() and time.monotonic() < deadline, "uvicorn did not start"
            time.sleep(0.02)

    def session(self) -> requests.Session:
        session = requests.Session()
        session.trust_env = False  # no proxy from the environment: straight to 127.0.0.1
        return session

    def token(self, role: str) -> str:
        """A Bearer token for ``role``, stored as the admin's POST /api/auth/tokens stores one."""
        from rehap_webapp.auth import hash_secret
        from rehap_webapp.db.models import ApiToken

        secret = secrets.token_urlsafe(32)
        with self.app.state.db.sessions() as db:
            db.add(ApiToken(name=f"{role}-{secrets.token_hex(4)}", secret_hash=hash_secret(secret), role=role,
                            created_by="test", created_s=time.time(), expires_s=None, revoked=False))
            db.commit()
        return secret

    def login(self, role: str, session: requests.Session | None = None) -> tuple[str, str]:
        """Signs in over HTTP; (session cookie value, CSRF token). The cookie is Secure, so a client
        on plain http must send it by hand: ``Cookie: rehap_session=...``."""
        reply = (session or self.session()).post(f"{self.url}/api/auth/login",
                                                 json={"username": role, "password": PASSWORDS[role]}, timeout=30)
        assert reply.status_code == 200, reply.text
        return reply.cookies["rehap_session"], reply.json()["csrf_token"]

    def close(self) -> None:
        self.server.should_exit = True
        self.thread.join(30)
        self.listener.close()
        assert not self.thread.is_alive(), "uvicorn did not stop"


@pytest.fixture
def served(tmp_path) -> Iterator[Served]:
    s = Served(tmp_path / "served")
    yield s
    s.close()
