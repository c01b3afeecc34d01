"""Errors as JSON a person can read: ``{"detail": "what is wrong and where", ...}``.

Every refusal is a 4xx with a sentence in ``detail``; validation errors add
``errors`` (``where``, ``message``), routine errors add ``errors`` with
``line``, ``col``, ``message``. Nothing becomes a 500 on bad input.
"""

from __future__ import annotations

from typing import Any

from fastapi import FastAPI, Request
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from sqlalchemy.exc import OperationalError

from rehap_gateway.api.models import CommandReply
from rehap_routines import RoutineError

__all__ = ["ApiError", "install_handlers", "refusal_error", "routine_errors"]

# The gateway's refusal codes, as HTTP statuses.
_REFUSAL_STATUS = {
    "invalid_request": 422,
    "routine_error": 422,
    "out_of_limits": 422,
    "wrong_state": 409,
    "job_active": 409,
    "no_job": 409,
    "not_connected": 409,
    "device_rejected": 409,
    "timeout": 504,
    "internal_error": 502,
}


class ApiError(Exception):
    def __init__(self, status: int, detail: str, **extra: Any) -> None:
        super().__init__(detail)
        self.status = status
        self.detail = detail
        self.extra = extra


def routine_errors(error: RoutineError) -> list[dict[str, Any]]:
    return [{"line": d.line, "col": d.column, "message": d.message} for d in error.diagnostics]


def refusal_error(reply: CommandReply) -> ApiError:
    status = _REFUSAL_STATUS.get(reply.refusal or "", 409)
    return ApiError(status, f"the gateway refused {reply.command}: {reply.reason}", refusal=reply.refusal,
                    gateway_detail=reply.detail)


def _where(loc: tuple[Any, ...]) -> str:
    return ".".join(str(part) for part in loc)


def install_handlers(app: FastAPI) -> None:
    @app.exception_handler(ApiError)
    async def _api_error(_request: Request, error: ApiError) -> JSONResponse:
        return JSONResponse({"detail": error.detail, **error.extra}, status_code=error.status)

    @app.exception_handler(RequestValidationError)
    async def _invalid(_request: Request, error: RequestValidationError) -> JSONResponse:
        errors = [{"where": _where(e.get("loc", ())), "message": str(e.get("msg", "")).removeprefix("Value error, ")}
                  for e in error.errors()]
        sentence = "; ".join(f"{e['where']}: {e['message']}" for e in errors[:10])
        return JSONResponse({"detail": f"invalid request: {sentence}", "errors": errors}, status_code=422)

    @app.exception_handler(OverflowError)
    async def _overflow(_request: Request, error: OverflowError) -> JSONResponse:
        # an id (path, query or body) beyond the database's 64-bit integers: no such thing exists
        return JSONResponse({"detail": f"invalid request: a number is out of range ({error}); ids are at most "
                                       f"{2**63 - 1}"}, status_code=422)

    @app.exception_handler(OperationalError)
    async def _database_busy(_request: Request, error: OperationalError) -> JSONResponse:
        if _cannot_write(error):  # a full (or failing) disk is not "try again in a moment": say so
            return JSONResponse({"detail": f"the database cannot write: its disk is full or failing ({error.orig}); "
                                           "nothing was changed"}, status_code=507)
        return JSONResponse({"detail": f"the database could not do this now ({error.orig}); nothing was changed"},
                            status_code=503)


_SQLITE_IOERR, _SQLITE_FULL = 10, 13  # primary result codes (extended codes keep them in the low byte)


def _cannot_write(error: OperationalError) -> bool:
    code = getattr(error.orig, "sqlite_errorcode", None)
    return code is not None and code & 0xFF in (_SQLITE_IOERR, _SQLITE_FULL)
