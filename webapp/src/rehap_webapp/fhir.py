"""A run as an HL7 FHIR R4 Bundle (``collection``) for the clinic's health record.

- ``Patient``: the clinic's record number (``identifier``) and name;
- ``Device``: the rehabilitator, identified by its device id;
- ``Procedure``: the session (SNOMED CT 710830005 "Assessment of passive
  range of motion", as in FHIR's physical-therapy example), its period, status
  and the device used;
- one ``Observation`` per link: the range of motion reached, in UCUM ``deg``,
  with the smallest and largest angle as components.

LOINC's knee range-of-motion codes were not verified against loinc.org, so
the observations carry text codes (and a SNOMED CT body site) rather than a
LOINC code that might be the wrong one. The resources used here are the same
in R4 and R4B; the tests validate the bundle with ``fhir.resources.R4B``.
"""

from __future__ import annotations

import uuid
from datetime import datetime, timezone
from typing import Any

from .db.models import Patient, Run

__all__ = ["run_bundle"]

SNOMED = "http://snomed.info/sct"
UCUM = "http://unitsofmeasure.org"
OBSERVATION_CATEGORY = "http://terminology.hl7.org/CodeSystem/observation-category"
_BODY_SITE = {"femur": ("24136001", "Hip joint structure"), "tibia": ("49076000", "Knee joint structure")}
_PROCEDURE_STATUS = {"completed": "completed", "cancelled": "stopped", "failed": "stopped", "interrupted": "stopped",
                     "queued": "preparation", "running": "in-progress", "held": "on-hold"}


def _when(seconds: float | None) -> str | None:
    return None if seconds is None else datetime.fromtimestamp(seconds, tz=timezone.utc).isoformat()


def _deg(value: float) -> dict[str, Any]:
    return {"value": round(value, 2), "unit": "deg", "system": UCUM, "code": "deg"}


def _urn() -> str:
    return f"urn:uuid:{uuid.uuid4()}"


def run_bundle(run: Run, patient: Patient, report: dict[str, Any], routine_name: str) -> dict[str, Any]:
    patient_url, device_url, procedure_url = _urn(), _urn(), _urn()
    period = {k: v for k, v in (("start", _when(run.created_s)), ("end", _when(run.ended_s))) if v}
    final = run.state in ("completed", "cancelled", "failed", "interrupted")
    patient_resource: dict[str, Any] = {
        "resourceType": "Patient",
        "name": [{"text": patient.name}],
    }
    if patient.identifier:
        patient_resource["identifier"] = [{"value": patient.identifier}]
    device = {
        "resourceType": "Device",
        "identifier": [{"system": "urn:rehap:device", "value": run.device_id}],
        "deviceName": [{"name": "Rehap passive lower-limb rehabilitation robot", "type": "user-friendly-name"}],
        "type": {"text": "Passive lower-limb rehabilitation robot (hip and knee)"},
        "status": "active",
    }
    procedure: dict[str, Any] = {
        "resourceType": "Procedure",
        "identifier": [{"system": "urn:rehap:run", "value": run.job_id}],
        "status": _PROCEDURE_STATUS.get(run.state, "unknown"),
        "code": {"coding": [{"system": SNOMED, "code": "710830005", "display": "Assessment of passive range of motion"}],
                 "text": "Passive range-of-motion exercise on the Rehap robot"},
        "subject": {"reference": patient_url},
        "performedPeriod": period,
        "usedReference": [{"reference": device_url}],
        "note": [{"text": f"routine {routine_name!r} version {run.routine_version}, controller {run.controller}, "
                          f"{report['repetitions']} repetitions, {report['executed_s']:.1f} s executed of "
                          f"{run.planned_s:.1f} s planned, {len(report['faults'])} faults"}],
    }
    if run.state in ("cancelled", "failed", "interrupted") and run.reason:
        procedure["statusReason"] = {"text": run.reason}
    entries = [(patient_url, patient_resource), (device_url, device), (procedure_url, procedure)]
    for link, summary in report["links"].items():
        if summary["range_deg"] is None:
            continue
        code, display = _BODY_SITE[link]
        joint = "hip" if link == "femur" else "knee"
        entries.append((_urn(), {
            "resourceType": "Observation",
            "status": "final" if final else "preliminary",
            "category": [{"coding": [{"system": OBSERVATION_CATEGORY, "code": "exam", "display": "Exam"}]}],
            "code": {"text": f"{patient.side} {joint} passive range of motion reached"},
            "subject": {"reference": patient_url},
            "partOf": [{"reference": procedure_url}],
            "device": {"reference": device_url},
            "effectivePeriod": period,
            "bodySite": {"coding": [{"system": SNOMED, "code": code, "display": display}], "text": f"{patient.side} {joint}"},
            "valueQuantity": _deg(summary["range_deg"]),
            "component": [
                {"code": {"text": f"smallest {joint} angle reached"}, "valueQuantity": _deg(summary["min_deg"])},
                {"code": {"text": f"largest {joint} angle reached"}, "valueQuantity": _deg(summary["max_deg"])},
            ],
        }))
    return {
        "resourceType": "Bundle",
        "type": "collection",
        "timestamp": datetime.now(tz=timezone.utc).isoformat(),
        "entry": [{"fullUrl": url, "resource": resource} for url, resource in entries],
    }
