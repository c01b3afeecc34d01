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

import copy
import dataclasses
import json
import math
import threading
from collections import OrderedDict
from dataclasses import dataclass, field
from typing import Any, Iterable

from sqlalchemy import func, select
from sqlalchemy.orm import Session

from rehap_gateway.api.models import TERMINAL_JOB_STATES

from .db.models import Run, RunRecord

__all__ = ["TELEMETRY_COLUMNS", "Reports", "telemetry_rows"]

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
    """State rows in seq order (every k-th when there are more than ``max_points``), and the total.

    The database picks the rows (their rank in seq order), so a long run's plot
    does not bring every record into Python."""
    state = (RunRecord.run_id == run_id, RunRecord.topic == "state")
    total = db.scalar(select(func.count()).select_from(RunRecord).where(*state)) or 0
    if max_points is None or total <= max_points:
        return [tuple(r) for r in db.execute(select(*_COLUMNS).where(*state).order_by(RunRecord.seq))], total
    stride = math.ceil(total / max_points)
    # ranked on the (run_id, topic, seq) index alone, then only the rows picked are read: every
    # stride-th from the first, then the newest (asked last: states stored meanwhile end the plot)
    ranked = select(RunRecord.seq, func.row_number().over(order_by=RunRecord.seq).label("rank")).where(*state).subquery()
    picked = select(ranked.c.seq).where((ranked.c.rank - 1) % stride == 0)
    rows = [tuple(r) for r in db.execute(select(*_COLUMNS).where(*state, RunRecord.seq.in_(picked)).order_by(RunRecord.seq))]
    newest = db.execute(select(*_COLUMNS).where(*state).order_by(RunRecord.seq.desc()).limit(1)).one()
    if rows[-1][0] != newest[0]:
        rows.append(tuple(newest))
    return rows, total


MIN_HYSTERESIS_DEG = 5.0


def _repetitions(values: list[float]) -> int:
    """Peaks confirmed by a fall of at least the hysteresis after a rise of at least it."""
    if not values:
        return 0
    hysteresis = max(MIN_HYSTERESIS_DEG, 0.2 * (max(values) - min(values)))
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


_LINKS = {"femur": (RunRecord.femur_reference_deg, RunRecord.femur_position_deg),
          "tibia": (RunRecord.tibia_reference_deg, RunRecord.tibia_position_deg)}


@dataclass
class _LinkTally:
    """One link over the running states read so far: what its figures need."""

    count: int = 0
    lo: float = math.inf
    hi: float = -math.inf
    squares: float = 0.0  # of the tracking error
    worst: float = 0.0  # largest |tracking error|
    # The positions' turning points: the first, each one where the motion turns, and the last,
    # less the wiggles. Repetitions counted on them are those counted on every position: a
    # repeated value changes nothing; within a monotone stretch only its end can start or
    # confirm an excursion; and a turn and back smaller than the smallest hysteresis (5°) inside
    # a stretch that goes on past both ends (sensor jitter, a pause) can do neither. They keep
    # the extremes the hysteresis is taken from, and grow with excursions, not with samples.
    turns: list[float] = field(default_factory=list)

    def add_positions(self, positions: Iterable[float]) -> None:
        turns = self.turns
        for position in positions:
            if turns and position == turns[-1]:
                continue
            if len(turns) >= 2 and (turns[-1] - turns[-2]) * (position - turns[-1]) > 0:
                turns[-1] = position  # the same way on: the stretch's end moves
            else:
                turns.append(position)
            while len(turns) >= 4:  # a, b, c, d: is b-c a wiggle inside the stretch from a to d?
                a, b, c, d = turns[-4:]
                if abs(b - c) < MIN_HYSTERESIS_DEG and min(a, d) <= min(b, c) and max(b, c) <= max(a, d):
                    del turns[-3:-1]
                else:
                    break

    def figures(self) -> dict[str, Any]:
        if not self.count:
            return {"min_deg": None, "max_deg": None, "range_deg": None, "repetitions": 0,
                    "tracking_error_rms_deg": None, "tracking_error_max_deg": None}
        return {
            "min_deg": round(self.lo, 3), "max_deg": round(self.hi, 3), "range_deg": round(self.hi - self.lo, 3),
            "repetitions": _repetitions(self.turns),
            "tracking_error_rms_deg": round(math.sqrt(self.squares / self.count), 4),
            "tracking_error_max_deg": round(self.worst, 4),
        }


@dataclass
class _Tally:
    """The links of a run over its records up to ``through_seq``, when it had ``records`` of them,
    and the seq ranges missing among those records."""

    through_seq: int
    records: int
    links: dict[str, _LinkTally]
    holes: list[list[int]]


def _extend_tally(db: Session, run_id: int, before: _Tally | None, records: int, first: int | None,
                 last: int | None) -> _Tally:
    """The links and holes over every record up to ``last`` (the run has ``records``, from seq
    ``first``): ``before`` extended by the records after it, or, if one came since at or before its
    ``through_seq`` (a hole filled), all of them again. A new tally: ``before`` is not changed
    (another request may be reading it).

    Extremes and sums are the database's over the new records; only their positions, in order,
    are read into Python (for the turning points)."""
    if before is not None and (
            last is None or before.through_seq > last or before.records > records  # read after ours: newer
            or db.scalar(select(func.count()).select_from(RunRecord).where(
                RunRecord.run_id == run_id, RunRecord.seq <= before.through_seq)) != before.records):
        before = None
    links = ({name: dataclasses.replace(link, turns=list(link.turns)) for name, link in before.links.items()}
             if before is not None else {name: _LinkTally() for name in _LINKS})
    if last is None:
        return _Tally(-1, 0, links, [])
    if last - first + 1 == records:  # seqs are unique: none missing, nothing to scan
        holes = []
    elif before is not None:
        holes = before.holes + _holes(db, run_id, before.through_seq, last)
    else:
        holes = _holes(db, run_id, first, last)
    new = [RunRecord.run_id == run_id, RunRecord.topic == "state", RunRecord.device_state == "running",
           RunRecord.seq <= last]
    if before is not None:
        new.append(RunRecord.seq > before.through_seq)
    aggregates = []
    for reference, position in _LINKS.values():
        error = reference - position
        aggregates += [func.min(position), func.max(position), func.sum(error * error), func.max(func.abs(error))]
    count, *values = db.execute(select(func.count(), *aggregates).where(*new)).one()
    if count:
        positions = db.execute(select(*(p for _, p in _LINKS.values())).where(*new).order_by(RunRecord.seq)).all()
        for i, link in enumerate(links.values()):
            lo, hi, squares, worst = values[4 * i: 4 * i + 4]
            link.count += count
            link.lo, link.hi = min(link.lo, lo), max(link.hi, hi)
            link.squares += squares
            link.worst = max(link.worst, worst)
            link.add_positions(row[i] for row in positions)
    return _Tally(last, records, links, holes)


def _holes(db: Session, run_id: int, start: int, last: int) -> list[list[int]]:
    """Seq ranges missing between the run's records ``start`` and ``last`` (both stored)."""
    following = (select(RunRecord.seq, func.lead(RunRecord.seq).over(order_by=RunRecord.seq).label("next"))
                 .where(RunRecord.run_id == run_id, RunRecord.seq >= start, RunRecord.seq <= last).subquery())
    return [list(hole) for hole in db.execute(
        select(following.c.seq + 1, following.c.next - 1)
        .where(following.c.next != following.c.seq + 1).order_by(following.c.seq))]


def _duration_s(db: Session, run_id: int, upto: int) -> float:
    """Device time from the first state of the run to its last (seq order, up to seq ``upto``)."""
    timed = (RunRecord.run_id == run_id, RunRecord.topic == "state", RunRecord.device_time_us.is_not(None),
             RunRecord.seq <= upto)
    first = db.scalar(select(RunRecord.device_time_us).where(*timed).order_by(RunRecord.seq).limit(1))
    last = db.scalar(select(RunRecord.device_time_us).where(*timed).order_by(RunRecord.seq.desc()).limit(1))
    return round((last - first) / 1e6, 3) if first is not None and last is not None else 0.0


def _from_records(db: Session, run_id: int, count: int, first: int | None, last: int | None,
                  tally: _Tally) -> dict[str, Any]:
    """Everything in the report that comes from the run's records up to ``last`` (``tally``: its
    links and holes): records stored after ``last`` while it is computed are in none of it. (A late one at or
    before ``last`` may be in some parts of this answer only; the count it changes makes the next
    ask compute them all again.)"""
    upto = -1 if last is None else last
    # Each a range of the (run_id, topic, seq) index: the fault events, and the newest job record
    # alone (the job publishes its progress ten times a second: a 30-minute run has 18 000).
    faults = []
    for payload in db.scalars(select(RunRecord.payload).where(
            RunRecord.run_id == run_id, RunRecord.topic == "event", RunRecord.seq <= upto, RunRecord.kind == "fault")
            .order_by(RunRecord.seq)):
        data = json.loads(payload)
        faults.append({"seq": data["seq"], "gateway_time_s": data["gateway_time_s"], **data["fault"],
                       "femur_deg": data.get("femur_deg"), "tibia_deg": data.get("tibia_deg")})
    last_job = db.scalar(select(RunRecord.payload).where(
        RunRecord.run_id == run_id, RunRecord.topic == "job", RunRecord.seq <= upto)
        .order_by(RunRecord.seq.desc()).limit(1))
    links = {name: link.figures() for name, link in tally.links.items()}
    return {
        "repetitions": max(link["repetitions"] for link in links.values()),
        "links": links,
        "faults": faults,
        "duration_s": _duration_s(db, run_id, upto),
        "executed_s": json.loads(last_job)["elapsed_s"] if last_job is not None else 0.0,
        "records": {"count": count, "first_seq": first, "last_seq": last, "holes": list(tally.holes)},
    }


class Reports:
    """Session reports, with what they were computed from kept for the next ask.

    A patient's page asks the report of each of their runs, and the run
    panel the report of a running one; a 30-minute run's figures take about
    half a second to compute from nothing (bench/webapp/bench_report.py).
    Records are only ever added (a late one can fill a hole, even after the
    run ended), and seqs are unique within a run. So per run this keeps its
    tally of links and holes (:func:`_extend_tally`: the next ask reads only the records
    after it, unless one came before its end) and, once the run has ended,
    the report's figures, given again while the count and first and last
    seq of its records are the same. At most ``size`` runs are kept, the
    least recently asked going first."""

    def __init__(self, size: int = 512) -> None:
        self.size = size
        self._kept: OrderedDict[tuple[int, float], _Kept] = OrderedDict()
        self._key_of: dict[int, tuple[int, float]] = {}  # run id -> its key in _kept
        self._lock = threading.Lock()  # endpoints run on worker threads, the recorder on its own

    def stored(self, run_id: int, created_s: float | None, rows: list[dict[str, Any]], first: bool) -> None:
        """Records of a run just committed (the recorder's rows, in seq order; ``first``: none of the
        run's was stored before). A kept tally they continue (the first is the one after its last,
        and none is missing between them) takes them in, and the first records of a run start one,
        so the run panel's asks read none of them again: the recorder has them in hand, a report read
        them back from the database. Anything else is left to the next ask (whose count of the
        records stored up to the tally's end also catches a ``first`` that was not)."""
        with self._lock:
            key = self._key_of.get(run_id)
            kept = self._kept.get(key) if key is not None else None
            if not rows:
                return
            if first and created_s is not None:  # nothing of it before these: a tally from nothing
                key = (run_id, created_s)
                kept = _Kept((0, None, None), None,
                             _Tally(rows[0]["seq"] - 1, 0, {name: _LinkTally() for name in _LINKS}, []))
            elif kept is None:
                return
            tally = kept.tally
            if rows[0]["seq"] <= tally.through_seq:  # a late one, in what the tally has read: it is wrong now
                del self._kept[key]  # (the next ask's count would find it so and start again)
                return
            if any(row["seq"] != tally.through_seq + 1 + i for i, row in enumerate(rows)):
                return
            running = [row for row in rows if row["topic"] == "state" and row["device_state"] == "running"]
            columns = [(f"{name}_reference_deg", f"{name}_position_deg") for name in _LINKS]
            if any(row[column] is None for row in running for pair in columns for column in pair):
                return  # the database's aggregates leave a NULL out: left to them
            links = {name: dataclasses.replace(link, turns=list(link.turns)) for name, link in tally.links.items()}
            for link, (reference, position) in zip(links.values(), columns):
                link.count += len(running)
                for row in running:
                    error = row[reference] - row[position]
                    link.lo, link.hi = min(link.lo, row[position]), max(link.hi, row[position])
                    link.squares += error * error
                    link.worst = max(link.worst, abs(error))
                link.add_positions(row[position] for row in running)
            self._kept[key] = _Kept(kept.signature, None, _Tally(rows[-1]["seq"], tally.records + len(rows), links,
                                                                 tally.holes))
            self._key_of[run_id] = key
            self._trim()

    def report(self, db: Session, run: Run) -> dict[str, Any]:
        key = (run.id, run.created_s)
        with self._lock:  # before the records are counted: what the recorder adds after is in the count
            kept = self._kept.get(key)
            if kept is not None:
                self._kept.move_to_end(key)
        count, first, last = db.execute(select(func.count(), func.min(RunRecord.seq), func.max(RunRecord.seq))
                                        .where(RunRecord.run_id == run.id)).one()
        signature = (count, first, last)
        if kept is not None and kept.figures is not None and kept.signature == signature:
            figures = kept.figures
        else:
            tally = _extend_tally(db, run.id, kept.tally if kept is not None else None, count, first, last)
            figures = _from_records(db, run.id, count, first, last, tally)
            ended = run.state in TERMINAL_JOB_STATES
            with self._lock:
                current = self._kept.get(key)
                if current is None or (current.tally.through_seq, current.tally.records) <= (
                        tally.through_seq, tally.records):  # never an older one
                    self._kept[key] = _Kept(signature, figures if ended else None, tally)
                    self._kept.move_to_end(key)
                    self._key_of[run.id] = key
                self._trim()
        figures = copy.deepcopy(figures)  # the caller may change what it is given
        return {
            "run_id": run.id, "job_id": run.job_id, "device_id": run.device_id, "patient_id": run.patient_id,
            "routine_id": run.routine_id, "routine_version": run.routine_version, "controller": run.controller,
            "state": run.state, "reason": run.reason, "progress": run.progress,
            **{name: figures[name] for name in ("repetitions", "links", "faults", "duration_s", "executed_s")},
            "planned_s": run.planned_s,
            "records": {**figures["records"], "unavailable_from_gateway": run.gaps},
        }

    def _trim(self) -> None:
        """The least recently asked out, down to ``size`` (under the lock)."""
        while len(self._kept) > self.size:
            gone, _ = self._kept.popitem(last=False)
            if self._key_of.get(gone[0]) == gone:
                del self._key_of[gone[0]]


@dataclass
class _Kept:
    signature: tuple[int, int | None, int | None]  # the run's record count, first and last seq
    figures: dict[str, Any] | None  # the report's, once the run has ended
    tally: _Tally
