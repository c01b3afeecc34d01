#!/usr/bin/env python3
"""Tracking benchmark: both controllers on the same plant (rehap-sim batch).

    bench/tracking/run.py [--sim PATH] [--jobs N] [--quick] [--json FILE]

Tests (routines compiled by rehap_routines at the patient's safe speed,
10 deg/s peak, so every move is a smooth trajectory):
  femur_ascending   paper §3.2: a90 from (0, 0), knee straight, then d3
  tibia_descending  paper §3.2: b0 from (90, 90) (thigh vertical: the shank
                    rises from level to vertical), then d3
  combined          t moves over the full range, both links at once, d2
                    after each: (0,0) (60,90) (110,130) (90,0) (30,60) (0,0)
Patients 1.50 m / 45 kg, 1.65 m / 60 kg, 1.80 m / 80 kg; controllers
"paper" and "rehap" on the same plant. Then the robustness sweep: the plant's
friction (joint and motor, Coulomb and viscous) and motor constants (Kt = Ke)
off by -30 % / +30 % from what the controller assumes (its compiled
defaults), alone and together, "rehap" only.

Figures per link: steady-state error (|ref - true angle| 1 s after each move
ends; the largest over the moves), RMS and max error while the link's
reference moves. Goal: "rehap" SS <= 0.2 deg and RMS <= 0.5 deg on both
links everywhere, and SS >= 5x lower than "paper".

Runs the plant cannot follow at all (feasibility.py: the torque a moving
link needs at its reference speed exceeds what its motor gives at full
duty, from the plant's own parameters) are printed with the numbers and
left out of the pass count, never silently.
"""

from __future__ import annotations

import argparse
import itertools
import json
import os
import sys
import time
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

REPO = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(REPO / "device" / "sim"))
import run_batch  # noqa: E402

import feasibility  # noqa: E402  (bench/tracking, this script's folder)

PATIENTS = [(1.50, 45.0), (1.65, 60.0), (1.80, 80.0)]
TESTS = {
    "femur_ascending": {"routine": "a90\nd3\n", "start": {"femur_deg": 0.0, "tibia_deg": 0.0}},
    "tibia_descending": {"routine": "b0\nd3\n", "start": {"femur_deg": 90.0, "tibia_deg": 90.0}},
    "combined": {
        "routine": "t24a60b90\nd2\nt14a110b130\nd2\nt34a90b0\nd2\nt16a30b60\nd2\nt16a0b0\nd2\n",
        "start": {"femur_deg": 0.0, "tibia_deg": 0.0},
    },
}
FRICTION = [
    "femur_coulomb_friction_nm", "femur_viscous_friction_nm_s_rad", "tibia_coulomb_friction_nm",
    "tibia_viscous_friction_nm_s_rad", "motor_coulomb_friction_nm", "motor_viscous_friction_nm_s_rad",
]
MOTOR = ["motor_torque_constant_nm_a", "motor_back_emf_v_s_rad"]
GOAL_SS, GOAL_RMS, GOAL_RATIO = 0.2, 0.5, 5.0
# "paper*": the paper's controller with our supervisor's motion monitors
# widened, so that its tracking can be measured at all: it has no integral
# action, lags up to several degrees and pushes hard without moving, which
# our following-error and stall monitors stop within seconds (its rows
# under the firmware's defaults show where). The ratio is taken against
# paper*. The firmware has no such setting; only the batch simulator does.
WIDENED = {"following_min_deg": 45.0, "following_deg_at_vmax": 45.0, "stall_time_ms": 60000,
           "stall_rest_time_ms": 60000, "overspeed_factor": 3.0}


def defaults() -> dict:
    raw = json.loads((REPO / "device" / "sim" / "plant_default.json").read_text())
    return {k: v for k, v in raw.items() if not k.startswith("_")}


def sweep_cases() -> list[tuple[str, dict]]:
    base = defaults()
    cases = []
    for f, m in itertools.product([0.7, 1.0, 1.3], [0.7, 1.0, 1.3]):
        if f == 1.0 and m == 1.0:
            continue
        plant = {k: base[k] * f for k in FRICTION} | {k: base[k] * m for k in MOTOR}
        cases.append((f"friction x{f:g}, motor x{m:g}", plant))
    return cases


def scenario(test: str, patient: tuple[float, float], controller: str, plant: dict | None = None) -> dict:
    widened = controller.endswith("*")
    return {
        "name": test,
        **TESTS[test],
        "patient": {"height_m": patient[0], "weight_kg": patient[1]},
        "controller": controller.rstrip("*"),
        "plant": plant or {},
        "seed": 1,
        **({"safety": WIDENED} if widened else {}),
    }


def fmt(x: float | None) -> str:
    return "   —  " if x is None else f"{x:6.3f}"


def figures(r: dict, link: str) -> tuple[float | None, float | None, float | None]:
    d = r[link]
    ss = d["steady_state_error_deg"] if d["moves_evaluated"] else None
    rms = d["rms_error_deg"] if d["moves"] else None
    mx = d["max_error_deg"] if d["moves"] else None
    return ss, rms, mx


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--sim")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 2)
    parser.add_argument("--quick", action="store_true", help="skip the robustness sweep")
    parser.add_argument("--json", help="write every result here")
    args = parser.parse_args()
    sim = run_batch.find_sim(args.sim)

    jobs = []
    for test, patient, controller in itertools.product(TESTS, PATIENTS, ["paper", "paper*", "rehap"]):
        jobs.append(("nominal", test, patient, controller, None))
    if not args.quick:
        for (label, plant), test, patient in itertools.product(sweep_cases(), TESTS, PATIENTS):
            jobs.append((label, test, patient, "rehap", plant))

    start = time.monotonic()
    with ThreadPoolExecutor(max_workers=args.jobs) as pool:
        results = list(pool.map(lambda j: run_batch.run(scenario(j[1], j[2], j[3], j[4]), sim=sim), jobs))
    wall = time.monotonic() - start

    ok = True
    print("Tracking benchmark (rehap-sim batch; errors in degrees, true angle vs reference)")
    print()
    print(f"{'test':17} {'patient':13} {'ctrl':6} | {'a SS':>6} {'a RMS':>6} {'a max':>6} | {'b SS':>6} {'b RMS':>6} {'b max':>6} | faults")
    nominal = {}
    for job, r in zip(jobs, results):
        label, test, patient, controller, _ = job
        if label != "nominal":
            continue
        a, b = figures(r, "a"), figures(r, "b")
        nominal[(test, patient, controller)] = (a, b, r)
        faults = ",".join(f"{f['name']}@{f['time_s']:.2f}s" for f in r["faults"]) or "-"
        print(f"{test:17} {patient[0]:.2f}m/{patient[1]:.0f}kg   {controller:6} | {fmt(a[0])} {fmt(a[1])} {fmt(a[2])} | {fmt(b[0])} {fmt(b[1])} {fmt(b[2])} | {faults}")

    print()
    print("Steady-state error ratio paper* / rehap (goal >= 5x), per link where the link moves:")
    for test, patient in itertools.product(TESTS, PATIENTS):
        pa, pb, pr = nominal[(test, patient, "paper*")]
        ra, rb, rr = nominal[(test, patient, "rehap")]
        parts = []
        for name, p, q in (("a", pa, ra), ("b", pb, rb)):
            if p[0] is None or q[0] is None:
                continue
            ratio = p[0] / max(q[0], 1e-3)
            parts.append(f"{name} {p[0]:.3f}/{q[0]:.3f} = {ratio:5.1f}x")
            if ratio < GOAL_RATIO or pr["faults"]:
                ok = ok and not (ratio < GOAL_RATIO)
        note = "  (paper faulted: " + ",".join(f["name"] for f in pr["faults"]) + ")" if pr["faults"] else ""
        print(f"  {test:17} {patient[0]:.2f}m/{patient[1]:.0f}kg  " + "   ".join(parts) + note)

    def check(r: dict) -> list[str]:
        bad = []
        for link in "ab":
            ss, rms, _ = figures(r, link)
            if ss is not None and ss > GOAL_SS:
                bad.append(f"{link} SS {ss:.3f}")
            if rms is not None and rms > GOAL_RMS:
                bad.append(f"{link} RMS {rms:.3f}")
        if r["faults"]:
            bad.append("fault " + ",".join(f["name"] for f in r["faults"]))
        return bad

    base = defaults()
    misses, impossible, possible = [], [], 0
    for job, r in zip(jobs, results):
        if job[3] != "rehap":
            continue
        label, test, patient, _, plant = job
        segments = run_batch.prepare(scenario(test, patient, "rehap", plant))["segments"]
        why = feasibility.check(base | (plant or {}), segments, *patient)
        if why:
            impossible.append((job, why, check(r)))
            continue
        possible += 1
        bad = check(r)
        if bad:
            misses.append((job, bad))

    if not args.quick:
        print()
        print("Robustness sweep, controller rehap (worst over the three tests):")
        print(f"{'plant vs controller':28} {'patient':13} | {'a SS':>6} {'a RMS':>6} | {'b SS':>6} {'b RMS':>6} | faults")
        groups: dict[tuple[str, tuple], list[dict]] = {}
        for job, r in zip(jobs, results):
            if job[0] != "nominal":
                groups.setdefault((job[0], job[2]), []).append(r)
        for (label, patient), rs in groups.items():
            def worst(link: str, i: int) -> float | None:
                vals = [figures(r, link)[i] for r in rs if figures(r, link)[i] is not None]
                return max(vals) if vals else None
            faults = ",".join(f"{r['scenario']}:{f['name']}" for r in rs for f in r["faults"]) or "-"
            print(f"{label:28} {patient[0]:.2f}m/{patient[1]:.0f}kg   | {fmt(worst('a', 0))} {fmt(worst('a', 1))} | {fmt(worst('b', 0))} {fmt(worst('b', 1))} | {faults}")

    sim_total = sum(r["sim_time_s"] for r in results)
    cpu_total = sum(r["wall_time_s"] for r in results)
    speeds = sorted(r["speed_x_realtime"] for r in results)
    print()
    print(f"Batch speed: {len(results)} runs, {sim_total:.0f} s simulated in {cpu_total:.1f} s of run time "
          f"= {sim_total / cpu_total:.0f}x real time per run (slowest run {speeds[0]:.0f}x, median "
          f"{speeds[len(speeds) // 2]:.0f}x); {wall:.1f} s wall with {args.jobs} jobs")
    print()
    if impossible:
        print(f"Impossible on this plant, left out of the pass count ({len(impossible)} run(s); "
              "feasibility.py, from the plant's parameters):")
        for job, why, bad in impossible:
            print(f"  {job[0]} / {job[1]} / {job[2][0]:.2f}m {job[2][1]:.0f}kg: impossible: {'; '.join(why)}"
                  f"  [ran: {'; '.join(bad) or 'goal met anyway'}]")
        print()
    if misses:
        print(f"Goal missed by rehap in {len(misses)} of {possible} possible run(s):")
        for job, bad in misses:
            print(f"  {job[0]} / {job[1]} / {job[2][0]:.2f}m {job[2][1]:.0f}kg: {'; '.join(bad)}")
    else:
        print(f"Goal met by rehap in all {possible} possible runs: SS <= 0.2 deg, RMS <= 0.5 deg, no faults.")
    if args.json:
        Path(args.json).write_text(json.dumps([{"job": [j[0], j[1], list(j[2]), j[3]], "result": r} for j, r in zip(jobs, results)]))
    return 0 if ok and not misses else 1


if __name__ == "__main__":
    sys.exit(main())
