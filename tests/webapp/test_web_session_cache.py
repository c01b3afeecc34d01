"""A session cookie's sign-in is read from the database at most once per
``session_cache_s`` (webapp/src/rehap_webapp/session_cache.py), and what
ends a session here ends it at once, cached or not."""

from __future__ import annotations

import threading
import time
from contextlib import contextmanager
from typing import Iterator

import pytest
from fastapi.testclient import TestClient
from sqlalchemy import event, update

from rehap_webapp.auth import Principal
from rehap_webapp.db.models import User, WebSession
from rehap_webapp.session_cache import SessionCache

from conftest import PASSWORDS, make_web, wait_for


@contextmanager
def session_reads(web) -> Iterator[list[str]]:
    """The statements that read web_sessions while the block runs."""
    seen: list[str] = []

    def count(_conn, _cursor, statement, *_args) -> None:
        if statement.lstrip().upper().startswith("SELECT") and "web_sessions" in statement:
            seen.append(statement)

    engine = web.app.state.db.engine
    event.listen(engine, "before_cursor_execute", count)
    try:
        yield seen
    finally:
        event.remove(engine, "before_cursor_execute", count)


@pytest.fixture
def slow_cache(tmp_path):
    """A cache that holds for 60 s: whatever ends a session must not wait for it to age out."""
    web = make_web(tmp_path / "web", session_cache_s=10.0)
    web.app.state.session_cache.ttl_s = 60.0
    yield web
    web.close()


def test_a_signed_in_browser_reads_its_session_once_while_it_is_cached(slow_cache) -> None:
    therapist = slow_cache.client("therapist")
    with session_reads(slow_cache) as reads:
        for _ in range(5):
            assert therapist.get("/api/auth/me").status_code == 200
            assert therapist.get("/api/patients").status_code == 200
    assert len(reads) == 1


def test_without_the_cache_every_request_reads_its_session(tmp_path) -> None:
    web = make_web(tmp_path / "web", session_cache_s=0)
    try:
        therapist = web.client("therapist")
        with session_reads(web) as reads:
            for _ in range(3):
                assert therapist.get("/api/auth/me").status_code == 200
        assert len(reads) == 3
    finally:
        web.close()


def test_a_logout_ends_a_cached_session_at_once(slow_cache) -> None:
    therapist = slow_cache.client("therapist")
    assert therapist.get("/api/auth/me").status_code == 200  # now cached
    cookie = therapist.cookies.get("rehap_session")
    assert therapist.post("/api/auth/logout").status_code == 204
    stale = TestClient(slow_cache.app, base_url="https://testserver", cookies={"rehap_session": cookie})
    assert stale.get("/api/auth/me").status_code == 401
    assert stale.get("/api/patients").status_code == 401


def test_a_login_on_a_cached_cookie_ends_its_session_at_once(slow_cache) -> None:
    """Session fixation: the cookie a login arrived with opens nothing afterwards, even if cached."""
    victim = slow_cache.client("therapist")
    planted = victim.cookies.get("rehap_session")
    assert victim.get("/api/auth/me").status_code == 200  # now cached
    reply = victim.post("/api/auth/login", json={"username": "therapist", "password": PASSWORDS["therapist"]})
    assert reply.status_code == 200 and victim.cookies.get("rehap_session") != planted
    attacker = TestClient(slow_cache.app, base_url="https://testserver", cookies={"rehap_session": planted})
    assert attacker.get("/api/auth/me").status_code == 401


def test_a_user_disabled_in_the_database_is_refused_once_the_cache_ages(tmp_path) -> None:
    web = make_web(tmp_path / "web", session_cache_s=0.3)
    try:
        observer = web.client("observer")
        assert observer.get("/api/auth/me").status_code == 200  # cached
        with web.app.state.db.sessions() as db:
            db.execute(update(User).where(User.username == "observer").values(disabled=True))
            db.commit()
        assert wait_for(lambda: observer.get("/api/auth/me").status_code == 401, 3.0, 0.02)
    finally:
        web.close()


def test_an_expired_session_is_refused_though_cached(slow_cache) -> None:
    therapist = slow_cache.client("therapist")
    with slow_cache.app.state.db.sessions() as db:  # ends in 1.5 s, before it is cached
        db.execute(update(WebSession).values(expires_s=time.time() + 1.5))
        db.commit()
    assert therapist.get("/api/auth/me").status_code == 200  # cached, with that end
    time.sleep(1.6)
    assert therapist.get("/api/auth/me").status_code == 401


def test_a_bearer_token_is_never_cached(slow_cache) -> None:
    token = slow_cache.token("observer")
    client = TestClient(slow_cache.app, base_url="https://testserver", headers={"Authorization": f"Bearer {token}"})
    assert client.get("/api/auth/me").status_code == 200
    assert client.get("/api/auth/me").status_code == 200
    admin = slow_cache.client("admin")
    token_id = next(t["id"] for t in admin.get("/api/auth/tokens").json() if t["name"] == "sys-observer")
    assert admin.delete(f"/api/auth/tokens/{token_id}").status_code == 204
    assert client.get("/api/auth/me").status_code == 401


def test_a_cached_cookie_with_a_bad_bearer_header_is_refused(slow_cache) -> None:
    """The Bearer header wins over the cookie (authenticate), cached or not."""
    therapist = slow_cache.client("therapist")
    assert therapist.get("/api/auth/me").status_code == 200  # cached
    assert therapist.get("/api/auth/me", headers={"Authorization": "Bearer not-a-token"}).status_code == 401


def test_the_estop_refuses_a_cached_session_once_logged_out(slow_cache) -> None:
    """The e-stop checks a cached sign-in on the loop and reads a missing one on its own threads."""
    therapist = slow_cache.client("therapist")
    assert therapist.post("/api/devices/rig-1/estop").status_code == 503  # signed in; no devices in this app
    cookie = therapist.cookies.get("rehap_session")
    assert therapist.post("/api/auth/logout").status_code == 204
    stale = TestClient(slow_cache.app, base_url="https://testserver", cookies={"rehap_session": cookie},
                       headers={"X-CSRF-Token": slow_cache.csrf["therapist"]})
    assert stale.post("/api/devices/rig-1/estop").status_code == 401


def test_a_sign_in_read_while_its_session_ends_is_not_kept(slow_cache, monkeypatch) -> None:
    """A request reads the session, then the logout commits before it stores what it read: it is
    answered (it came first), but what it read is not cached for the next request."""
    import rehap_webapp.auth as auth

    therapist = slow_cache.client("therapist")
    cookie = therapist.cookies.get("rehap_session")
    read, release = threading.Event(), threading.Event()
    real = auth.authenticate

    def slow_read(request, db):
        principal = real(request, db)
        if request.url.path == "/api/auth/me":
            read.set()
            release.wait(10)
        return principal

    monkeypatch.setattr(auth, "authenticate", slow_read)
    answers: list[int] = []
    reader = threading.Thread(target=lambda: answers.append(
        TestClient(slow_cache.app, base_url="https://testserver", cookies={"rehap_session": cookie})
        .get("/api/auth/me").status_code))
    reader.start()
    assert read.wait(10)
    assert therapist.post("/api/auth/logout").status_code == 204
    release.set()
    reader.join(10)
    assert answers == [200]
    monkeypatch.setattr(auth, "authenticate", real)
    stale = TestClient(slow_cache.app, base_url="https://testserver", cookies={"rehap_session": cookie})
    assert stale.get("/api/patients").status_code == 401


# ---------------------------------------------------------------------- the cache alone

PRINCIPAL = Principal(name="t", role="therapist", via="session", user_id=1, session_id=1, csrf_token="c",
                      expires_s=time.time() + 3600)


def test_a_read_begun_before_a_session_ended_is_not_kept() -> None:
    cache = SessionCache(ttl_s=60)
    generation, read_at = cache.generation(), time.monotonic()
    cache.forget("other")  # any session ending while the read was under way
    cache.put("key", PRINCIPAL, generation, read_at)
    assert cache.get("key") is None
    cache.put("key", PRINCIPAL, cache.generation(), time.monotonic())
    assert cache.get("key") == PRINCIPAL


@pytest.fixture
def clocked(monkeypatch) -> tuple[SessionCache, list[float]]:
    """A 2 s cache on a monotonic clock the test moves (``now[0]``)."""
    now = [1000.0]
    monkeypatch.setattr(time, "monotonic", lambda: now[0])
    return SessionCache(ttl_s=2.0), now


def test_a_forgotten_key_is_not_kept_until_its_ttl_passes(clocked) -> None:
    """Between a forget before the delete and the commit, a read still finds the session: not kept."""
    cache, now = clocked
    cache.put("key", PRINCIPAL, cache.generation(), read_at=now[0])
    cache.forget("key")
    cache.put("key", PRINCIPAL, cache.generation(), read_at=now[0])  # read after the forget, before the commit
    assert cache.get("key") is None
    now[0] += 2.1
    cache.put("key", PRINCIPAL, cache.generation(), read_at=now[0])
    assert cache.get("key") == PRINCIPAL


def test_an_entry_ages_out_after_its_ttl(clocked) -> None:
    cache, now = clocked
    cache.put("key", PRINCIPAL, cache.generation(), read_at=now[0])
    now[0] += 1.9
    assert cache.get("key") == PRINCIPAL
    now[0] += 0.2
    assert cache.get("key") is None


def test_ttl_zero_keeps_nothing_and_the_size_is_bounded() -> None:
    off = SessionCache(ttl_s=0)
    off.put("key", PRINCIPAL, off.generation(), time.monotonic())
    assert off.get("key") is None
    small = SessionCache(ttl_s=60, max_entries=3)
    for i in range(5):
        small.put(f"k{i}", PRINCIPAL, small.generation(), time.monotonic())
    assert [small.get(f"k{i}") is not None for i in range(5)] == [True, True, True, False, False]
