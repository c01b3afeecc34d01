"""Writes ``fault_codes.py`` from ``device/core/safety/faults.json``.

The fault codes are defined once, in that JSON file (the firmware's
``faults.hpp`` mirrors it the same way). The gateway gets them as a
generated module rather than by reading the JSON at run time: a path from
the installed package back into the repository breaks as soon as the
package is installed anywhere but an editable checkout, and a build-time
copy into package data needs a custom build step and still goes stale in
an editable install. A generated module works however the package is
installed, is plain to read and review, and
``tests/gateway/test_protocol_faults.py`` fails when it differs by one
byte from what this script would write from the JSON.

Run from the repository root after changing faults.json::

    python -m rehap_gateway.protocol.faults_gen device/core/safety/faults.json
"""

from __future__ import annotations

import json
import pathlib
import sys

TARGET = pathlib.Path(__file__).with_name("fault_codes.py")
SOURCE = "device/core/safety/faults.json"


def render(faults_json: str) -> str:
    """The text of ``fault_codes.py`` for the given faults.json content."""
    faults = json.loads(faults_json)["faults"]
    lines = [
        f'"""The device\'s fault codes, generated from {SOURCE}: do not edit.',
        "",
        "Regenerate with ``python -m rehap_gateway.protocol.faults_gen",
        f'{SOURCE}``; use them through ``faults.py``."""',
        "",
        "from enum import IntEnum",
        "",
        '__all__ = ["FAULT_TABLE", "FaultCode"]',
        "",
        "",
        "class FaultCode(IntEnum):",
        '    """A latched fault as state_report.fault_code and fault_raised carry it."""',
        "",
    ]
    lines += [f"    {fault['name'].upper()} = {int(fault['code'])}" for fault in faults]
    lines += ["", "", "# code: (name, summary, threshold, clears_when)", "FAULT_TABLE = {"]
    for fault in faults:
        text = ", ".join(repr(fault[key]) for key in ("name", "summary", "threshold", "clears_when"))
        lines.append(f"    {int(fault['code'])}: ({text}),")
    lines.append("}")
    return "\n".join(lines) + "\n"


def main(argv: list[str]) -> int:
    if len(argv) != 1:
        print(f"usage: python -m rehap_gateway.protocol.faults_gen {SOURCE}", file=sys.stderr)
        return 2
    TARGET.write_text(render(pathlib.Path(argv[0]).read_text(encoding="utf-8")), encoding="utf-8")
    print(f"wrote {TARGET}")
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
