"""The JSON payloads of the gateway's Zenoh API, one pydantic model each.

Every message the gateway publishes carries ``topic`` (which key it travels
on: ``state``, ``event`` or ``job``), the ``device_id``, the gateway's
``seq`` and ``gateway_time_s``. ``seq`` is one counter for all three topics
of a device, assigned by the gateway's recorder as the message is recorded
(``recording.py``): it only counts up, by exactly one per message, so a
subscriber that sees ``seq`` jump knows it missed messages and can fetch
exactly those from the ``history`` queryable (:class:`HistoryQuery`).
Producers (the device service) leave ``seq`` at 0; the server stamps it.

Events are a union discriminated by ``kind``; commands a union
discriminated by ``command``; a history record a union discriminated by
``topic`` (and, for events, by ``kind``). Parse any of them with the
``TypeAdapter``s at the bottom (:func:`parse_event`, :func:`parse_command`,
:func:`parse_record`).

Names follow the house style: ``femur``/``tibia`` for links a/b, units in
the name (``_deg``, ``_deg_s``, ``_s``, ``_us``).
"""

from __future__ import annotations

import time
from typing import Annotated, Any, Literal, Union

from pydantic import BaseModel, ConfigDict, Field, TypeAdapter

from rehap_routines.limits import Limits

from ..protocol.enums import Controller, DeviceState
from ..protocol.faults import describe_fault

__all__ = [
    "API_VERSION",
    "Command",
    "CommandReply",
    "CommandEvent",
    "CommandRejectedEvent",
    "ConnectionEvent",
    "DeviceStateName",
    "Event",
    "FaultEvent",
    "FaultInfo",
    "HistoryQuery",
    "HistoryReply",
    "HoldReachedEvent",
    "JobProgress",
    "JobState",
    "JobStatus",
    "JobTransitionEvent",
    "LinkState",
    "Record",
    "RefusalCode",
    "ResistanceEvent",
    "SegmentCompletedEvent",
    "State",
    "StateChangeEvent",
    "DiscomfortEvent",
    "PositionSetEvent",
    "StartJob",
    "Hold",
    "Resume",
    "Cancel",
    "Estop",
    "ClearFault",
    "Discomfort",
    "Jog",
    "JogKeepalive",
    "SetPosition",
    "TERMINAL_JOB_STATES",
    "device_state_name",
    "fault_info",
    "parse_command",
    "parse_event",
    "parse_record",
]

#: Bumped when a payload changes incompatibly; served in HistoryReply.
API_VERSION = 1

DeviceStateName = Literal["boot", "locked", "idle", "running", "held", "fault"]
JobState = Literal["queued", "running", "held", "completed", "cancelled", "failed", "interrupted"]
TERMINAL_JOB_STATES: frozenset[str] = frozenset({"completed", "cancelled", "failed", "interrupted"})
#: a caller's job id (StartJob.job_id): 1-64 letters, digits, '.', '_', ':', '-'
JOB_ID_PATTERN = r"^[A-Za-z0-9][A-Za-z0-9._:-]{0,63}$"


def device_state_name(state: int | DeviceState) -> DeviceStateName:
    """``DeviceState.RUNNING`` (or 3) -> ``"running"``."""
    return DeviceState(state).name.lower()  # type: ignore[return-value]


def _now_s() -> float:
    return time.time()


class _Model(BaseModel):
    # extra="ignore" on what we receive keeps an older client working when a
    # newer gateway adds a field; what we send is always complete.
    model_config = ConfigDict(extra="ignore", frozen=False)

    def to_json_bytes(self) -> bytes:
        """``model_dump_json().encode()``, without the detour through str."""
        return self.__pydantic_serializer__.to_json(self)


# --------------------------------------------------------------------------
# state: every device report, at the report rate (100 Hz unless --report-hz)


class LinkState(_Model):
    """One link as the device reported it."""

    reference_deg: float  # where the trajectory says the link should be
    position_deg: float  # measured (encoder)
    velocity_deg_s: float  # measured
    output_duty: float  # motor command, -1..1


class FaultInfo(_Model):
    """A latched fault: its code and the name and summary of faults.json."""

    code: int
    name: str
    summary: str


def fault_info(code: int) -> FaultInfo | None:
    """None for 0 (no fault); otherwise the fault's description (never raises)."""
    if code == 0:
        return None
    fault = describe_fault(code)
    return FaultInfo(code=code, name=fault.name, summary=fault.summary)


class _Published(_Model):
    device_id: str = ""
    seq: int = Field(default=0, ge=0)  # stamped by the recorder; 0 = not yet
    gateway_time_s: float = Field(default_factory=_now_s)  # Unix time the gateway made it
    job_id: str | None = None  # the job running when it was made, if any


class State(_Published):
    """One state report (``rehap/<device_id>/state``)."""

    topic: Literal["state"] = "state"
    device_time_us: int  # the device's clock, unwrapped by the gateway (monotonic)
    received_unix_ns: int = 0  # when the gateway read the report off the link (for latency)
    state: DeviceStateName
    fault: FaultInfo | None = None
    queue_credits: int  # free motion-queue slots on the device
    segment_id: int = 0  # executing segment, 0 = none
    segment_elapsed_ms: int = 0
    last_completed_segment_id: int = 0
    config_crc: int = 0
    femur: LinkState  # link a
    tibia: LinkState  # link b
    #: the device knows the joint angles; False after an encoder fault or a
    #: reset other than power-on, until ``set_position`` (no job can start
    #: before). None only in records of a gateway that did not report it.
    position_valid: bool | None = None

    @classmethod
    def from_report(
        cls,
        report: Any,
        *,
        device_id: str,
        device_time_us: int | None = None,
        received_unix_ns: int | None = None,
        job_id: str | None = None,
    ) -> "State":
        """From a ``protocol.StateReport``; pass the unwrapped device time
        if the caller tracks it (the report's own wraps every ~71.6 min).
        The mapping is :class:`~.live_state.LiveState`'s, which the gateway
        publishes without building this model (it is the hot path)."""
        from .live_state import LiveState  # it imports this module

        return LiveState(report, device_id=device_id, device_time_us=device_time_us, job_id=job_id,
                         received_unix_ns=received_unix_ns).model()


_STATE_NAMES = {int(state): device_state_name(state) for state in DeviceState}


# --------------------------------------------------------------------------
# event: faults, state changes, job transitions, ... (``rehap/<id>/event``)


class _Event(_Published):
    topic: Literal["event"] = "event"
    device_time_us: int | None = None  # when the device saw it, if it came from the device
    event_index: int | None = None  # the device's event_index (gaps = lost device events)
    message: str = ""  # one line for people (the monitor prints it)


class FaultEvent(_Event):
    """The device latched a fault (motors are off)."""

    kind: Literal["fault"] = "fault"
    fault: FaultInfo
    femur_deg: float | None = None
    tibia_deg: float | None = None


class StateChangeEvent(_Event):
    """The device's state changed (seen in reports or heartbeats)."""

    kind: Literal["state_change"] = "state_change"
    previous: DeviceStateName | None
    current: DeviceStateName


class JobTransitionEvent(_Event):
    """A job changed state; ``reason`` says why for failed / interrupted / refused moves."""

    kind: Literal["job_transition"] = "job_transition"
    job_id: str | None = None
    previous: JobState | None
    current: JobState
    reason: str | None = None


class ResistanceEvent(_Event):
    """The device felt the patient resist (spasm) on these links."""

    kind: Literal["resistance"] = "resistance"
    femur: bool
    tibia: bool
    femur_deg: float
    tibia_deg: float


class HoldReachedEvent(_Event):
    kind: Literal["hold_reached"] = "hold_reached"
    femur_deg: float
    tibia_deg: float


class SegmentCompletedEvent(_Event):
    kind: Literal["segment_completed"] = "segment_completed"
    segment_id: int


class CommandRejectedEvent(_Event):
    """The device refused a delivered command (protocol RejectReason)."""

    kind: Literal["command_rejected"] = "command_rejected"
    rejected_type: int
    reason: str  # RejectReason name, lower case
    detail: int = 0


class PositionSetEvent(_Event):
    """A ``set_position`` took effect: the device now takes the links to be
    at ``femur_deg`` / ``tibia_deg``; ``*_was_deg`` is what it believed before."""

    kind: Literal["position_set"] = "position_set"
    femur_deg: float
    tibia_deg: float
    femur_was_deg: float
    tibia_was_deg: float


class DiscomfortEvent(_Event):
    """The patient (or therapist) pressed "stop, it hurts"."""

    kind: Literal["discomfort"] = "discomfort"
    issued_by: str | None = None


class ConnectionEvent(_Event):
    """The gateway's serial link to the device: connected (with the device's
    identity), lost, or a reset seen (new boot id)."""

    kind: Literal["connection"] = "connection"
    status: Literal["connected", "lost", "device_reset", "protocol_mismatch"]
    boot_id: int | None = None
    firmware_version: str | None = None
    serial_url: str | None = None
    position_valid: bool | None = None  # connected: did the device know its joint angles


class CommandEvent(_Event):
    """A command the gateway received on ``cmd`` and what it answered: the
    run's record says who held, resumed or stopped it, and when."""

    kind: Literal["command"] = "command"
    command: str
    status: Literal["accepted", "refused"]
    refusal: str | None = None
    reason: str | None = None
    request_id: str | None = None
    issued_by: str | None = None


Event = Annotated[
    Union[
        CommandEvent,
        FaultEvent,
        StateChangeEvent,
        JobTransitionEvent,
        ResistanceEvent,
        HoldReachedEvent,
        SegmentCompletedEvent,
        CommandRejectedEvent,
        DiscomfortEvent,
        ConnectionEvent,
        PositionSetEvent,
    ],
    Field(discriminator="kind"),
]


# --------------------------------------------------------------------------
# job: progress of the running job (``rehap/<id>/job``), at each report and each transition


class JobProgress(_Published):
    topic: Literal["job"] = "job"
    job_id: str  # type: ignore[assignment]  # always set here
    state: JobState
    progress: float = Field(ge=0.0, le=1.0)  # executed device time / total duration
    elapsed_s: float = Field(ge=0.0)  # executed device time (holds do not count)
    remaining_s: float = Field(ge=0.0)
    total_s: float = Field(ge=0.0)
    segment_id: int = 0  # executing segment
    segments_total: int = 0
    reason: str | None = None  # for failed / interrupted / cancelled


# --------------------------------------------------------------------------
# cmd: queryable ``rehap/<id>/cmd``; the query payload is a Command, the reply a CommandReply


class _Command(_Model):
    model_config = ConfigDict(extra="forbid")  # a misspelt field in a command is an error, not ignored

    request_id: str | None = None  # echoed in the reply
    issued_by: str | None = None  # who (webapp user, "monitor", ...), for the record


class StartJob(_Command):
    command: Literal["start_job"] = "start_job"
    routine: str  # routine text (rehap_routines language)
    limits: Limits  # the patient's range of motion and speed limits
    controller: Literal["paper", "rehap"] = "rehap"
    #: the job's id if given: globally unique (the webapp sends a UUID), a job
    #: id this gateway has used is refused; absent: ``job-<instance>-<n>``
    job_id: str | None = Field(default=None, pattern=JOB_ID_PATTERN)
    patient_height_m: float = Field(default=1.75, gt=0.5, lt=2.5)
    patient_weight_kg: float = Field(default=75.0, gt=10.0, lt=300.0)
    resistance_sensitivity: float = Field(default=0.5, ge=0.0, le=1.0)

    def controller_enum(self) -> Controller:
        return Controller[self.controller.upper()]


class Hold(_Command):
    command: Literal["hold"] = "hold"
    job_id: str | None = None  # if given: refused (no_job / wrong_state) unless it is the job running now


class Resume(_Command):
    command: Literal["resume"] = "resume"
    job_id: str | None = None  # as Hold's


class Cancel(_Command):
    command: Literal["cancel"] = "cancel"
    job_id: str | None = None  # as Hold's


class JobStatus(_Command):
    """Read-only: the reply's ``job_id`` is the job running now (None: none)
    and ``detail`` says what this gateway process knows of ``job_id``
    (``{"job": {"job_id", "state", "reason"} | None, "running": ...}``).
    It never acts and is not recorded."""

    command: Literal["job_status"] = "job_status"
    job_id: str | None = None


class Estop(_Command):
    command: Literal["estop"] = "estop"


class ClearFault(_Command):
    command: Literal["clear_fault"] = "clear_fault"
    fault_code: int = Field(ge=1, le=0xFFFF)  # must be the latched one (the device checks)


class Discomfort(_Command):
    command: Literal["discomfort"] = "discomfort"


class Jog(_Command):
    """Capture mode: move towards these targets (None = keep that link);
    rate-limited to ``limits``' speeds; also a keep-alive."""

    command: Literal["jog"] = "jog"
    femur_deg: float | None = Field(default=None, allow_inf_nan=False)
    tibia_deg: float | None = Field(default=None, allow_inf_nan=False)
    limits: Limits | None = None  # the patient's; the gateway's defaults if None
    #: the patient's, for the controller's leg model when the jog starts
    #: (ignored during a jog); None: the gateway's capture-mode settings
    patient_height_m: float | None = Field(default=None, gt=0.5, lt=2.5)
    patient_weight_kg: float | None = Field(default=None, gt=10.0, lt=300.0)


class JogKeepalive(_Command):
    """The dead-man: without a jog or keep-alive for 500 ms the device holds."""

    command: Literal["jog_keepalive"] = "jog_keepalive"


class SetPosition(_Command):
    """Re-reference the joint angles: the therapist confirmed the leg is at
    these angles now (after a position loss: an encoder fault, a reset).
    Only with no job, the device LOCKED, both inside the device envelope."""

    command: Literal["set_position"] = "set_position"
    femur_deg: float = Field(allow_inf_nan=False)
    tibia_deg: float = Field(allow_inf_nan=False)


Command = Annotated[
    Union[StartJob, Hold, Resume, Cancel, Estop, ClearFault, Discomfort, Jog, JogKeepalive, SetPosition, JobStatus],
    Field(discriminator="command"),
]

RefusalCode = Literal[
    "invalid_request",  # the payload is not a valid command (reason has pydantic's message)
    "wrong_state",  # not allowed in the device's or the job's current state
    "job_active",  # a job is already queued/running/held on this device
    "no_job",  # hold/resume/cancel with no job
    "routine_error",  # the routine does not parse/compile
    "out_of_limits",  # the routine or jog target breaks the limits
    "not_connected",  # no device on the link
    "device_rejected",  # the device refused it (reason names RejectReason)
    "position_unknown",  # the device does not know its joint angles: set_position first
    "timeout",  # no answer in time (set by the client, never sent by the gateway)
    "internal_error",
]


class CommandReply(_Model):
    """``accepted``, or ``refused`` with a machine code and a sentence for people."""

    command: str  # the command's name, echoed ("unknown" if it did not parse)
    status: Literal["accepted", "refused"]
    refusal: RefusalCode | None = None
    reason: str | None = None
    request_id: str | None = None
    job_id: str | None = None  # start_job: the job's id; others: the job acted on
    device_id: str = ""
    detail: dict[str, Any] = Field(default_factory=dict)  # e.g. {"errors": [...]} for routine_error

    @property
    def accepted(self) -> bool:
        return self.status == "accepted"

    @classmethod
    def accept(cls, request: Any, **fields: Any) -> "CommandReply":
        return cls(
            command=getattr(request, "command", "unknown"),
            status="accepted",
            request_id=getattr(request, "request_id", None),
            **fields,
        )

    @classmethod
    def refuse(cls, request: Any, refusal: RefusalCode, reason: str, **fields: Any) -> "CommandReply":
        return cls(
            command=getattr(request, "command", "unknown") if request is not None else "unknown",
            status="refused",
            refusal=refusal,
            reason=reason,
            request_id=getattr(request, "request_id", None),
            **fields,
        )


# --------------------------------------------------------------------------
# history: queryable ``rehap/<id>/history`` (backfill)

Record = Annotated[Union[State, Event, JobProgress], Field(discriminator="topic")]

MAX_HISTORY_LIMIT = 10_000


class HistoryQuery(_Model):
    """Records with ``after_seq < seq <= until_seq`` (oldest first), at most ``limit``."""

    model_config = ConfigDict(extra="forbid")

    after_seq: int = Field(default=0, ge=0)
    until_seq: int | None = Field(default=None, ge=0)
    limit: int = Field(default=2000, ge=1, le=MAX_HISTORY_LIMIT)
    topics: list[Literal["state", "event", "job"]] | None = None  # None = all three
    job_id: str | None = None  # only records made during this job


class HistoryReply(_Model):
    device_id: str
    api_version: int = API_VERSION
    records: list[Record] = Field(default_factory=list)
    first_seq: int = 0  # oldest seq still retained (0 = nothing recorded)
    last_seq: int = 0  # newest seq recorded
    more: bool = False  # the limit cut the answer: ask again after records[-1].seq
    error: str | None = None  # the query was invalid (records is then empty)


# --------------------------------------------------------------------------
# parsing

_EVENT_ADAPTER: TypeAdapter[Any] = TypeAdapter(Event)
_COMMAND_ADAPTER: TypeAdapter[Any] = TypeAdapter(Command)
_RECORD_ADAPTER: TypeAdapter[Any] = TypeAdapter(Record)


def parse_event(data: bytes | str) -> Any:
    """JSON -> the right event class."""
    return _EVENT_ADAPTER.validate_json(data)


def parse_command(data: bytes | str) -> Any:
    """JSON -> the right command class; raises pydantic.ValidationError."""
    return _COMMAND_ADAPTER.validate_json(data)


def parse_record(data: bytes | str | dict[str, Any]) -> Any:
    """JSON (or a dict) -> State, an event, or JobProgress."""
    if isinstance(data, dict):
        return _RECORD_ADAPTER.validate_python(data)
    return _RECORD_ADAPTER.validate_json(data)
