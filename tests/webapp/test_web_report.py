"""The session report and the plotted telemetry, computed in SQL, against their definitions computed
in Python over every record (report.py's docstring), on a real SQLite database; and what ``Reports``
keeps: an ended run's report, a running run's tally extended by the records after it."""

from __future__ import annotations

import json
import math
import time

import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sqlalchemy import func, insert, select

from rehap_webapp.db.engine import Database
from rehap_webapp.db.models import Patient, Routine, RoutineVersion, Run, RunRecord
from rehap_webapp.report import Reports, _Kept, _LinkTally, _repetitions, _extend_tally, telemetry_rows


@pytest.fixture(scope="module")
def db(tmp_path_factory):
    database = Database(f"sqlite:///{tmp_path_factory.mktemp('report') / 'report.db'}")
    database.migrate()
    now = time.time()
    with database.transaction() as session:
        session.add_all([Patient(id=1, name="P", height_m=1.7, weight_kg=70, side="left", limits={},
                                 created_s=now, updated_s=now),
                         Routine(id=1, name="r", created_s=now, latest_version=1)])
        session.flush()
        session.add(RoutineVersion(routine_id=1, version=1, text="", created_s=now, created_by="t"))
    yield database
    database.engine.dispose()


def _new_run(db: Database, state: str = "running") -> Run:
    with db.transaction() as session:
        run = Run(job_id=f"job-{time.monotonic_ns()}", device_id="rig-1", patient_id=1, routine_id=1,
                  routine_version=1, controller="pid", limits={}, state=state, progress=0.0, planned_s=10,
                  segments_total=1, created_by="t", created_s=time.time())
        session.add(run)
    return run


def _store(db: Database, run_id: int, records: list[dict]) -> list[dict]:
    rows = []
    for record in records:
        if record["topic"] == "state":
            columns = {f"{link}_{name}": record[link][name]
                       for link in ("femur", "tibia") for name in ("reference_deg", "position_deg", "velocity_deg_s")}
            rows.append({"run_id": run_id, "seq": record["seq"], "topic": "state", "kind": None,
                         "gateway_time_s": record["seq"] / 100, "device_time_us": record["device_time_us"],
                         "device_state": record["state"], **columns, "payload": json.dumps(record)})
        else:
            rows.append({"run_id": run_id, "seq": record["seq"], "topic": record["topic"], "kind": record["kind"],
                         "gateway_time_s": record["seq"] / 100, "payload": json.dumps(record)})
    if rows:
        with db.transaction() as session:
            session.execute(insert(RunRecord), rows)
    return rows


angle = st.floats(-30, 120, allow_nan=False).map(lambda a: round(a / 0.09) * 0.09)  # the encoders' resolution


@st.composite
def run_records(draw) -> list[dict]:
    """Records of a run in seq order with holes: states (running or not) following a path with
    turns, plateaus and noise, now and then a fault event or a job record."""
    records, seq, positions = [], draw(st.integers(0, 50)), [draw(angle), draw(angle)]
    for _ in range(draw(st.integers(0, 300))):
        seq += draw(st.sampled_from([1, 1, 1, 1, 1, 1, 2, 5]))
        kind = draw(st.sampled_from(["state"] * 12 + ["fault", "job"]))
        if kind == "fault":
            records.append({"seq": seq, "topic": "event", "kind": "fault", "gateway_time_s": seq / 100,
                            "fault": {"code": "tracking", "message": "m"}, "femur_deg": positions[0]})
        elif kind == "job":
            records.append({"seq": seq, "topic": "job", "kind": "progress", "gateway_time_s": seq / 100,
                            "elapsed_s": seq / 100})
        else:
            positions = [p + draw(st.sampled_from([0.0, 0.09, -0.09, 3.0, -3.0, 12.0, -12.0])) for p in positions]
            records.append({"seq": seq, "topic": "state", "state": draw(st.sampled_from(["running"] * 5 + ["held", "idle"])),
                            "device_time_us": seq * 10_000,
                            **{link: {"reference_deg": p + draw(st.sampled_from([0.0, 0.5, -1.25])),
                                      "position_deg": p, "velocity_deg_s": 0.0}
                               for link, p in zip(("femur", "tibia"), positions)}})
    return records


def _defined(records: list[dict]) -> dict:
    """The report's figures by their definitions, over every record in Python."""
    running = [r for r in records if r["topic"] == "state" and r["state"] == "running"]
    links = {}
    for link in ("femur", "tibia"):
        positions = [r[link]["position_deg"] for r in running]
        errors = [r[link]["reference_deg"] - r[link]["position_deg"] for r in running]
        links[link] = {"min_deg": None, "max_deg": None, "range_deg": None, "repetitions": 0,
                       "tracking_error_rms_deg": None, "tracking_error_max_deg": None} if not running else {
            "min_deg": round(min(positions), 3), "max_deg": round(max(positions), 3),
            "range_deg": round(max(positions) - min(positions), 3), "repetitions": _repetitions(positions),
            "tracking_error_rms_deg": round(math.sqrt(sum(e * e for e in errors) / len(errors)), 4),
            "tracking_error_max_deg": round(max(abs(e) for e in errors), 4)}
    seqs = [r["seq"] for r in records]
    times = [r["device_time_us"] for r in records if r["topic"] == "state"]
    jobs = [r for r in records if r["topic"] == "job"]
    return {
        "links": links, "repetitions": max(link["repetitions"] for link in links.values()),
        "faults": [r["seq"] for r in records if r.get("kind") == "fault"],
        "duration_s": round((times[-1] - times[0]) / 1e6, 3) if len(times) > 1 else 0.0,
        "executed_s": jobs[-1]["elapsed_s"] if jobs else 0.0,
        "records": {"count": len(seqs), "first_seq": seqs[0] if seqs else None, "last_seq": seqs[-1] if seqs else None,
                    "holes": [[a + 1, b - 1] for a, b in zip(seqs, seqs[1:]) if b != a + 1],
                    "unavailable_from_gateway": []},
    }


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(records=run_records())
def test_the_report_is_its_definition_over_every_record(db, records) -> None:
    run = _new_run(db)
    _store(db, run.id, records)
    with db.sessions() as session:
        got = Reports().report(session, session.get(Run, run.id))
    want = _defined(records)
    for link in ("femur", "tibia"):
        for name, value in want["links"][link].items():
            assert got["links"][link][name] == pytest.approx(value, abs=2e-4), (link, name)
    assert got["repetitions"] == want["repetitions"]
    assert [f["seq"] for f in got["faults"]] == want["faults"]
    assert (got["duration_s"], got["executed_s"], got["records"]) == (want["duration_s"], want["executed_s"], want["records"])


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(records=run_records(), max_points=st.integers(2, 40))
def test_plotted_telemetry_is_every_kth_state_and_the_last(db, records, max_points) -> None:
    run = _new_run(db)
    _store(db, run.id, records)
    states = [r["seq"] for r in records if r["topic"] == "state"]
    if len(states) > max_points:
        stride = math.ceil(len(states) / max_points)
        want = states[::stride] + ([states[-1]] if (len(states) - 1) % stride else [])
    else:
        want = states
    with db.sessions() as session:
        rows, total = telemetry_rows(session, run.id, max_points)
    assert total == len(states) and [row[0] for row in rows] == want


def _states(first_seq: int, count: int) -> list[dict]:
    return [{"seq": first_seq + i, "topic": "state", "state": "running", "device_time_us": (first_seq + i) * 10_000,
             **{link: {"reference_deg": 20 * math.sin(i / 10), "position_deg": 20 * math.sin(i / 10), "velocity_deg_s": 0.0}
                for link in ("femur", "tibia")}} for i in range(count)]


def test_an_ended_runs_report_is_kept_until_a_record_arrives_and_the_oldest_goes_first(db) -> None:
    reports = Reports(size=2)
    run = _new_run(db, state="completed")
    before, late, after = _states(0, 100), _states(100, 50), _states(150, 100)
    _store(db, run.id, before + after)  # a hole 100..149

    def repetitions(records: list[dict]) -> int:
        return _repetitions([r["femur"]["position_deg"] for r in records])

    with db.sessions() as session:
        first = reports.report(session, session.get(Run, run.id))
        assert first["records"]["holes"] == [[100, 149]]
        assert first["links"]["femur"]["repetitions"] == repetitions(before + after) == 4
        first["links"]["femur"]["repetitions"] = -1  # a caller's change is its own
        assert reports.report(session, session.get(Run, run.id))["links"]["femur"]["repetitions"] == 4
        assert len(reports._kept) == 1
    _store(db, run.id, late)  # a late record fills the hole after the run ended
    with db.sessions() as session:
        filled = reports.report(session, session.get(Run, run.id))
    assert filled["records"] == {"count": 250, "first_seq": 0, "last_seq": 249, "holes": [], "unavailable_from_gateway": []}
    assert filled["links"]["femur"]["repetitions"] == repetitions(before + late + after) == 5
    running = _new_run(db)
    _store(db, running.id, _states(0, 10))
    with db.sessions() as session:
        reports.report(session, session.get(Run, running.id))
        assert reports._kept[(running.id, running.created_s)].figures is None  # its tally only: it goes on
        ended = _new_run(db, state="cancelled")
        reports.report(session, session.get(Run, ended.id))
        assert (run.id, run.created_s) not in reports._kept and len(reports._kept) == 2  # the oldest went


def _assert_asked_is_defined(db: Database, reports: Reports, run: Run, stored: list[dict]) -> None:
    """The report ``reports`` gives now is its definition over the ``stored`` records."""
    with db.sessions() as session:
        got = reports.report(session, session.get(Run, run.id))
    want = _defined(stored)
    for link in ("femur", "tibia"):
        for name, value in want["links"][link].items():
            assert got["links"][link][name] == pytest.approx(value, abs=2e-4), (link, name)
    assert (got["repetitions"], got["records"]) == (want["repetitions"], want["records"])
    assert [f["seq"] for f in got["faults"]] == want["faults"]
    assert (got["duration_s"], got["executed_s"]) == (want["duration_s"], want["executed_s"])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(records=run_records(), data=st.data())
def test_a_running_runs_report_asked_as_its_records_arrive_is_its_definition_over_those_stored(db, records, data) -> None:
    """The report read from the kept tally plus what came after it, records arriving in batches,
    in order or not (a late one fills a hole at or before what the tally had read, or comes before
    the run's first record)."""
    cuts = sorted(data.draw(st.lists(st.integers(0, len(records)), max_size=5)))
    batches = [records[a:b] for a, b in zip([0, *cuts], [*cuts, len(records)])]
    if data.draw(st.booleans()):  # in any order: late ones fill holes already read, or come before the first
        batches = data.draw(st.permutations(batches))
    run, reports, stored = _new_run(db), Reports(), []
    for batch in batches:
        _store(db, run.id, batch)
        stored = sorted(stored + batch, key=lambda r: r["seq"])
        _assert_asked_is_defined(db, reports, run, stored)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(records=run_records(), data=st.data())
def test_a_tally_fed_the_records_as_the_recorder_stores_them_is_the_one_read_back(db, records, data) -> None:
    """Reports.stored (the recorder's rows once committed, asked or not in between): each ask is the
    definition over what is stored, and a tally the rows continued is the one read from the database."""
    if data.draw(st.booleans()):  # no hole at all, as a gateway that loses nothing sends them
        records = [{**record, "seq": records[0]["seq"] + i} for i, record in enumerate(records)]
    cuts = sorted(data.draw(st.lists(st.integers(0, len(records)), max_size=6)))
    batches = [records[a:b] for a, b in zip([0, *cuts], [*cuts, len(records)])]
    if data.draw(st.booleans()):
        batches = data.draw(st.permutations(batches))
    run, reports, stored = _new_run(db), Reports(), []
    key = (run.id, run.created_s)
    for batch in batches:
        kept, first = reports._kept.get(key), not stored
        rows = _store(db, run.id, batch)
        reports.stored(run.id, run.created_s, rows, first)
        stored = sorted(stored + batch, key=lambda r: r["seq"])
        start = rows[0]["seq"] if first and rows else kept.tally.through_seq + 1 if kept is not None else None
        if start is not None and rows and all(r["seq"] == start + i for i, r in enumerate(rows)):
            fed = reports._kept[key].tally
            seqs = [r["seq"] for r in stored]
            with db.sessions() as session:
                counted = session.scalar(select(func.count()).select_from(RunRecord).where(
                    RunRecord.run_id == run.id, RunRecord.seq <= fed.through_seq))
                read = _extend_tally(session, run.id, None, counted, seqs[0], fed.through_seq)
            assert (fed.through_seq, fed.records, fed.holes) == (rows[-1]["seq"], counted, read.holes)
            for name, link in fed.links.items():
                other = read.links[name]
                assert (link.count, link.lo, link.hi, link.worst, link.turns) == (
                    other.count, other.lo, other.hi, other.worst, other.turns), name
                assert link.squares == pytest.approx(other.squares, rel=1e-9, abs=1e-9)
        if data.draw(st.booleans()) or batch is batches[-1]:
            _assert_asked_is_defined(db, reports, run, stored)


def test_a_runs_first_records_start_a_tally_that_its_asks_never_read_back(db, monkeypatch) -> None:
    run, reports = _new_run(db), Reports()
    key = (run.id, run.created_s)
    records = _states(500, 80)
    reports.stored(run.id, run.created_s, _store(db, run.id, records[:40]), True)
    reports.stored(run.id, run.created_s, _store(db, run.id, records[40:]), False)
    assert (reports._kept[key].tally.through_seq, reports._kept[key].tally.records) == (579, 80)
    added = []
    monkeypatch.setattr(_LinkTally, "add_positions", lambda self, positions: added.extend(positions))
    with db.sessions() as session:
        got = reports.report(session, session.get(Run, run.id))
    assert added == [] and got["records"]["count"] == 80
    monkeypatch.undo()
    _assert_asked_is_defined(db, reports, run, records)
    late = _states(499, 1)  # before what the tally has read: it is dropped, and the ask is right again
    reports.stored(run.id, run.created_s, _store(db, run.id, late), False)
    assert key not in reports._kept
    _assert_asked_is_defined(db, reports, run, late + records)
    other = _new_run(db)  # told "first" though it has records already: its ask starts again, and is right
    records = _states(0, 20)
    _store(db, other.id, records[:10])
    reports.stored(other.id, other.created_s, _store(db, other.id, records[10:]), True)
    _assert_asked_is_defined(db, reports, other, records)
    unnamed = _new_run(db)  # no created_s (a run the recorder was not told of): nothing kept
    reports.stored(unnamed.id, None, _store(db, unnamed.id, _states(0, 10)), True)
    assert unnamed.id not in reports._key_of


def test_records_stored_after_an_ask_extend_its_tally_and_others_are_left_to_the_next_ask(db, monkeypatch) -> None:
    run, reports = _new_run(db), Reports()
    key = (run.id, run.created_s)
    reports.stored(run.id, run.created_s, _store(db, run.id, _states(0, 50)), False)  # nothing kept: nothing to extend
    assert key not in reports._kept
    with db.sessions() as session:
        reports.report(session, session.get(Run, run.id))
    asked = reports._kept[key].tally
    seen = (asked.through_seq, asked.records, asked.links["femur"].count, list(asked.links["femur"].turns))
    held = [{**r, "state": "held"} for r in _states(60, 5)]
    job = {"seq": 65, "topic": "job", "kind": "progress", "gateway_time_s": 0.65, "elapsed_s": 0.65}
    reports.stored(run.id, run.created_s, _store(db, run.id, _states(50, 10) + held + [job] + _states(66, 54)), False)
    assert (asked.through_seq, asked.records, asked.links["femur"].count, list(asked.links["femur"].turns)) == seen
    fed = reports._kept[key].tally  # a new one: a request may still be reading the one it asked
    assert (fed.through_seq, fed.records, fed.links["femur"].count) == (119, 120, 114)
    added = []
    monkeypatch.setattr(_LinkTally, "add_positions", lambda self, positions: added.extend(positions))
    with db.sessions() as session:
        reports.report(session, session.get(Run, run.id))
    assert added == []  # the ask read none of them back (nor started again)
    monkeypatch.undo()
    fed = reports._kept[key].tally
    reports.stored(run.id, run.created_s, _store(db, run.id, _states(120, 1) + _states(122, 3)), False)  # 121 missing
    reports.stored(run.id, run.created_s, _store(db, run.id, _states(130, 5)), False)  # not the next (125..129 missing)
    assert reports._kept[key].tally is fed
    with db.sessions() as session:
        got = reports.report(session, session.get(Run, run.id))
    assert got["records"]["holes"] == [[121, 121], [125, 129]] and got["records"]["count"] == 129


@settings(max_examples=500, deadline=None)
@given(steps=st.lists(st.sampled_from([0.0, 0.09, -0.09, 0.18, -0.18, 2.5, -2.5, 4.9, -4.9, 5.0, -5.0, 12.0, -12.0]),
                      max_size=400),
       start=angle, cuts=st.lists(st.integers(0, 400), max_size=4))
def test_repetitions_on_the_kept_turning_points_are_those_on_every_position(steps, start, cuts) -> None:
    """Fed in pieces, as the records arrive: what is kept counts as every position would, and keeps the extremes."""
    values = [start]
    for step in steps:
        values.append(round(values[-1] + step, 2))
    link = _LinkTally()
    for a, b in zip([0, *sorted(cuts)], [*sorted(cuts), len(values)]):
        link.add_positions(values[a:b])
    assert _repetitions(link.turns) == _repetitions(values)
    assert (min(link.turns), max(link.turns), link.turns[0], link.turns[-1]) == (min(values), max(values), values[0], values[-1])


def test_a_jittering_hold_keeps_a_few_turning_points_not_one_a_sample() -> None:
    link = _LinkTally()
    link.add_positions([30.0 + 20 * math.sin(i / 50) for i in range(400)])  # about one excursion and a half
    link.add_positions([10.0 + 0.09 * (i % 2) for i in range(20_000)])  # then held, the encoder flickering a count
    assert len(link.turns) <= 6, link.turns


def test_an_older_view_of_a_running_run_neither_double_counts_nor_replaces_a_newer_tally(db) -> None:
    """Two requests for the same run: B read the run's records (50) before A, which has since kept a
    tally through 100. B must not extend A's tally from 50, nor store its own older one."""
    run = _new_run(db)
    _store(db, run.id, _states(0, 101))
    with db.sessions() as session:
        newer = _extend_tally(session, run.id, None, 101, 0, 100)
        older = _extend_tally(session, run.id, newer, 51, 0, 50)  # B: count and last read before A's tally
        alone = _extend_tally(session, run.id, None, 51, 0, 50)
        assert older.links["femur"].count == alone.links["femur"].count == 51
        assert older.links["femur"].turns == alone.links["femur"].turns
        # The same through Reports: what is kept is newer than what this request sees
        # (kept as if read at seq 100, while this request reads up to 50 only)
        reports, key = Reports(), (run.id, run.created_s)
        older_view = _new_run(db)
        _store(db, older_view.id, _states(0, 51))
        ahead = _extend_tally(session, run.id, None, 101, 0, 100)
        reports._kept[(older_view.id, older_view.created_s)] = _Kept((101, 0, 100), None, ahead)
        got = reports.report(session, session.get(Run, older_view.id))
        assert got["links"]["femur"]["repetitions"] == _repetitions([r["femur"]["position_deg"] for r in _states(0, 51)])
        assert reports._kept[(older_view.id, older_view.created_s)].tally is ahead  # not replaced by an older one
        assert key not in reports._kept
