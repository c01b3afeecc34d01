"""Fault codes: defined once in device/core/safety/faults.json, reaching
Python as the generated fault_codes.py, which must be exactly what
faults_gen would write from the JSON today."""

from __future__ import annotations

import json
import pathlib

from rehap_gateway.protocol import FAULTS, FaultCode, describe_fault, fault_name
from rehap_gateway.protocol import fault_codes, faults_gen

FAULTS_JSON = pathlib.Path(__file__).parents[2] / "device/core/safety/faults.json"


def test_generated_fault_module_is_what_faults_json_gives_today():
    expected = faults_gen.render(FAULTS_JSON.read_text(encoding="utf-8"))
    actual = pathlib.Path(fault_codes.__file__).read_text(encoding="utf-8")
    assert actual == expected, (
        "fault_codes.py is stale: run `python -m rehap_gateway.protocol.faults_gen device/core/safety/faults.json`"
    )


def test_every_fault_in_the_json_is_known_by_code_and_name():
    for entry in json.loads(FAULTS_JSON.read_text(encoding="utf-8"))["faults"]:
        fault = describe_fault(entry["code"])
        assert (fault.name, fault.summary, fault.threshold, fault.clears_when) == (
            entry["name"], entry["summary"], entry["threshold"], entry["clears_when"])
        assert FaultCode[entry["name"].upper()] == entry["code"] and fault.known


def test_codes_the_firmware_names_mean_the_same_here():
    assert FaultCode.NONE == 0 and FaultCode.EMERGENCY_STOP == 1 and FaultCode.HOST_SILENCE == 11
    assert fault_name(5) == "following_error" and len(FAULTS) == len(FaultCode)


def test_a_code_from_a_newer_device_is_described_as_unknown_not_refused():
    fault = describe_fault(0x0203)
    assert fault.name == "unknown" and not fault.known and "515" in fault.summary
