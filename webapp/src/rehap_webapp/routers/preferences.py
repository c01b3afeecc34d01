"""``/api/auth/me/preferences``: the signed-in user's console preferences (its language).

A token has no user and so no preferences: it reads the defaults and may not write them.
"""

from __future__ import annotations

from typing import Literal

from fastapi import APIRouter, Depends
from pydantic import BaseModel, ConfigDict
from sqlalchemy.orm import Session

from ..auth import ANY_ROLE, Principal, Require, DB
from ..db.models import User
from ..errors import ApiError
from ..threads import on_worker_thread

router = APIRouter(prefix="/api/auth/me", tags=["auth"])

LANGUAGES = ("en", "es")


class Preferences(BaseModel):
    model_config = ConfigDict(extra="forbid")
    language: Literal["en", "es"]


@router.get("/preferences", response_model=Preferences)
@on_worker_thread
def read_preferences(who: Principal = Depends(Require(*ANY_ROLE)), db: Session = DB) -> Preferences:
    user = db.get(User, who.user_id) if who.user_id is not None else None
    language = user.language if user is not None and user.language in LANGUAGES else "en"
    return Preferences(language=language)  # type: ignore[arg-type]


@router.put("/preferences", response_model=Preferences)
@on_worker_thread
def save_preferences(body: Preferences, who: Principal = Depends(Require(*ANY_ROLE)),
                     db: Session = DB) -> Preferences:
    user = db.get(User, who.user_id) if who.user_id is not None else None
    if user is None:
        raise ApiError(409, f"{who.name} is an API token, not a user: it has no preferences to save")
    user.language = body.language
    db.commit()
    return Preferences(language=user.language)  # type: ignore[arg-type]
