"""Commands to a device, each written to the audit log with its outcome.

Every request that can move or stop a limb goes through :func:`send`: it
asks the gateway (``GatewayClient.command``), then commits the audit entry
(who, what, when, device, patient, run, accepted or refused and why)
together with whatever the caller adds to the same transaction.
"""

from __future__ import annotations

from typing import Any, Callable

from fastapi import Request
from sqlalchemy.exc import SQLAlchemyError
from sqlalchemy.orm import Session

from rehap_gateway.api.models import Cancel, Command, CommandReply

from . import audit
from .auth import Principal
from .errors import ApiError, refusal_error
from .gateways import DeviceHub

__all__ = ["hub_of", "send"]


def hub_of(request: Request) -> DeviceHub:
    hub: DeviceHub | None = request.app.state.hub
    if hub is None or not hub.connected:
        raise ApiError(503, "the webapp is not connected to Zenoh: no gateway router is reachable "
                            "(is `rehap gateway` running, and does --connect name it?)")
    return hub


def send(request: Request, db: Session, who: Principal, device_id: str, command: Command, *,
         patient_id: int | None = None, run_id: int | None = None,
         on_accepted: Callable[[CommandReply], Any] | None = None, **detail: Any) -> CommandReply:
    """Sends ``command``; audits it; on acceptance runs ``on_accepted`` in the
    audit's transaction. A refusal commits the audit entry and raises the
    matching 4xx/5xx ApiError."""
    hub = hub_of(request)
    command.issued_by = who.name
    timeout_s = request.app.state.settings.command_timeout_s
    reply = hub.command(device_id, command, timeout_s=timeout_s)
    try:
        result = on_accepted(reply) if reply.accepted and on_accepted is not None else None
        if result is not None:
            db.flush()
            run_id = getattr(result, "id", run_id)
        audit.record(db, who, command.command, reply.status, device_id=device_id, patient_id=patient_id,
                     run_id=run_id, job_id=reply.job_id, refusal=reply.refusal, reason=reply.reason, **detail)
        db.commit()
    except SQLAlchemyError as error:
        db.rollback()
        if reply.accepted and command.command == "start_job":  # never a run that is not on record
            hub.command(device_id, Cancel(job_id=reply.job_id, issued_by=who.name), timeout_s=timeout_s)
        raise ApiError(503, f"the database could not record {command.command} ({error.__class__.__name__}); "
                            "a started run was cancelled") from None
    if not reply.accepted:
        raise refusal_error(reply)
    return reply
