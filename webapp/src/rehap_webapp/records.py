"""A gateway record as the webapp reads it: the JSON payload as published, parsed once.

Each device's ~110 records a second go to the recorder, the device views and
the live push. Building the gateway's pydantic models for each (twice, one
per subscription) was most of the webapp's cost per device, and all three
readers need only a few fields and the payload itself: the recorder stores it
as it came (the gateway writes it as the model would, ``live_state.py``), the
live push forwards it. :func:`parse_live` checks exactly the fields they use
(a payload that does not pass is skipped, so the follower refills that
``seq`` from history); :meth:`GatewayRecord.model` gives the pydantic model
for a reader that wants it (an API answer), once per record.
"""

from __future__ import annotations

import math
from typing import Any

from pydantic_core import from_json

from rehap_gateway.api.models import parse_record

__all__ = ["GatewayRecord", "from_history", "parse_live"]

TOPICS = frozenset({"state", "event", "job"})
LINK_FIELDS = ("reference_deg", "position_deg", "velocity_deg_s")


def _number(value: Any) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


def _integer(value: Any) -> bool:
    return isinstance(value, int) and not isinstance(value, bool)


def _text(value: Any) -> bool:
    return value is None or isinstance(value, str)


class GatewayRecord:
    """``data``: the payload's JSON object; ``payload``: its text as published."""

    __slots__ = ("data", "payload", "_model")

    def __init__(self, data: dict[str, Any], payload: str, model: Any = None) -> None:
        self.data = data
        self.payload = payload
        self._model = model

    @property
    def seq(self) -> int:
        return self.data["seq"]

    @property
    def topic(self) -> str:
        return self.data["topic"]

    @property
    def device_id(self) -> str:
        return self.data["device_id"]

    @property
    def job_id(self) -> str | None:
        return self.data.get("job_id")

    @property
    def kind(self) -> str | None:
        return self.data.get("kind")

    @property
    def state(self) -> str | None:
        return self.data.get("state")

    def model(self) -> Any:
        """The gateway's pydantic model of this record (built on first use; ValueError if it does not validate)."""
        if self._model is None:
            self._model = parse_record(self.payload)
        return self._model

    def __repr__(self) -> str:
        return f"GatewayRecord({self.payload})"


def parse_live(payload: bytes) -> GatewayRecord:
    """A live payload; ValueError saying what is wrong if a field the webapp stores or reads is missing or of the wrong type."""
    data = from_json(payload)  # pydantic-core's parser: a quarter of json.loads' time for a state
    if not isinstance(data, dict):
        raise ValueError("a record must be a JSON object")
    topic, seq = data.get("topic"), data.get("seq")
    if topic not in TOPICS:
        raise ValueError(f"topic {topic!r} is not one of {sorted(TOPICS)}")
    if not _integer(seq) or seq < 1:
        raise ValueError(f"seq {seq!r} is not a positive integer")
    if not isinstance(data.get("device_id"), str) or not _text(data.get("job_id")):
        raise ValueError("device_id must be text, and job_id text or null")
    if not _number(data.get("gateway_time_s")):
        raise ValueError("gateway_time_s must be a number")
    device_time_us = data.get("device_time_us")
    if device_time_us is not None and not _integer(device_time_us):
        raise ValueError("device_time_us must be an integer or null")
    if topic == "state":
        if not isinstance(data.get("state"), str):
            raise ValueError("a state's state must be text")
        for link in ("femur", "tibia"):
            fields = data.get(link)
            if not isinstance(fields, dict) or not all(_number(fields.get(name)) for name in LINK_FIELDS):
                raise ValueError(f"a state's {link} must have the numbers {', '.join(LINK_FIELDS)}")
    elif topic == "job":
        if not isinstance(data.get("state"), str) or not _number(data.get("progress")) or not _text(data.get("reason")):
            raise ValueError("a job's progress needs state (text), progress (a number) and reason (text or null)")
    else:
        if not isinstance(data.get("kind"), str):
            raise ValueError("an event's kind must be text")
        if data["kind"] == "job_transition" and (not isinstance(data.get("current"), str) or not _text(data.get("reason"))):
            raise ValueError("a job transition needs current (text) and reason (text or null)")
    return GatewayRecord(data, payload.decode("utf-8"))


def from_history(model: Any) -> GatewayRecord:
    """A record from the gateway's ``history`` (already a validated model): stored as the model writes it."""
    text = model.model_dump_json()
    return GatewayRecord(from_json(text), text, model)
