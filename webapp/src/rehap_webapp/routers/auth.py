"""``/api/auth``: log in and out (session cookie), who am I, API tokens."""

from __future__ import annotations

import time
from typing import Literal

from fastapi import APIRouter, Depends, Request, Response, status
from pydantic import BaseModel, ConfigDict, Field
from sqlalchemy import delete, select
from sqlalchemy.orm import Session

from ..auth import (
    ANY_ROLE, CSRF_COOKIE, DB, SESSION_COOKIE, Principal, Require, check_login, hash_secret, new_secret,
)
from ..db.models import ApiToken, WebSession
from ..errors import ApiError
from ..threads import on_worker_thread

router = APIRouter(prefix="/api/auth", tags=["auth"])


class Login(BaseModel):
    model_config = ConfigDict(extra="forbid")
    username: str = Field(min_length=1, max_length=64)
    password: str = Field(min_length=1, max_length=1024)


class LoginReply(BaseModel):
    username: str
    role: str
    csrf_token: str  # send it back as X-CSRF-Token on every POST/PUT/DELETE
    expires_s: float


class Me(BaseModel):
    name: str
    role: str
    via: Literal["session", "token"]


class TokenRequest(BaseModel):
    model_config = ConfigDict(extra="forbid")
    name: str = Field(min_length=1, max_length=64, pattern=r"^[A-Za-z0-9._-]+$")
    role: Literal["admin", "therapist", "observer"] = "observer"
    expires_days: float | None = Field(default=None, gt=0, le=3650)


class TokenInfo(BaseModel):
    id: int
    name: str
    role: str
    created_by: str
    created_s: float
    expires_s: float | None
    revoked: bool


class IssuedToken(TokenInfo):
    token: str  # shown once: only its hash is kept


def _info(token: ApiToken) -> dict:
    return TokenInfo.model_validate(token, from_attributes=True).model_dump()


# An address may fail this many times the per-user limit before it is locked
# out as a whole (many accounts sprayed from one place).
ADDRESS_FAILURES_PER_USER_LIMIT = 10


@router.post("/login", response_model=LoginReply)
@on_worker_thread
def login(body: Login, request: Request, response: Response, db: Session = DB) -> LoginReply:
    settings = request.app.state.settings
    throttle = request.app.state.throttle
    address = request.client.host if request.client else "?"
    limits = {f"user:{body.username}@{address}": throttle.max_failures,
              f"addr:{address}": throttle.max_failures * ADDRESS_FAILURES_PER_USER_LIMIT}
    wait = throttle.begin(limits)
    if wait > 0:
        raise ApiError(429, f"too many failed logins; try again in {wait:.0f} s", retry_after_s=max(1, round(wait)))
    user = None
    try:
        user = check_login(db, body.username, body.password)
    finally:
        throttle.end(limits, failed=user is None)
    if user is None:
        raise ApiError(401, "wrong user name or password")
    throttle.succeeded(next(iter(limits)))
    _end_session_of(request, db)
    secret, csrf = new_secret(), new_secret()
    now = time.time()
    expires = now + settings.session_hours * 3600.0
    db.add(WebSession(secret_hash=hash_secret(secret), csrf_token=csrf, user_id=user.id, created_s=now, expires_s=expires))
    db.commit()
    _forget_session_of(request)
    max_age = int(settings.session_hours * 3600)
    response.set_cookie(SESSION_COOKIE, secret, max_age=max_age, httponly=True, samesite="strict",
                        secure=settings.cookie_secure, path="/")
    response.set_cookie(CSRF_COOKIE, csrf, max_age=max_age, httponly=False, samesite="strict",
                        secure=settings.cookie_secure, path="/")
    return LoginReply(username=user.username, role=user.role, csrf_token=csrf, expires_s=expires)


def _forget_session_of(request: Request) -> None:
    """The session cache forgets the cookie's session (session_cache.py): before its delete and
    again after the commit, so that no request in between is answered from the cache."""
    cookie = request.cookies.get(SESSION_COOKIE)
    if cookie:
        request.app.state.session_cache.forget(hash_secret(cookie))


def _end_session_of(request: Request, db: Session) -> None:
    """Deletes the session whose cookie the request came with (the caller commits, then calls
    :func:`_forget_session_of`). At a login, whoever it was for: the browser gets a new id, and
    the old one, which someone else may have seen or planted, opens nothing."""
    cookie = request.cookies.get(SESSION_COOKIE)
    if cookie:
        _forget_session_of(request)
        db.execute(delete(WebSession).where(WebSession.secret_hash == hash_secret(cookie)))


@router.post("/logout", status_code=status.HTTP_204_NO_CONTENT)
@on_worker_thread
def logout(request: Request, response: Response, who: Principal = Depends(Require(*ANY_ROLE)),
           db: Session = DB) -> None:
    # By the cookie, not the principal's session id (a cached principal may be old), and whatever
    # signed the request in: one sent with a token and a cookie ends the cookie's session too.
    _end_session_of(request, db)
    db.commit()
    _forget_session_of(request)
    response.delete_cookie(SESSION_COOKIE, path="/")
    response.delete_cookie(CSRF_COOKIE, path="/")


@router.get("/me", response_model=Me)
@on_worker_thread
def me(who: Principal = Depends(Require(*ANY_ROLE))) -> Me:
    return Me(name=who.name, role=who.role, via=who.via)  # type: ignore[arg-type]


@router.post("/tokens", response_model=IssuedToken, status_code=status.HTTP_201_CREATED)
@on_worker_thread
def issue_token(body: TokenRequest, who: Principal = Depends(Require("admin")),
                db: Session = DB) -> IssuedToken:
    if db.scalar(select(ApiToken).where(ApiToken.name == body.name)) is not None:
        raise ApiError(409, f"a token named {body.name!r} already exists; revoke it or choose another name")
    secret = new_secret()
    now = time.time()
    token = ApiToken(name=body.name, secret_hash=hash_secret(secret), role=body.role, created_by=who.name, created_s=now,
                     expires_s=now + body.expires_days * 86400.0 if body.expires_days else None, revoked=False)
    db.add(token)
    db.commit()
    return IssuedToken(token=secret, **_info(token))


@router.get("/tokens", response_model=list[TokenInfo])
@on_worker_thread
def list_tokens(_who: Principal = Depends(Require("admin")), db: Session = DB) -> list[dict]:
    return [_info(t) for t in db.scalars(select(ApiToken).order_by(ApiToken.id))]


@router.delete("/tokens/{token_id}", status_code=status.HTTP_204_NO_CONTENT)
@on_worker_thread
def revoke_token(token_id: int, _who: Principal = Depends(Require("admin")), db: Session = DB) -> None:
    token = db.get(ApiToken, token_id)
    if token is None:
        raise ApiError(404, f"no token {token_id}")
    token.revoked = True
    db.commit()
