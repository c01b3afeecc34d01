"""What a job is: its request, its states, its progress.

Job states: ``queued`` (accepted, configuring) → ``running`` ⇄ ``held`` →
``completed`` | ``cancelled`` | ``failed`` (a fault, an e-stop, a refusal)
| ``interrupted`` (the link was lost or the device rebooted). The last four
are final.

Progress is the executed **device** time over the routine's total: holds do
not count, and it only ever moves on (:class:`Job`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from enum import StrEnum

from rehap_routines import CompiledRoutine, Limits

from ..link import monotonic_ms
from ..protocol import Controller

__all__ = ["CommandRefused", "Job", "JobRequest", "JobState", "PatientSettings"]


class JobState(StrEnum):
    QUEUED = "queued"
    RUNNING = "running"
    HELD = "held"
    COMPLETED = "completed"
    CANCELLED = "cancelled"
    FAILED = "failed"
    INTERRUPTED = "interrupted"

    @property
    def final(self) -> bool:
        return self in _FINAL


_FINAL = {JobState.COMPLETED, JobState.CANCELLED, JobState.FAILED, JobState.INTERRUPTED}


class CommandRefused(Exception):
    """A command that was not carried out; ``code`` is a stable word for
    machines, the message the reason for people."""

    def __init__(self, code: str, reason: str) -> None:
        super().__init__(reason)
        self.code = code
        self.reason = reason


@dataclass(frozen=True, slots=True)
class PatientSettings:
    """What ``configure`` carries besides the limits."""

    controller: Controller = Controller.REHAP
    height_m: float = 0.0  # 0: unknown, the device keeps its default leg model
    weight_kg: float = 0.0
    resistance_sensitivity: float = 0.5  # 0 = off .. 1 = most sensitive


@dataclass(frozen=True, slots=True)
class JobRequest:
    routine_text: str
    limits: Limits
    patient: PatientSettings = PatientSettings()
    filename: str = "<routine>"
    run_id: str = ""  # the caller's job id (StartJob.job_id): the job's id when given, echoed back


@dataclass(slots=True)
class Job:
    job_id: str
    request: JobRequest
    compiled: CompiledRoutine
    state: JobState = JobState.QUEUED
    reason: str = ""  # why the job is in its state (held, failed, ...)
    first_segment_id: int = 0
    sent: int = 0  # segments submitted
    tickets: list[int] = field(default_factory=list)
    executed_ms: int = 0
    segment_index: int | None = None  # executing, 0-based
    created_ms: int = field(default_factory=monotonic_ms)
    started_ms: int | None = None
    ended_ms: int | None = None
    cancel_requested: bool = False
    hold_requested: str = ""  # the name of the hold we asked for (hold, discomfort)
    config_crc: int = 0

    @property
    def total_ms(self) -> int:
        return self.compiled.duration_ms

    @property
    def progress(self) -> float:
        return 1.0 if self.total_ms == 0 and self.state is JobState.COMPLETED else (
            0.0 if self.total_ms == 0 else min(1.0, self.executed_ms / self.total_ms))

    @property
    def time_left_ms(self) -> int:
        return max(0, self.total_ms - self.executed_ms)

    @property
    def last_segment_id(self) -> int:
        return self.first_segment_id + len(self.compiled.segments) - 1

    def update_progress(self, segment_id: int, segment_elapsed_ms: int, last_completed_segment_id: int) -> None:
        """From a report: the start of the executing segment (found by its
        id) plus its elapsed ms, else the end of the last completed one;
        device time only moves on."""
        first, last = self.first_segment_id, self.last_segment_id
        segments = self.compiled.segments
        executed = self.executed_ms
        if first <= segment_id <= last:
            i = segment_id - first
            self.segment_index = i
            executed = segments[i].start_ms + min(segment_elapsed_ms, segments[i].duration_ms)
        elif first <= last_completed_segment_id <= last:
            i = last_completed_segment_id - first
            executed = segments[i].end_ms
        self.executed_ms = max(self.executed_ms, executed)

    def snapshot(self) -> dict:
        return {
            "job_id": self.job_id, "run_id": self.request.run_id, "state": self.state.value, "reason": self.reason,
            "progress": self.progress, "executed_ms": self.executed_ms, "total_ms": self.total_ms,
            "time_left_ms": self.time_left_ms, "segment_index": self.segment_index,
            "segments_total": len(self.compiled.segments), "segments_sent": self.sent,
        }
