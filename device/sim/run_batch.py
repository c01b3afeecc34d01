#!/usr/bin/env python3
"""Run a rehap-sim batch scenario whose motion is written in the routine language.

    device/sim/run_batch.py SCENARIO.json [--csv FILE] [--sim PATH] [-- extra rehap-sim args]

The C++ simulator does not parse routines: this wrapper compiles the
scenario's "routine" with the installed rehap_routines package (the same
compiler the gateway uses), against the scenario's "limits" (the patient's
range and safe speed; default: the envelope at the default 10 deg/s) and
"start" pose, writes the segments into a copy of the scenario and runs
`rehap-sim --batch` on it. The result (one JSON object) goes to stdout.

Importable: `run(scenario_dict, sim=..., csv=None, extra=())` returns the
result as a dict.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import subprocess
import sys
import tempfile
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
CANDIDATES = [
    os.environ.get("REHAP_SIM_BIN", ""),
    str(REPO / "build" / "device" / "rehap-sim"),
    "/tmp/build-sim/rehap-sim",
]


def find_sim(explicit: str | None = None) -> str:
    for path in [explicit or ""] + CANDIDATES:
        if path and os.access(path, os.X_OK):
            return path
    found = shutil.which("rehap-sim")
    if found:
        return found
    raise SystemExit("rehap-sim not found: build it (make device) or set REHAP_SIM_BIN")


def compile_segments(scenario: dict) -> list[dict]:
    """The scenario's routine as device segments (rehap_routines)."""
    from rehap_routines import DEFAULT_LIMITS, Limits, Pose, check

    limits = DEFAULT_LIMITS
    if "limits" in scenario:
        merged = DEFAULT_LIMITS.model_dump()
        for link, values in scenario["limits"].items():
            merged[link].update({k: float(v) for k, v in values.items()})
        limits = Limits.model_validate(merged)
    start = scenario.get("start", {})
    pose = Pose(float(start.get("femur_deg", 0.0)), float(start.get("tibia_deg", 0.0)))
    compiled = check(scenario["routine"], "<scenario>", limits, pose)
    return [
        {
            "duration_ms": s.duration_ms,
            "femur_start_deg": s.femur_start_deg,
            "femur_end_deg": s.femur_end_deg,
            "tibia_start_deg": s.tibia_start_deg,
            "tibia_end_deg": s.tibia_end_deg,
        }
        for s in compiled.segments
    ]


def prepare(scenario: dict) -> dict:
    """A copy of the scenario with "segments" compiled from "routine" and the
    limits made explicit (the device is configured with the same ones)."""
    out = dict(scenario)
    if "routine" in out and "segments" not in out:
        out["segments"] = compile_segments(out)
        out.setdefault("start", {"femur_deg": 0.0, "tibia_deg": 0.0})
    if "limits" not in out:
        from rehap_routines import DEFAULT_LIMITS

        out["limits"] = DEFAULT_LIMITS.model_dump()
    return out


def run(scenario: dict, sim: str | None = None, csv: str | None = None, extra: tuple[str, ...] = ()) -> dict:
    prepared = prepare(scenario)
    with tempfile.NamedTemporaryFile("w", suffix=".json", delete=False) as f:
        json.dump(prepared, f)
        path = f.name
    try:
        cmd = [find_sim(sim), "--batch", path, *(["--csv", csv] if csv else []), *extra]
        proc = subprocess.run(cmd, capture_output=True, text=True, check=False)
        if proc.returncode != 0:
            raise RuntimeError(f"rehap-sim failed ({proc.returncode}): {proc.stderr.strip()}")
        return json.loads(proc.stdout)
    finally:
        os.unlink(path)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("scenario")
    parser.add_argument("--csv")
    parser.add_argument("--sim", help="the rehap-sim binary (default: build/device/rehap-sim)")
    parser.add_argument("extra", nargs="*", help="more rehap-sim arguments, after --")
    args = parser.parse_args(argv)
    scenario = json.loads(Path(args.scenario).read_text())
    try:
        result = run(scenario, args.sim, args.csv, tuple(args.extra))
    except Exception as e:  # noqa: BLE001 - one line for the user
        print(f"run_batch: {e}", file=sys.stderr)
        return 1
    print(json.dumps(result))
    return 0


if __name__ == "__main__":
    sys.exit(main())
