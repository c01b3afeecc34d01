"""Accounts and access: argon2 passwords, session cookies with a CSRF token,
admin-issued Bearer tokens, roles, login throttling.

Roles: ``admin`` (accounts and tokens), ``therapist`` (patients, routines,
and everything that can move a limb), ``observer`` (reads). Any signed-in
principal may press e-stop. A route's access is the :class:`Require`
dependency it declares; the authorization tests read it from the route
table, so a route without one is public by construction.

Browser: ``POST /api/auth/login`` sets ``rehap_session`` (HttpOnly,
SameSite=Strict, Secure) and ``rehap_csrf`` (readable by the page); every
state-changing request authenticated by the cookie must repeat the CSRF
token in the ``X-CSRF-Token`` header (double submit, checked against the
session's own token). Clinic systems send ``Authorization: Bearer TOKEN``
and need no CSRF token (a browser never adds that header by itself).
"""

from __future__ import annotations

import asyncio
import contextvars
import hashlib
import hmac
import secrets
import threading
import time
from collections import defaultdict, deque
from concurrent.futures import Executor
from dataclasses import dataclass, field
from typing import AsyncIterator

from argon2 import PasswordHasher
from argon2.exceptions import InvalidHashError, VerificationError
from fastapi import Depends, HTTPException, WebSocketException, status
from starlette.concurrency import run_in_threadpool
from starlette.requests import HTTPConnection
from sqlalchemy import select
from sqlalchemy.orm import Session, joinedload

from .db.models import ROLES, ApiToken, User, WebSession

__all__ = [
    "ANY_ROLE", "CSRF_COOKIE", "CSRF_HEADER", "Principal", "Require", "RequireOnOwnThreads", "SESSION_COOKIE", "Throttle",
    "DB", "authenticate", "create_user", "db_session", "hash_secret", "new_secret",
]

SESSION_COOKIE = "rehap_session"
CSRF_COOKIE = "rehap_csrf"
CSRF_HEADER = "X-CSRF-Token"
ANY_ROLE = ROLES
SAFE_METHODS = frozenset({"GET", "HEAD", "OPTIONS"})
MIN_PASSWORD_LENGTH = 10

_hasher = PasswordHasher()
# Verifying against this when the user does not exist costs what a real check costs.
_DUMMY_HASH = _hasher.hash(secrets.token_urlsafe(16))


def new_secret() -> str:
    return secrets.token_urlsafe(32)


def hash_secret(secret: str) -> str:
    """Session and token secrets are random 256-bit strings: SHA-256 is enough to store them."""
    return hashlib.sha256(secret.encode()).hexdigest()


def hash_password(password: str) -> str:
    return _hasher.hash(password)


def verify_password(stored_hash: str, password: str) -> bool:
    try:
        return _hasher.verify(stored_hash, password)
    except (VerificationError, InvalidHashError):
        return False


def check_password_rules(password: str) -> None:
    if len(password) < MIN_PASSWORD_LENGTH:
        raise ValueError(f"the password must have at least {MIN_PASSWORD_LENGTH} characters")


def create_user(db: Session, username: str, role: str, password: str) -> User:
    """Adds a user (the caller commits); ValueError saying why if it cannot."""
    if role not in ROLES:
        raise ValueError(f"role {role!r} is not one of {', '.join(ROLES)}")
    if not username or len(username) > 64 or not username.replace("-", "").replace("_", "").replace(".", "").isalnum():
        raise ValueError("a user name is 1-64 letters, digits, '.', '-' or '_'")
    check_password_rules(password)
    if db.scalar(select(User).where(User.username == username)) is not None:
        raise ValueError(f"a user named {username!r} already exists")
    user = User(username=username, password_hash=hash_password(password), role=role, created_s=time.time())
    db.add(user)
    return user


@dataclass(frozen=True)
class Principal:
    """Who is asking: a signed-in user (``via="session"``) or a token (``via="token"``)."""

    name: str
    role: str
    via: str
    user_id: int | None = None
    session_id: int | None = None
    csrf_token: str | None = field(default=None, repr=False)  # not in a traceback or a debug log
    expires_s: float | None = None  # a session's end (wall clock); a token's, if it has one


async def db_session(request: HTTPConnection) -> AsyncIterator[Session]:
    """One database session per request; what a handler does not commit is rolled back.

    Async, so FastAPI opens and closes it on the event loop: a sync generator
    costs two more hand-offs to a worker thread and back per request, each
    waiting for the GIL on a busy webapp (bench/scale). Neither does I/O that
    waits: a session connects at its first query (on the endpoint's thread),
    and closing it gives back its connection, rolling back what was not
    committed (for SQLite in WAL mode, in memory)."""
    session = request.app.state.db.sessions()
    try:
        yield session
    finally:
        session.close()


# Endpoints take their session as ``db: Session = DB``: closed when the
# endpoint returns, not after the response is sent (FastAPI's default
# scope). On a busy event loop the responses wait to be sent, and with
# the default every one of them kept its pool connection meanwhile: at 20
# devices the pool ran dry and every request waited 30 s for one.
DB = Depends(db_session, scope="function")


def authenticate(request: HTTPConnection, db: Session) -> Principal | None:
    """The principal of a request (Bearer token first, then the session cookie), or None."""
    now = time.time()
    header = request.headers.get("authorization", "")
    if header:
        scheme, _, secret = header.partition(" ")
        if scheme.lower() != "bearer" or not secret.strip():
            return None
        token = db.scalar(select(ApiToken).where(ApiToken.secret_hash == hash_secret(secret.strip())))
        if token is None or token.revoked or (token.expires_s is not None and token.expires_s < now):
            return None
        return Principal(name=f"token:{token.name}", role=token.role, via="token", expires_s=token.expires_s)
    cookie = request.cookies.get(SESSION_COOKIE)
    if not cookie:
        return None
    session = db.scalar(select(WebSession).options(joinedload(WebSession.user))  # one query, every request
                        .where(WebSession.secret_hash == hash_secret(cookie)))
    if session is None or session.expires_s < now or session.user.disabled:
        return None
    return Principal(name=session.user.username, role=session.user.role, via="session", user_id=session.user_id,
                     session_id=session.id, csrf_token=session.csrf_token, expires_s=session.expires_s)


def session_key(request: HTTPConnection) -> str | None:
    """The hash of the session cookie that authenticates this request (None: a Bearer header, or no cookie)."""
    cookie = request.cookies.get(SESSION_COOKIE)
    if not cookie or request.headers.get("authorization"):
        return None
    return hash_secret(cookie)


def signed_in_cached(request: HTTPConnection) -> Principal | None:
    """The principal of a session cookie read a moment ago (session_cache.py), or None: no I/O."""
    key = session_key(request)
    return request.app.state.session_cache.get(key) if key is not None else None


def signed_in(request: HTTPConnection) -> Principal | None:
    """:func:`authenticate` from the database (a worker thread: after :func:`signed_in_cached`
    missed), a session cookie's answer kept for a moment (session_cache.py)."""
    cache, key = request.app.state.session_cache, session_key(request)
    generation, read_at = cache.generation(), time.monotonic()
    with request.app.state.db.sessions() as db:  # its own short session: a WebSocket must not hold one
        principal = authenticate(request, db)
    if key is not None and principal is not None and principal.via == "session":
        cache.put(key, principal, generation, read_at)
    return principal


class Require:
    """Dependency: a signed-in principal with one of ``roles`` (and, for a
    cookie on a state-changing request, the right CSRF header)."""

    def __init__(self, *roles: str) -> None:
        unknown = set(roles) - set(ROLES)
        if unknown or not roles:
            raise ValueError(f"unknown roles {unknown}")
        self.roles = frozenset(roles)

    def __repr__(self) -> str:
        return f"Require({', '.join(sorted(self.roles))})"

    async def __call__(self, request: HTTPConnection) -> Principal:
        """On the event loop when the sign-in is cached (no worker thread to hand off to and back:
        under load each hand-off waits for the GIL); read on a worker thread when it is not."""
        principal = signed_in_cached(request)
        if principal is None:
            principal = await self.read(request)
        return self.admit(request, principal)

    async def read(self, request: HTTPConnection) -> Principal | None:
        return await run_in_threadpool(signed_in, request)

    def admit(self, request: HTTPConnection, principal: Principal | None) -> Principal:
        """The principal, if it may do this request; else the refusal saying why."""
        websocket = request.scope["type"] == "websocket"

        def refuse(code: int, reason: str, **headers: str) -> Exception:
            if websocket:  # closes the handshake with 4401 / 4403 and the reason
                return WebSocketException(code=4000 + code, reason=reason)
            return HTTPException(code, reason, headers=headers or None)

        if principal is None:
            raise refuse(status.HTTP_401_UNAUTHORIZED,
                         "not signed in: log in (POST /api/auth/login) or send Authorization: Bearer TOKEN",
                         **{"WWW-Authenticate": "Bearer"})
        if principal.via == "session" and websocket and not _same_origin(request):
            raise refuse(status.HTTP_403_FORBIDDEN,
                         f"a cookie-authenticated WebSocket must come from this site (Origin {request.headers.get('origin')!r})")
        if principal.via == "session" and not websocket and request.scope["method"] not in SAFE_METHODS:
            sent = request.headers.get(CSRF_HEADER, "")
            if not sent or not hmac.compare_digest(sent, principal.csrf_token or ""):
                raise refuse(status.HTTP_403_FORBIDDEN, f"missing or wrong {CSRF_HEADER} header (the csrf_token from login)")
        if principal.role not in self.roles:
            raise refuse(status.HTTP_403_FORBIDDEN,
                         f"this needs the {' or '.join(sorted(self.roles))} role; {principal.name} is {principal.role}")
        return principal


class RequireOnOwnThreads(Require):
    """:class:`Require`, whose database read (a sign-in not cached) runs on
    ``executor`` instead of the thread pool that every sync endpoint shares:
    a route that must answer while that pool is saturated (the e-stop)
    declares it and is ``async``."""

    def __init__(self, executor: Executor, *roles: str) -> None:
        super().__init__(*roles)
        self.executor = executor

    async def read(self, request: HTTPConnection) -> Principal | None:
        context = contextvars.copy_context()  # as run_in_threadpool does: tracing and logging see the request
        return await asyncio.get_running_loop().run_in_executor(self.executor, context.run, signed_in, request)


def _same_origin(request: HTTPConnection) -> bool:
    origin = request.headers.get("origin")
    if not origin:
        return False
    host = request.headers.get("host", "")
    allowed = {f"http://{host}", f"https://{host}", *request.app.state.settings.allowed_origins}
    return origin in allowed


class Throttle:
    """Failed logins in a sliding window, per key, each key with its own limit;
    a key that reaches its limit is locked out for a while. The login keys are
    the user at the client address (a low limit: someone guessing one
    account) and the address alone (a high one: spraying many accounts), so
    nobody can lock a known user out from elsewhere, and a burst of wrong
    passwords for one user does not lock the other users behind the same
    address (under `rehap up` every browser is 127.0.0.1). An attempt counts
    from the moment it starts (begin), so concurrent guesses cannot all slip
    in before the first failure is recorded. In memory, bounded: a restart
    forgets, which only ever unlocks."""

    MAX_KEYS = 10_000

    def __init__(self, max_failures: int, window_s: float, lockout_s: float) -> None:
        self.max_failures = max_failures
        self.window_s = window_s
        self.lockout_s = lockout_s
        self._failures: dict[str, deque[float]] = defaultdict(deque)
        self._pending: dict[str, int] = defaultdict(int)
        self._locked_until: dict[str, float] = {}
        self._lock = threading.Lock()

    def _recent(self, key: str, now: float) -> int:
        failures = self._failures.get(key)
        if failures is None:
            return 0
        while failures and failures[0] < now - self.window_s:
            failures.popleft()
        return len(failures)

    def begin(self, limits: dict[str, int]) -> float:
        """Starts an attempt for these keys (key -> its limit). Returns 0 and
        counts the attempt as pending, or the seconds until a locked key may
        try again (nothing counted)."""
        now = time.monotonic()
        with self._lock:
            wait = max([self._locked_until.get(k, 0.0) - now for k in limits] + [0.0])
            if wait == 0.0:
                full = [k for k, limit in limits.items() if self._recent(k, now) + self._pending[k] >= limit]
                if full:  # the attempts in flight would reach the limit: wait for them
                    return 1.0
                for key in limits:
                    self._pending[key] += 1
            return wait

    def end(self, limits: dict[str, int], failed: bool) -> None:
        """Ends an attempt begun with the same keys."""
        now = time.monotonic()
        with self._lock:
            for key, limit in limits.items():
                self._pending[key] -= 1
                if self._pending[key] <= 0:
                    self._pending.pop(key, None)
                if failed:
                    self._failures[key].append(now)
                    if self._recent(key, now) >= limit:
                        self._locked_until[key] = now + self.lockout_s
                        self._failures[key].clear()
            if len(self._failures) + len(self._locked_until) > self.MAX_KEYS:
                self._prune(now)

    def succeeded(self, key: str) -> None:
        with self._lock:
            self._failures.pop(key, None)

    def _prune(self, now: float) -> None:
        for key in [k for k, until in self._locked_until.items() if until <= now]:
            del self._locked_until[key]
        for key in [k for k in self._failures if self._recent(k, now) == 0]:
            del self._failures[key]


def check_login(db: Session, username: str, password: str) -> User | None:
    user = db.scalar(select(User).where(User.username == username))
    if user is None:
        verify_password(_DUMMY_HASH, password)
        return None
    if not verify_password(user.password_hash, password) or user.disabled:
        return None
    return user


def create_first_admin(db: Session, username: str = "admin") -> str | None:
    """If there is no user at all: an admin with a generated password, which
    is returned (to be printed once; only its hash is kept). None otherwise."""
    if db.scalar(select(User.id).limit(1)) is not None:
        return None
    password = secrets.token_urlsafe(15)
    create_user(db, username, "admin", password)
    db.commit()
    return password
