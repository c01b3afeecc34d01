"""The gateway's Zenoh key expressions, defined once.

Every device's keys live under ``rehap/<device_id>/``:

============================  ===========================================
``rehap/<id>/state``          publication: every state report (100 Hz, or --report-hz)
``rehap/<id>/states``         publication: the state payloads in batches (NDJSON, ~10 Hz)
``rehap/<id>/event``          publication: faults, state changes, job transitions, ...
``rehap/<id>/job``            publication: job progress
``rehap/<id>/cmd``            queryable: a Command in, a CommandReply out
``rehap/<id>/history``        queryable: a HistoryQuery in, a HistoryReply out
``rehap/<id>/alive``          liveliness token, held while the gateway runs
============================  ===========================================

``rehap/*/alive`` lists every device present. A device id is one chunk
of a key expression: letters, digits, ``-``, ``_`` and ``.`` only.
"""

from __future__ import annotations

import re
from dataclasses import dataclass

__all__ = ["ROOT", "DeviceKeys", "device_id_from_key", "validate_device_id", "ALL_ALIVE"]

ROOT = "rehap"
ALL_ALIVE = f"{ROOT}/*/alive"
_DEVICE_ID = re.compile(r"^[A-Za-z0-9][A-Za-z0-9._-]{0,63}$")


def validate_device_id(device_id: str) -> str:
    """The id itself, or ValueError saying why it cannot be a key chunk."""
    if not _DEVICE_ID.match(device_id):
        raise ValueError(
            f"device id {device_id!r} is not valid: use 1-64 letters, digits, '.', '-' or '_', "
            "starting with a letter or digit"
        )
    return device_id


@dataclass(frozen=True, slots=True)
class DeviceKeys:
    device_id: str

    def __post_init__(self) -> None:
        validate_device_id(self.device_id)

    @property
    def prefix(self) -> str:
        return f"{ROOT}/{self.device_id}"

    @property
    def state(self) -> str:
        return f"{self.prefix}/state"

    @property
    def states(self) -> str:
        return f"{self.prefix}/states"

    @property
    def event(self) -> str:
        return f"{self.prefix}/event"

    @property
    def job(self) -> str:
        return f"{self.prefix}/job"

    @property
    def cmd(self) -> str:
        return f"{self.prefix}/cmd"

    @property
    def history(self) -> str:
        return f"{self.prefix}/history"

    @property
    def alive(self) -> str:
        return f"{self.prefix}/alive"


def device_id_from_key(key: str) -> str | None:
    """``"rehap/rig-1/alive"`` -> ``"rig-1"``; None if not a rehap key."""
    parts = str(key).split("/")
    if len(parts) >= 3 and parts[0] == ROOT:
        return parts[1]
    return None
