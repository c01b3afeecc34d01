"""Devices and runs against the real rehap-sim and the real gateway (each in its own process).

The e-stop test is last: the fault it latches stays on the module's device.
"""

from __future__ import annotations

import csv
import io
import sqlite3
import time
from datetime import datetime, timedelta, timezone

import pytest
from fhir.resources.R4B.bundle import Bundle
from sqlalchemy import select
from starlette.websockets import WebSocketDisconnect

from rehap_webapp.db.models import AuditEntry

from conftest import PATIENT, SHORT_ROUTINE, wait_for

LONG_ROUTINE = "t1a1b1\nd3\nt1a0.5b0.5\nd3\n"


def _setup(client, routine: str = SHORT_ROUTINE, name: str = "r") -> tuple[int, int]:
    patient = client.post("/api/patients", json=PATIENT).json()["id"]
    routine_id = client.post("/api/routines", json={"name": name, "text": routine}).json()["id"]
    return patient, routine_id


def _start(client, device_id: str, patient: int, routine: int, **extra):
    body = {"routine_id": routine, "patient_id": patient, "controller": "paper", "resistance_sensitivity": 0.0, **extra}
    return client.post(f"/api/devices/{device_id}/runs", json=body)


def _final(client, run_id: int, timeout_s: float = 30.0) -> dict:
    assert wait_for(lambda: client.get(f"/api/runs/{run_id}").json()["state"] in
                    ("completed", "cancelled", "failed", "interrupted"), timeout_s)
    return client.get(f"/api/runs/{run_id}").json()


def gateway_seqs(stack, job_id: str) -> list[int]:
    """What the gateway itself recorded for the job (its SQLite recording)."""
    with sqlite3.connect(f"file:{stack.gateway_db}?mode=ro", uri=True) as db:
        return [row[0] for row in db.execute("SELECT seq FROM records WHERE job_id = ? ORDER BY seq", (job_id,))]


def test_devices_come_from_liveliness_with_their_state(live_web, stack) -> None:
    client = live_web.client("observer")
    devices = client.get("/api/devices").json()
    assert [d["id"] for d in devices] == [stack.device_id]
    assert devices[0]["present"] and devices[0]["state"] in ("idle", "locked") and devices[0]["femur_deg"] is not None
    assert client.get("/api/devices/ghost").status_code == 404
    assert client.get("/api/devices/bad%20id").status_code == 422


def test_a_run_driven_through_the_api_completes_and_is_stored_whole(live_web, stack) -> None:
    client = live_web.client("therapist")
    patient, routine = _setup(client)
    started = _start(client, stack.device_id, patient, routine)
    assert started.status_code == 201, started.text
    run = started.json()
    assert run["routine_version"] == 1 and run["planned_s"] == 3.5 and run["state"] == "queued"
    final = _final(client, run["id"])
    assert final["state"] == "completed" and final["progress"] == 1.0 and final["ended_s"]
    assert live_web.app.state.recorder.idle()
    full = client.get(f"/api/runs/{run['id']}/telemetry").json()
    ours = [r[0] for r in full["rows"]]
    report = client.get(f"/api/runs/{run['id']}/report").json()
    # every record the gateway made during the job, and nothing else (it publishes a record, then
    # commits it with the next ~100 ms: the webapp may hold the last ones before the gateway's file)
    assert wait_for(lambda: gateway_seqs(stack, run["job_id"])[-1:] == [report["records"]["last_seq"]], 5)
    gateway = gateway_seqs(stack, run["job_id"])
    assert report["records"]["count"] == len(gateway) and report["records"]["holes"] == []
    assert report["records"]["first_seq"] == gateway[0] and report["records"]["last_seq"] == gateway[-1]
    assert set(ours) <= set(gateway) and len(ours) > 250  # 100 Hz state for 3.5 s
    assert report["state"] == "completed" and report["faults"] == []
    column = {name: i for i, name in enumerate(full["columns"])}
    running = [r for r in full["rows"] if r[column["state"]] == "running"]
    for link in ("femur", "tibia"):  # the report is the telemetry's: ROM reached and tracking error while running
        positions = [r[column[f"{link}_position_deg"]] for r in running]
        errors = [abs(r[column[f"{link}_reference_deg"]] - r[column[f"{link}_position_deg"]]) for r in running]
        assert report["links"][link]["max_deg"] == pytest.approx(max(positions), abs=1e-3)
        assert report["links"][link]["min_deg"] == pytest.approx(min(positions), abs=1e-3)
        assert report["links"][link]["tracking_error_max_deg"] == pytest.approx(max(errors), abs=1e-3)
    assert max(r[column["tibia_reference_deg"]] for r in running) == pytest.approx(1.0, abs=0.01)  # t1a1b1
    assert 3.0 <= report["executed_s"] <= 3.6 and report["duration_s"] >= 3.0

    decimated = client.get(f"/api/runs/{run['id']}/telemetry?max_points=20").json()
    assert decimated["decimated"] and 20 <= len(decimated["rows"]) <= 22 and decimated["total"] == len(ours)
    text = client.get(f"/api/runs/{run['id']}/telemetry?format=csv").text
    rows = list(csv.reader(io.StringIO(text)))
    assert rows[0][:3] == ["seq", "gateway_time_s", "device_time_us"] and len(rows) == len(ours) + 1
    assert client.get(f"/api/runs/{run['id']}/telemetry?format=xml").status_code == 422
    assert client.get(f"/api/runs/{run['id']}/telemetry?max_points=1").status_code == 422

    fhir = client.get(f"/api/runs/{run['id']}/fhir")
    assert fhir.headers["content-type"].startswith("application/fhir+json")
    bundle = Bundle.model_validate_json(fhir.text)  # raises if it is not a valid R4(B) Bundle
    kinds = [entry.resource.get_resource_type() for entry in bundle.entry]
    assert kinds[:3] == ["Patient", "Device", "Procedure"] and kinds.count("Observation") == 2
    procedure = bundle.entry[2].resource
    assert procedure.status == "completed" and procedure.code.coding[0].code == "710830005"
    knee = [e.resource for e in bundle.entry if e.resource.get_resource_type() == "Observation"][1]
    assert knee.valueQuantity.code == "deg" and knee.valueQuantity.system == "http://unitsofmeasure.org"
    assert knee.valueQuantity.value == pytest.approx(report["links"]["tibia"]["range_deg"], abs=0.01)

    today = datetime.now(timezone.utc)
    assert [r["id"] for r in client.get(f"/api/runs?patient_id={patient}").json()] == [run["id"]]
    assert client.get(f"/api/runs?patient_id={patient + 1}").json() == []
    assert [r["id"] for r in client.get(f"/api/runs?device_id={stack.device_id}").json()] == [run["id"]]
    since = (today - timedelta(hours=1)).isoformat()
    assert len(client.get("/api/runs", params={"since": since}).json()) == 1
    assert client.get("/api/runs", params={"until": since}).json() == []
    assert client.get("/api/runs?since=yesterday").status_code == 422
    for missing in ("", "/telemetry", "/report", "/fhir"):
        assert client.get(f"/api/runs/999{missing}").status_code == 404
    with live_web.app.state.db.sessions() as session:
        entry = session.scalar(select(AuditEntry).where(AuditEntry.action == "start_job"))
    assert (entry.actor, entry.outcome, entry.device_id, entry.patient_id, entry.run_id) == (
        "therapist", "accepted", stack.device_id, patient, run["id"])
    assert client.delete(f"/api/patients/{patient}").status_code == 409  # a patient with a history is kept
    assert client.delete(f"/api/routines/{routine}").status_code == 409


def test_hold_resume_cancel_and_the_wrong_state_answers_409(live_web, stack) -> None:
    client = live_web.client("therapist")
    patient, routine = _setup(client, LONG_ROUTINE)
    run = _start(client, stack.device_id, patient, routine).json()
    assert wait_for(lambda: client.get(f"/api/runs/{run['id']}").json()["state"] == "running", 10)
    # the device's card names the run of the job it runs, in the list and alone
    assert wait_for(lambda: (client.get(f"/api/devices/{stack.device_id}").json()["job"] or {}).get("run_id") == run["id"], 5)
    assert [d["job"]["run_id"] for d in client.get("/api/devices").json()] == [run["id"]]
    busy = _start(client, stack.device_id, patient, routine)
    assert busy.status_code == 409 and busy.json()["refusal"] == "job_active"
    assert client.post(f"/api/runs/{run['id']}/resume").status_code == 409  # it is not held
    assert client.post(f"/api/runs/{run['id']}/hold").status_code == 200
    assert wait_for(lambda: client.get(f"/api/runs/{run['id']}").json()["state"] == "held", 5)
    again = client.post(f"/api/runs/{run['id']}/hold")
    assert again.status_code == 409 and "held" in again.json()["detail"]
    assert client.post(f"/api/runs/{run['id']}/resume").status_code == 200
    assert client.post(f"/api/runs/{run['id']}/cancel").status_code == 200
    final = _final(client, run["id"])
    assert final["state"] == "cancelled"
    after = client.post(f"/api/runs/{run['id']}/resume")
    assert after.status_code == 409 and after.json()["detail"] == f"run {run['id']} is cancelled: there is nothing to resume"
    assert client.post("/api/runs/999/hold").status_code == 404
    with live_web.app.state.db.sessions() as session:
        actions = [(e.action, e.outcome) for e in session.scalars(select(AuditEntry).order_by(AuditEntry.id))]
    assert actions == [("start_job", "accepted"), ("start_job", "refused"), ("resume", "refused"), ("hold", "accepted"),
                       ("hold", "refused"), ("resume", "accepted"), ("cancel", "accepted")]


def test_bad_run_requests_are_refused_and_leave_no_run(live_web, stack) -> None:
    client = live_web.client("therapist")
    patient, routine = _setup(client, "t20a70b30\n", name="too-far")  # femur 70 > the patient's 60
    outside = _start(client, stack.device_id, patient, routine)
    assert outside.status_code == 422 and outside.json()["errors"][0]["line"] == 1
    assert _start(client, stack.device_id, patient + 100, routine).status_code == 404
    assert _start(client, stack.device_id, patient, routine + 100).status_code == 404
    assert _start(client, stack.device_id, patient, routine, version=7).status_code == 404
    assert _start(client, stack.device_id, patient, routine, controller="fast").status_code == 422
    assert _start(client, stack.device_id, patient, routine, resistance_sensitivity=2).status_code == 422
    assert _start(client, "ghost", patient, routine).status_code == 404
    assert client.get("/api/runs").json() == []


def test_live_push_is_throttled_to_the_rate_asked_and_authenticated(live_web, stack) -> None:
    token = live_web.token("observer")
    with live_web.anon.websocket_connect(f"/api/live?state_hz=5&devices={stack.device_id}",
                                         headers={"Authorization": f"Bearer {token}"}) as ws:
        hello = ws.receive_json()
        assert hello == {"topic": "hello", "state_hz": 5.0, "devices": [stack.device_id]}
        started, states = time.monotonic(), []
        while time.monotonic() - started < 2.0:
            message = ws.receive_json()
            if message["topic"] == "state":
                states.append(message)
        assert 6 <= len(states) <= 12, len(states)  # 5 Hz, not the device's 100 Hz
        assert all(s["device_id"] == stack.device_id for s in states)
        ws.send_json({"state_hz": 1000})
        assert ws.receive_json()["topic"] in ("error", "state")
    cookie = {"Cookie": f"rehap_session={live_web.client('observer').cookies['rehap_session']}"}
    for origin in (None, "https://evil.example"):  # a cookie without this site's Origin
        with pytest.raises(WebSocketDisconnect) as refused:
            with live_web.anon.websocket_connect("/api/live", headers={**cookie, **({"Origin": origin} if origin else {})}) as ws:
                ws.receive_json()
        assert refused.value.code == 4403
    with live_web.anon.websocket_connect("/api/live", headers={**cookie, "Origin": "https://testserver"}) as ws:
        assert ws.receive_json()["topic"] == "hello"


def test_any_signed_in_user_may_press_e_stop_and_it_is_audited(live_web, stack) -> None:
    observer = live_web.client("observer")
    reply = observer.post(f"/api/devices/{stack.device_id}/estop")
    assert reply.status_code == 200 and reply.json()["status"] == "accepted"
    assert observer.post("/api/devices/bad%20id/estop").status_code == 422
    with live_web.app.state.db.sessions() as session:
        entry = session.scalar(select(AuditEntry).where(AuditEntry.action == "estop"))
    assert (entry.actor, entry.role, entry.outcome, entry.device_id) == ("observer", "observer", "accepted", stack.device_id)
