"""What a run's report and its plotted telemetry cost the webapp, by run length (a benchmark: prints, gates nothing).

`GET /api/runs/{run}/report` reads every record of the run; at 20 devices it
was the tail of the API (bench/scale, docs/SCALE.md). This times
the report of a running run from nothing and at its next ask a second of
records later (``Reports`` keeps its links' tally and reads only what came
after it), of an ended one (kept while its records stay the same), and
``telemetry_rows(max_points=500)`` (what the console's plot asks), on a real
SQLite database migrated as the webapp does, holding one run of N records at
100 Hz (a sine on each link at the encoders' 0.09° resolution, flickering a
count at random, a job progress record every tenth, as the gateway publishes it: every 100 ms),
the process otherwise idle.

    .venv/bin/python bench/webapp/bench_report.py [--seconds 60 300 1800] [--repeat 20]
"""

from __future__ import annotations

import argparse
import json
import math
import random
import statistics
import tempfile
import time
from pathlib import Path

from sqlalchemy import insert

from rehap_webapp.db.engine import Database
from rehap_webapp.db.models import Patient, Routine, RoutineVersion, Run, RunRecord
from rehap_webapp.report import Reports, telemetry_rows

REPORT_HZ = 100
ENCODER_DEG = 360 / 4000  # plant_params.hpp: 4000 counts a revolution


def _records(run_id: int, count: int, first_seq: int = 0) -> list[dict]:
    """``count`` records in seq order from ``first_seq``: state reports, and every tenth a job progress record."""
    rows, jitter = [], random.Random(first_seq)
    for seq in range(first_seq, first_seq + count):
        t = seq / REPORT_HZ
        common = {"run_id": run_id, "seq": seq, "gateway_time_s": 1000.0 + t}
        if seq % 10 == 9:
            rows.append({**common, "topic": "job", "kind": "progress",
                         "payload": json.dumps({"seq": seq, "gateway_time_s": 1000.0 + t, "elapsed_s": t})})
            continue
        femur, tibia = (round(angle / ENCODER_DEG + jitter.choice((-1, 0, 0, 1))) * ENCODER_DEG  # ± a count, at random
                        for angle in (30 + 25 * math.sin(t), 40 + 30 * math.sin(t + 0.5)))
        links = {"femur_reference_deg": femur + 0.3, "femur_position_deg": femur, "femur_velocity_deg_s": 25 * math.cos(t),
                 "tibia_reference_deg": tibia - 0.2, "tibia_position_deg": tibia, "tibia_velocity_deg_s": 30 * math.cos(t)}
        rows.append({**common, "topic": "state", "kind": None, "device_time_us": int(t * 1e6), "device_state": "running",
                     **links, "payload": json.dumps({"seq": seq, "gateway_time_s": 1000.0 + t, **links})})
    return rows


def _make_run(db: Database, seconds: int) -> int:
    now = time.time()
    with db.transaction() as session:
        patient = Patient(name="Bench", height_m=1.75, weight_kg=70, side="left", limits={}, created_s=now, updated_s=now)
        routine = Routine(name=f"bench-{seconds}", created_s=now, latest_version=1)
        session.add_all([patient, routine])
        session.flush()
        session.add(RoutineVersion(routine_id=routine.id, version=1, text="", created_s=now, created_by="bench"))
        run = Run(job_id=f"job-{seconds}", device_id="rig-1", patient_id=patient.id, routine_id=routine.id,
                  routine_version=1, controller="pid", limits={}, state="running", progress=0.5,
                  planned_s=seconds, segments_total=1, created_by="bench", created_s=now)
        session.add(run)
        session.flush()
        session.execute(insert(RunRecord), _records(run.id, seconds * REPORT_HZ))
        return run.id


def _time(fn, repeat: int) -> tuple[float, float]:
    times = []
    for _ in range(repeat):
        started = time.perf_counter()
        fn()
        times.append((time.perf_counter() - started) * 1000)
    return statistics.median(times), max(times)


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seconds", type=int, nargs="+", default=[60, 300, 1800], help="run lengths (s at 100 Hz)")
    parser.add_argument("--repeat", type=int, default=20)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        db = Database(f"sqlite:///{Path(tmp) / 'bench.db'}")
        db.migrate()
        print(f"{'run':>8} {'records':>8} | running: {'from nothing':>12} {'max':>6}  {'next ask':>8} {'max':>6} | "
              f"ended: {'kept':>5} {'max':>6} | {'plot':>6} {'max':>6}   (ms, p50 and max)")
        for seconds in args.seconds:
            run_id = _make_run(db, seconds)
            records = seconds * REPORT_HZ
            with db.sessions() as session:
                run = session.get(Run, run_id)
                scratch_p50, scratch_max = _time(lambda: Reports().report(session, run), args.repeat)
                reports = Reports()
                reports.report(session, run)
                asks = []
                for _ in range(args.repeat):  # the run goes on: a second of records between two asks
                    with db.transaction() as writer:
                        writer.execute(insert(RunRecord), _records(run_id, REPORT_HZ, records))
                    records += REPORT_HZ
                    asks.append(_time(lambda: reports.report(session, run), 1)[0])
                run.state = "completed"  # (in this session only: never committed)
                reports.report(session, run)
                kept_p50, kept_max = _time(lambda: reports.report(session, run), args.repeat)
                plot_p50, plot_max = _time(lambda: telemetry_rows(session, run_id, 500), args.repeat)
                session.rollback()
            print(f"{seconds:>7}s {seconds * REPORT_HZ:>8} | running: {scratch_p50:>12.1f} {scratch_max:>6.1f}  "
                  f"{statistics.median(asks):>8.1f} {max(asks):>6.1f} | ended: {kept_p50:>5.1f} {kept_max:>6.1f} | "
                  f"{plot_p50:>6.1f} {plot_max:>6.1f}")
        db.engine.dispose()


if __name__ == "__main__":
    main()
