"""The audit log: who did what, when, on which device and patient."""

from __future__ import annotations

import time
from typing import Any

from sqlalchemy.orm import Session

from .auth import Principal
from .db.models import AuditEntry

__all__ = ["record"]


def record(db: Session, who: Principal, action: str, outcome: str, *, device_id: str | None = None,
           patient_id: int | None = None, run_id: int | None = None, **detail: Any) -> AuditEntry:
    """Adds an entry to ``db`` (the caller's transaction commits it with the change it describes)."""
    entry = AuditEntry(at_s=time.time(), actor=who.name, role=who.role, action=action, outcome=outcome,
                       device_id=device_id, patient_id=patient_id, run_id=run_id, detail=detail)
    db.add(entry)
    return entry
