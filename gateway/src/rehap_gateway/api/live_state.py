"""The ``state`` message as the gateway makes it, 100 times a second.

:class:`~.models.State` is the documented schema of ``rehap/<id>/state``;
building one per device report (validating a nested dict, three pydantic
``__setattr__`` for ``seq`` and ``device_id``, then serialising the model)
was the largest Python item left on the report path. :class:`LiveState`
carries the same fields as plain slots and writes its JSON from a dict laid
out in the model's field order with pydantic-core's own ``to_json``, so the
floats, strings and nulls come out byte for byte as
``State.model_dump_json()`` would write them
(tests/gateway/test_live_state.py checks that for many random reports and
that the JSON validates as a ``State``). :meth:`LiveState.model` builds the
``State`` for whoever wants the model.

It is what the device service emits for every report and what the recorder
stamps (``seq``, ``device_id``) and serialises, like any other message.
"""

from __future__ import annotations

import time
from typing import Any

from pydantic_core import to_json

from .models import _STATE_NAMES, State, fault_info

__all__ = ["LiveState"]

_FAULTS: dict[int, dict[str, Any]] = {}  # fault code -> its FaultInfo as a dict (a handful of codes)


def _fault(code: int) -> dict[str, Any]:
    fault = _FAULTS.get(code)
    if fault is None:
        info = fault_info(code)
        assert info is not None
        fault = _FAULTS[int(code)] = info.model_dump()
    return fault


class LiveState:
    """One device report as a ``state`` message. ``report`` is the
    protocol's ``StateReport`` (immutable); the rest is what the gateway
    adds. ``seq`` and ``device_id`` are stamped by the recorder."""

    __slots__ = ("report", "device_id", "seq", "gateway_time_s", "job_id", "device_time_us", "received_unix_ns")
    topic = "state"
    kind = None  # not an event

    def __init__(self, report: Any, *, device_id: str = "", device_time_us: int | None = None,
                 job_id: str | None = None, received_unix_ns: int | None = None,
                 gateway_time_s: float | None = None) -> None:
        self.report = report
        self.device_id = device_id
        self.seq = 0
        self.gateway_time_s = time.time() if gateway_time_s is None else gateway_time_s
        self.job_id = job_id
        self.device_time_us = report.device_time_us if device_time_us is None else device_time_us
        self.received_unix_ns = time.time_ns() if received_unix_ns is None else received_unix_ns

    def as_dict(self) -> dict[str, Any]:
        """The model's fields, in its order (``State.model_dump()``'s shape)."""
        r = self.report
        return {
            "device_id": self.device_id,
            "seq": self.seq,
            "gateway_time_s": self.gateway_time_s,
            "job_id": self.job_id,
            "topic": "state",
            "device_time_us": self.device_time_us,
            "received_unix_ns": self.received_unix_ns,
            "state": _STATE_NAMES[r.state],
            "fault": _fault(r.fault_code) if r.fault_code else None,
            "queue_credits": r.queue_credits,
            "segment_id": r.segment_id,
            "segment_elapsed_ms": r.segment_elapsed_ms,
            "last_completed_segment_id": r.last_completed_segment_id,
            "config_crc": r.config_crc,
            "femur": {"reference_deg": r.femur_reference_deg, "position_deg": r.femur_position_deg,
                      "velocity_deg_s": r.femur_velocity_deg_s, "output_duty": r.femur_output_duty},
            "tibia": {"reference_deg": r.tibia_reference_deg, "position_deg": r.tibia_position_deg,
                      "velocity_deg_s": r.tibia_velocity_deg_s, "output_duty": r.tibia_output_duty},
            "position_valid": bool(r.position_valid),
        }

    def to_json_bytes(self) -> bytes:
        """Exactly ``self.model().model_dump_json().encode()``, without the model."""
        return to_json(self.as_dict(), inf_nan_mode="null")  # the models' ser_json_inf_nan default

    def model(self) -> State:
        return State.model_validate(self.as_dict())

    def __repr__(self) -> str:
        return f"LiveState(seq={self.seq}, device_id={self.device_id!r}, job_id={self.job_id!r}, report={self.report!r})"
