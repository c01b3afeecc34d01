"""The webapp's one parse of a gateway record: what it stores and forwards is the payload as published."""

from __future__ import annotations

import json

import pytest

from rehap_gateway.api.models import JobProgress, JobTransitionEvent, LinkState, State, parse_record
from rehap_webapp.recorder import _row
from rehap_webapp.records import from_history, parse_live


def _state(seq: int = 7) -> State:
    link = LinkState(reference_deg=1.25, position_deg=1.5, velocity_deg_s=-0.5, output_duty=0.1)
    return State(device_id="rig-1", seq=seq, job_id="job-1", device_time_us=70_000, state="running",
                 queue_credits=8, femur=link, tibia=link)


def _records() -> list:
    return [_state(),
            JobProgress(device_id="rig-1", seq=8, job_id="job-1", state="running", progress=0.5, elapsed_s=1.0,
                        remaining_s=1.0, total_s=2.0),
            JobTransitionEvent(device_id="rig-1", seq=9, job_id="job-1", previous="running", current="failed",
                               reason="fault")]


@pytest.mark.parametrize("model", _records(), ids=lambda m: m.topic)
def test_a_live_record_and_the_same_record_from_history_store_the_same_row(model) -> None:
    published = model.model_dump_json()
    live, backfilled = parse_live(published.encode()), from_history(parse_record(published))
    assert live.payload == published == backfilled.payload  # as published: no re-serialising
    assert _row(3, live) == _row(3, backfilled)
    assert live.model() == model and (live.seq, live.topic, live.job_id) == (model.seq, model.topic, "job-1")


def test_a_state_row_has_its_numbers_in_columns_and_other_rows_none() -> None:
    state, progress, _ = (_row(1, parse_live(m.model_dump_json().encode())) for m in _records())
    assert (state["seq"], state["device_state"], state["femur_position_deg"], state["tibia_velocity_deg_s"]) == (
        7, "running", 1.5, -0.5)
    assert progress.keys() == state.keys()  # one executemany takes its columns from the first row
    assert progress["device_state"] is None and progress["femur_position_deg"] is None


@pytest.mark.parametrize("change, says", [
    (None, "JSON object"),
    ({"topic": "status"}, "topic"),
    ({"seq": 0}, "seq"),
    ({"seq": True}, "seq"),
    ({"device_id": None}, "device_id"),
    ({"gateway_time_s": "now"}, "gateway_time_s"),
    ({"femur": {"reference_deg": 1.0, "position_deg": "x", "velocity_deg_s": 0.0}}, "femur"),
    ({"tibia": None}, "tibia"),
    ({"state": 3}, "state"),
])
def test_a_payload_missing_what_is_stored_is_refused_saying_which_field(change, says) -> None:
    data = json.loads(_state().model_dump_json())
    payload = b"[1]" if change is None else json.dumps({**data, **change}).encode()
    with pytest.raises(ValueError, match=says):
        parse_live(payload)


def test_the_recorder_moves_an_unfinished_run_on_and_never_changes_a_final_state_back(web, patient_id,
                                                                                      routine_id) -> None:
    from rehap_webapp.db.models import Run, RunRecord
    from rehap_webapp.recorder import RunRecorder, _Job

    def run(job_id: str, state: str, reason: str | None = None) -> int:
        with web.app.state.db.sessions() as session:
            row = Run(job_id=job_id, device_id="rig-1", patient_id=patient_id, routine_id=routine_id,
                      routine_version=1, controller="paper", limits={}, state=state, reason=reason, progress=0.25,
                      planned_s=2.0, segments_total=1, created_by="t", created_s=1.0, gaps=[])
            session.add(row)
            session.commit()
            return row.id

    def progress(seq: int, job_id: str, state: str, value: float):
        return parse_live(JobProgress(device_id="rig-1", seq=seq, job_id=job_id, state=state, progress=value,
                                      elapsed_s=1.0, remaining_s=1.0, total_s=2.0).model_dump_json().encode())

    def transition(seq: int, job_id: str, current: str, reason: str):
        return parse_live(JobTransitionEvent(device_id="rig-1", seq=seq, job_id=job_id, previous="running",
                                             current=current, reason=reason).model_dump_json().encode())

    going, ended = run("job-a", "running"), run("job-b", "cancelled", "cancelled by the therapist")
    recorder = RunRecorder(web.app.state.db)
    told = []  # what the reports are told was stored, after each commit
    recorder.on_stored = lambda run_id, created_s, rows, first: told.append((run_id, [row["seq"] for row in rows], first))
    recorder._jobs.update({("rig-1", "job-a"): _Job("rig-1", going), ("rig-1", "job-b"): _Job("rig-1", ended)})
    recorder._write([progress(1, "job-a", "running", 0.5), progress(2, "job-b", "running", 0.9)])
    recorder.on_stored = lambda *args: 1 / 0  # a failure there is logged: the batch is not retried
    recorder._write([transition(3, "job-a", "failed", "fault 3"), transition(4, "job-b", "failed", "fault 4"),
                     progress(2, "job-b", "running", 0.9)])  # an already stored seq is skipped
    assert told == [(going, [1], True), (ended, [2], True)]  # the first of each run stored
    assert web.app.state.recorder.on_stored == web.app.state.reports.stored  # the app's recorder feeds its reports
    with web.app.state.db.sessions() as session:
        a, b = session.get(Run, going), session.get(Run, ended)
        stored = sorted(session.query(RunRecord.run_id, RunRecord.seq).all())
    assert (a.state, a.progress, a.reason, a.ended_s is not None) == ("failed", 0.5, "fault 3", True)
    assert (b.state, b.progress, b.reason, b.ended_s) == ("cancelled", 0.25, "fault 4", None)
    assert stored == [(going, 1), (going, 3), (ended, 2), (ended, 4)]


def test_the_recorder_stores_records_while_every_request_connection_is_taken(web, patient_id, routine_id) -> None:
    """A webapp busy answering requests (its pool all checked out) once
    stopped storing every run: the recorder writes through its own connection."""
    from rehap_webapp.db.engine import Database
    from rehap_webapp.db.models import Run, RunRecord
    from rehap_webapp.recorder import RunRecorder, _Job

    busy = Database(web.app.state.db.url, pool_size=1, max_overflow=0)
    with busy.sessions() as session:
        row = Run(job_id="job-p", device_id="rig-1", patient_id=patient_id, routine_id=routine_id, routine_version=1,
                  controller="paper", limits={}, state="running", progress=0.0, planned_s=2.0, segments_total=1,
                  created_by="t", created_s=1.0, gaps=[])
        session.add(row)
        session.commit()
        run_id = row.id
    recorder = RunRecorder(busy)
    held = busy.engine.connect()  # the request pool's only connection, taken
    try:
        recorder._jobs[("rig-1", "job-p")] = _Job("rig-1", run_id)
        recorder._write([parse_live(JobProgress(device_id="rig-1", seq=1, job_id="job-p", state="running", progress=0.5,
                                                elapsed_s=1.0, remaining_s=1.0, total_s=2.0).model_dump_json().encode())])
    finally:
        held.close()
        recorder.close()
    with busy.sessions() as session:
        assert session.query(RunRecord.seq).filter(RunRecord.run_id == run_id).all() == [(1,)]
        assert session.get(Run, run_id).progress == 0.5
    busy.close()
