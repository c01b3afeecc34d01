"""What a run did, from its stored records: telemetry rows and the session report.

- **range of motion reached** per link: the smallest and largest measured
  angle while the device ran the job;
- **repetitions** per link: completed excursions (up and back down) of the
  measured angle, counted with a hysteresis of max(5°, 20 % of the range
  reached), so sensor noise and small corrections never count;
- **tracking error** per link: RMS and largest |reference − measured| while running;
- **faults**: every fault event; **duration**: device time from the first
  to the last state of the run, and the job's executed time.
"""

from __future__ import annotations

import json
import math
from dataclasses import dataclass
from typing import Any

from sqlalchemy import select
from sqlalchemy.orm import Session

from .db.models import Run, RunRecord

__all__ = ["TELEMETRY_COLUMNS", "report", "telemetry_rows"]

TELEMETRY_COLUMNS = (
    "seq", "gateway_time_s", "device_time_us", "state",
    "femur_reference_deg", "femur_position_deg", "femur_velocity_deg_s",
    "tibia_reference_deg", "tibia_position_deg", "tibia_velocity_deg_s",
)
_COLUMNS = (
    RunRecord.seq, RunRecord.gateway_time_s, RunRecord.device_time_us, RunRecord.device_state,
    RunRecord.femur_reference_deg, RunRecord.femur_position_deg, RunRecord.femur_velocity_deg_s,
    RunRecord.tibia_reference_deg, RunRecord.tibia_position_deg, RunRecord.tibia_velocity_deg_s,
)


def telemetry_rows(db: Session, run_id: int, max_points: int | None = None) -> tuple[list[tuple], int]:
    """State rows in seq order (every k-th when there are more than ``max_points``), and the total."""
    rows = db.execute(select(*_COLUMNS).where(RunRecord.run_id == run_id, RunRecord.topic == "state")
                      .order_by(RunRecord.seq)).all()
    total = len(rows)
    if max_points is not None and total > max_points:
        stride = math.ceil(total / max_points)
        picked = rows[::stride]
        if picked[-1] is not rows[-1]:
            picked.append(rows[-1])  # the end of the run is always shown
        rows = picked
    return [tuple(r) for r in rows], total


def _repetitions(values: list[float]) -> int:
    """Peaks confirmed by a fall of at least the hysteresis after a rise of at least it."""
    if not values:
        return 0
    hysteresis = max(5.0, 0.2 * (max(values) - min(values)))
    direction, low, high, extreme, peaks = 0, values[0], values[0], values[0], 0
    for value in values:
        if direction == 0:
            low, high = min(low, value), max(high, value)
            if value - low >= hysteresis:
                direction, extreme = 1, value
            elif high - value >= hysteresis:
                direction, extreme = -1, value
        elif direction == 1:
            if value > extreme:
                extreme = value
            elif extreme - value >= hysteresis:
                direction, extreme, peaks = -1, value, peaks + 1
        elif value < extreme:
            extreme = value
        elif value - extreme >= hysteresis:
            direction, extreme = 1, value
    return peaks


@dataclass
class _Link:
    positions: list[float]
    errors: list[float]

    def summary(self) -> dict[str, Any]:
        if not self.positions:
            return {"min_deg": None, "max_deg": None, "range_deg": None, "repetitions": 0,
                    "tracking_error_rms_deg": None, "tracking_error_max_deg": None}
        lo, hi = min(self.positions), max(self.positions)
        return {
            "min_deg": round(lo, 3), "max_deg": round(hi, 3), "range_deg": round(hi - lo, 3),
            "repetitions": _repetitions(self.positions),
            "tracking_error_rms_deg": round(math.sqrt(sum(e * e for e in self.errors) / len(self.errors)), 4),
            "tracking_error_max_deg": round(max(abs(e) for e in self.errors), 4),
        }


def _seq_holes(seqs: list[int]) -> list[list[int]]:
    return [[a + 1, b - 1] for a, b in zip(seqs, seqs[1:]) if b != a + 1]


def report(db: Session, run: Run) -> dict[str, Any]:
    rows = db.execute(select(*_COLUMNS).where(RunRecord.run_id == run.id, RunRecord.topic == "state")
                      .order_by(RunRecord.seq)).all()
    links = {"femur": _Link([], []), "tibia": _Link([], [])}
    for row in rows:
        if row.device_state != "running":
            continue
        links["femur"].positions.append(row.femur_position_deg)
        links["femur"].errors.append(row.femur_reference_deg - row.femur_position_deg)
        links["tibia"].positions.append(row.tibia_position_deg)
        links["tibia"].errors.append(row.tibia_reference_deg - row.tibia_position_deg)
    others = db.execute(select(RunRecord.topic, RunRecord.kind, RunRecord.payload)
                        .where(RunRecord.run_id == run.id, RunRecord.topic != "state").order_by(RunRecord.seq)).all()
    faults, last_job = [], None
    for topic, kind, payload in others:
        data = json.loads(payload)
        if kind == "fault":
            faults.append({"seq": data["seq"], "gateway_time_s": data["gateway_time_s"], **data["fault"],
                           "femur_deg": data.get("femur_deg"), "tibia_deg": data.get("tibia_deg")})
        elif topic == "job":
            last_job = data
    seqs = list(db.scalars(select(RunRecord.seq).where(RunRecord.run_id == run.id).order_by(RunRecord.seq)))
    device_times = [r.device_time_us for r in rows if r.device_time_us is not None]
    summaries = {name: link.summary() for name, link in links.items()}
    return {
        "run_id": run.id, "job_id": run.job_id, "device_id": run.device_id, "patient_id": run.patient_id,
        "routine_id": run.routine_id, "routine_version": run.routine_version, "controller": run.controller,
        "state": run.state, "reason": run.reason, "progress": run.progress,
        "repetitions": max(s["repetitions"] for s in summaries.values()),
        "links": summaries,
        "faults": faults,
        "duration_s": round((device_times[-1] - device_times[0]) / 1e6, 3) if len(device_times) > 1 else 0.0,
        "executed_s": last_job["elapsed_s"] if last_job else 0.0,
        "planned_s": run.planned_s,
        "records": {"count": len(seqs), "first_seq": seqs[0] if seqs else None, "last_seq": seqs[-1] if seqs else None,
                    "holes": _seq_holes(seqs), "unavailable_from_gateway": run.gaps},
    }
