"""The device's fault codes, for people and for code.

To the protocol a fault code is an opaque ``u16`` (``state_report.fault_code``,
``fault_raised.fault_code``, ``clear_fault.fault_code``); their meaning is
core/safety's, defined once in ``device/core/safety/faults.json`` and
explained in ``device/FAULTS.md``. ``fault_codes.py`` is generated from that
file (see ``faults_gen.py`` for why generated and how), and this module
gives it a typed face.

A device newer than this gateway may report a code not in the table:
:func:`describe_fault` never raises, it describes such a code as unknown,
and the fault is still a fault (the device latched it; the gateway must
treat it as one).
"""

from __future__ import annotations

from dataclasses import dataclass

from .fault_codes import FAULT_TABLE, FaultCode

__all__ = ["FAULTS", "Fault", "FaultCode", "describe_fault", "fault_name"]


@dataclass(frozen=True, slots=True)
class Fault:
    code: int
    name: str  # snake_case, as in faults.json and the C++ fault_name()
    summary: str
    threshold: str
    clears_when: str

    @property
    def known(self) -> bool:
        return self.code in FAULTS


FAULTS: dict[int, Fault] = {code: Fault(code, *text) for code, text in FAULT_TABLE.items()}


def describe_fault(code: int) -> Fault:
    """The fault ``code`` names; an "unknown" one if this table lacks it."""
    fault = FAULTS.get(code)
    if fault is None:
        return Fault(code, "unknown", f"Fault code {code}, unknown to this gateway.", "-", "-")
    return fault


def fault_name(code: int) -> str:
    """``"following_error"`` for 5; ``"unknown"`` for a code not in the table."""
    return describe_fault(code).name
