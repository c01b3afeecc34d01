"""Session fixation: a session id is the server's random secret, made anew at
every login; a login that arrives with a session cookie ends that session;
a cookie the server did not issue, or one whose session ended (logout,
another login), opens nothing. Over the real server (uvicorn on 127.0.0.1)."""

from __future__ import annotations

from fuzz_test_fixtures import PASSWORDS

COOKIE = "rehap_session"


def _me(served, cookie: str) -> int:
    return served.session().get(f"{served.url}/api/auth/me", headers={"Cookie": f"{COOKIE}={cookie}"},
                                timeout=30).status_code


def _login(served, role: str, cookie: str | None = None):
    headers = {"Cookie": f"{COOKIE}={cookie}"} if cookie else {}
    reply = served.session().post(f"{served.url}/api/auth/login", headers=headers,
                                  json={"username": role, "password": PASSWORDS[role]}, timeout=30)
    assert reply.status_code == 200, reply.text
    return reply.cookies[COOKIE], reply.json()["csrf_token"]


def test_a_planted_session_id_is_never_adopted(served) -> None:
    planted = "attacker-chosen-session-id-0123456789abcdef"
    assert _me(served, planted) == 401
    issued, _ = _login(served, "therapist", cookie=planted)
    assert issued != planted and len(issued) >= 40
    assert _me(served, planted) == 401 and _me(served, issued) == 200


def test_the_session_id_and_csrf_token_change_at_every_login_and_the_old_session_ends(served) -> None:
    first, first_csrf = _login(served, "therapist")
    assert _me(served, first) == 200
    second, second_csrf = _login(served, "therapist", cookie=first)  # the browser still held the first
    assert second != first and second_csrf != first_csrf
    assert _me(served, second) == 200
    assert _me(served, first) == 401, "the session the login arrived with must end"


def test_a_login_as_someone_else_ends_the_session_it_arrived_with(served) -> None:
    therapist, _ = _login(served, "therapist")
    observer, _ = _login(served, "observer", cookie=therapist)
    assert _me(served, therapist) == 401 and _me(served, observer) == 200


def test_other_sessions_of_the_same_user_are_left_alone(served) -> None:
    """Two browsers of one therapist: a login in one ends nothing in the other."""
    laptop, _ = _login(served, "therapist")
    tablet, _ = _login(served, "therapist")
    assert _me(served, laptop) == 200 and _me(served, tablet) == 200


def test_a_logged_out_session_id_is_dead_on_the_server(served) -> None:
    cookie, csrf = _login(served, "admin")
    reply = served.session().post(f"{served.url}/api/auth/logout",
                                  headers={"Cookie": f"{COOKIE}={cookie}", "X-CSRF-Token": csrf}, timeout=30)
    assert reply.status_code == 204
    assert _me(served, cookie) == 401  # replaying the cookie after logout opens nothing
