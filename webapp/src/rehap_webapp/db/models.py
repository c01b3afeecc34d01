"""The webapp's tables (SQLAlchemy 2 declarative). Migrations: ``migrations/``.

Times are Unix seconds (float) throughout, as the gateway's are.
"""

from __future__ import annotations

from typing import Any

from sqlalchemy import JSON, Float, ForeignKey, Index, Integer, String, Text, UniqueConstraint
from sqlalchemy.orm import DeclarativeBase, Mapped, mapped_column, relationship

__all__ = [
    "ApiToken", "AuditEntry", "Base", "Patient", "Routine", "RoutineVersion", "Run", "RunRecord", "User",
    "WebSession",
]

ROLES = ("admin", "therapist", "observer")


class Base(DeclarativeBase):
    pass


class User(Base):
    __tablename__ = "users"

    id: Mapped[int] = mapped_column(primary_key=True)
    username: Mapped[str] = mapped_column(String(64), unique=True)
    password_hash: Mapped[str] = mapped_column(String(255))
    role: Mapped[str] = mapped_column(String(16))
    created_s: Mapped[float] = mapped_column(Float)
    disabled: Mapped[bool] = mapped_column(default=False)
    language: Mapped[str] = mapped_column(String(8), default="en", server_default="en")  # the console's: en | es


class WebSession(Base):
    """A browser session: the cookie holds the secret, the table its SHA-256."""

    __tablename__ = "web_sessions"

    id: Mapped[int] = mapped_column(primary_key=True)
    secret_hash: Mapped[str] = mapped_column(String(64), unique=True)
    csrf_token: Mapped[str] = mapped_column(String(64))
    user_id: Mapped[int] = mapped_column(ForeignKey("users.id", ondelete="CASCADE"))
    created_s: Mapped[float] = mapped_column(Float)
    expires_s: Mapped[float] = mapped_column(Float)

    user: Mapped[User] = relationship()


class ApiToken(Base):
    """A Bearer token an admin issued to a clinic system; only its SHA-256 is kept."""

    __tablename__ = "api_tokens"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(64), unique=True)
    secret_hash: Mapped[str] = mapped_column(String(64), unique=True)
    role: Mapped[str] = mapped_column(String(16))
    created_by: Mapped[str] = mapped_column(String(64))
    created_s: Mapped[float] = mapped_column(Float)
    expires_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    revoked: Mapped[bool] = mapped_column(default=False)


class AuditEntry(Base):
    """Who did what, when, on which device and patient (every command that can move or stop a limb)."""

    __tablename__ = "audit_log"

    id: Mapped[int] = mapped_column(primary_key=True)
    at_s: Mapped[float] = mapped_column(Float, index=True)
    actor: Mapped[str] = mapped_column(String(80))
    role: Mapped[str] = mapped_column(String(16))
    action: Mapped[str] = mapped_column(String(32))
    outcome: Mapped[str] = mapped_column(String(16))  # accepted | refused
    device_id: Mapped[str | None] = mapped_column(String(64), nullable=True)
    patient_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    run_id: Mapped[int | None] = mapped_column(Integer, nullable=True)
    detail: Mapped[dict[str, Any]] = mapped_column(JSON, default=dict)


class Patient(Base):
    __tablename__ = "patients"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200))
    identifier: Mapped[str | None] = mapped_column(String(100), nullable=True)  # the clinic's record number
    height_m: Mapped[float] = mapped_column(Float)
    weight_kg: Mapped[float] = mapped_column(Float)
    side: Mapped[str] = mapped_column(String(8))  # left | right
    notes: Mapped[str] = mapped_column(Text, default="")
    limits: Mapped[dict[str, Any]] = mapped_column(JSON)  # rehap_routines.Limits as JSON
    created_s: Mapped[float] = mapped_column(Float)
    updated_s: Mapped[float] = mapped_column(Float)


class Routine(Base):
    __tablename__ = "routines"

    id: Mapped[int] = mapped_column(primary_key=True)
    name: Mapped[str] = mapped_column(String(200), unique=True)
    description: Mapped[str] = mapped_column(Text, default="")
    created_s: Mapped[float] = mapped_column(Float)
    latest_version: Mapped[int] = mapped_column(Integer)

    versions: Mapped[list["RoutineVersion"]] = relationship(
        back_populates="routine", order_by="RoutineVersion.version", cascade="all, delete-orphan"
    )


class RoutineVersion(Base):
    """Every save is a new version; versions are never changed or deleted while the routine exists."""

    __tablename__ = "routine_versions"
    __table_args__ = (UniqueConstraint("routine_id", "version"),)

    id: Mapped[int] = mapped_column(primary_key=True)
    routine_id: Mapped[int] = mapped_column(ForeignKey("routines.id", ondelete="CASCADE"))
    version: Mapped[int] = mapped_column(Integer)
    text: Mapped[str] = mapped_column(Text)
    created_s: Mapped[float] = mapped_column(Float)
    created_by: Mapped[str] = mapped_column(String(80))
    # compiled against the device envelope when saved, so reads never compile (migration 0004)
    segments: Mapped[int | None] = mapped_column(Integer, nullable=True)
    duration_s: Mapped[float | None] = mapped_column(Float, nullable=True)

    routine: Mapped[Routine] = relationship(back_populates="versions")


class Run(Base):
    """One routine run on a device for a patient: the gateway's job ``job_id``."""

    __tablename__ = "runs"
    __table_args__ = (UniqueConstraint("device_id", "job_id", name="uq_runs_device_id"),)  # job ids are each gateway's own

    id: Mapped[int] = mapped_column(primary_key=True)
    job_id: Mapped[str] = mapped_column(String(64))
    device_id: Mapped[str] = mapped_column(String(64), index=True)
    patient_id: Mapped[int] = mapped_column(ForeignKey("patients.id"), index=True)
    routine_id: Mapped[int] = mapped_column(ForeignKey("routines.id"))
    routine_version: Mapped[int] = mapped_column(Integer)
    controller: Mapped[str] = mapped_column(String(16))
    limits: Mapped[dict[str, Any]] = mapped_column(JSON)  # the limits it ran with
    state: Mapped[str] = mapped_column(String(16))  # the gateway's job state
    reason: Mapped[str | None] = mapped_column(Text, nullable=True)
    progress: Mapped[float] = mapped_column(Float, default=0.0)
    planned_s: Mapped[float] = mapped_column(Float)
    segments_total: Mapped[int] = mapped_column(Integer)
    created_by: Mapped[str] = mapped_column(String(80))
    created_s: Mapped[float] = mapped_column(Float, index=True)
    ended_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    gaps: Mapped[list[Any]] = mapped_column(JSON, default=list)  # seq ranges the gateway could no longer give


class RunRecord(Base):
    """Every message the gateway published during a run, in ``seq`` order.

    ``payload`` is the record as published; state records also have their
    numbers in columns so telemetry and reports need not parse JSON."""

    __tablename__ = "run_records"
    __table_args__ = (Index("ix_run_records_run_topic", "run_id", "topic", "seq"),)

    run_id: Mapped[int] = mapped_column(ForeignKey("runs.id", ondelete="CASCADE"), primary_key=True)
    seq: Mapped[int] = mapped_column(Integer, primary_key=True)
    topic: Mapped[str] = mapped_column(String(8))
    kind: Mapped[str | None] = mapped_column(String(32), nullable=True)
    gateway_time_s: Mapped[float] = mapped_column(Float)
    device_time_us: Mapped[int | None] = mapped_column(Integer, nullable=True)
    device_state: Mapped[str | None] = mapped_column(String(8), nullable=True)
    femur_reference_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    femur_position_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    femur_velocity_deg_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    tibia_reference_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    tibia_position_deg: Mapped[float | None] = mapped_column(Float, nullable=True)
    tibia_velocity_deg_s: Mapped[float | None] = mapped_column(Float, nullable=True)
    payload: Mapped[str] = mapped_column(Text)
