"""Patients (limits inside the envelope and the actuators' capacity) and routines (versions, checks)."""

from __future__ import annotations

import copy

import pytest
from sqlalchemy import func, select

from rehap_webapp.db.models import Patient, RoutineVersion

from conftest import PATIENT


def _count(web, model) -> int:
    with web.app.state.db.sessions() as session:
        return session.scalar(select(func.count()).select_from(model))


def test_a_patient_is_stored_with_link_lengths_from_height(web, therapist) -> None:
    created = therapist.post("/api/patients", json=PATIENT)
    assert created.status_code == 201
    body = created.json()
    assert body["link_lengths_m"] == {"femur": round(0.245 * 1.70, 4), "tibia": round(0.285 * 1.70, 4)}
    assert body["peak_gravity_torque_nm"]["femur"] < 144 and body["peak_gravity_torque_nm"]["tibia"] < 18
    assert body["warnings"] == []
    assert web.client("observer").get(f"/api/patients/{body['id']}").json()["limits"] == PATIENT["limits"]
    tall = therapist.post("/api/patients", json={**PATIENT, "height_m": 1.95, "weight_kg": 60})
    assert tall.status_code == 201
    assert tall.json()["link_lengths_m"]["tibia"] == 0.5  # 0.285 x 1.95 = 0.556, clamped to the device's 0.5 m
    assert any("1.5-1.8 m" in w for w in tall.json()["warnings"])


@pytest.mark.parametrize("change, where", [
    ({"height_m": 0.2}, "body.height_m"),
    ({"weight_kg": "heavy"}, "body.weight_kg"),
    ({"side": "both"}, "body.side"),
    ({"unknown": 1}, "body.unknown"),
    ({"limits": {"femur": {"min_deg": 0, "max_deg": 200, "max_speed_deg_s": 10},
                 "tibia": {"min_deg": 0, "max_deg": 90, "max_speed_deg_s": 10}}}, "body.limits.femur"),
    ({"limits": {"femur": {"min_deg": 50, "max_deg": 10, "max_speed_deg_s": 10},
                 "tibia": {"min_deg": 0, "max_deg": 90, "max_speed_deg_s": 10}}}, "body.limits.femur"),
    ({"limits": {"femur": {"min_deg": 0, "max_deg": 60, "max_speed_deg_s": 45},
                 "tibia": {"min_deg": 0, "max_deg": 90, "max_speed_deg_s": 10}}}, "body.limits.femur"),
])
def test_bad_patients_are_refused_saying_where(web, therapist, change, where) -> None:
    reply = therapist.post("/api/patients", json={**PATIENT, **change})
    assert reply.status_code == 422
    assert where in reply.json()["detail"]
    assert _count(web, Patient) == 0


def test_a_patient_beyond_the_knee_actuator_is_refused_with_the_reason(web, therapist) -> None:
    heavy = {**PATIENT, "height_m": 1.8, "weight_kg": 150,
             "limits": {"femur": {"min_deg": 0, "max_deg": 20, "max_speed_deg_s": 10},
                        "tibia": {"min_deg": 0, "max_deg": 90, "max_speed_deg_s": 10}}}
    reply = therapist.post("/api/patients", json=heavy)
    assert reply.status_code == 422
    assert "knee would have to hold" in reply.json()["detail"] and "18 N m" in reply.json()["detail"]
    assert _count(web, Patient) == 0
    # within limits that keep the shank far enough from level, the same patient fits
    narrow = copy.deepcopy(heavy)
    narrow["limits"]["tibia"] = {"min_deg": 70, "max_deg": 120, "max_speed_deg_s": 10}
    accepted = therapist.post("/api/patients", json=narrow)
    assert accepted.status_code == 201, accepted.text
    assert accepted.json()["peak_gravity_torque_nm"]["tibia"] <= 18
    assert any("80 kg" in w for w in accepted.json()["warnings"])


def test_update_and_delete_patients(web, therapist, patient_id) -> None:
    changed = therapist.put(f"/api/patients/{patient_id}", json={**PATIENT, "notes": "week 2"})
    assert changed.status_code == 200 and changed.json()["notes"] == "week 2"
    refused = therapist.put(f"/api/patients/{patient_id}", json={**PATIENT, "weight_kg": 250})
    assert refused.status_code == 422
    assert therapist.get(f"/api/patients/{patient_id}").json()["weight_kg"] == PATIENT["weight_kg"]
    assert therapist.put("/api/patients/999", json=PATIENT).status_code == 404
    assert therapist.get("/api/patients/999").json()["detail"] == "no patient 999"
    assert therapist.get("/api/patients/abc").status_code == 422
    assert [p["id"] for p in therapist.get("/api/patients").json()] == [patient_id]
    assert therapist.delete(f"/api/patients/{patient_id}").status_code == 204
    assert therapist.delete(f"/api/patients/{patient_id}").status_code == 404


def test_routines_keep_every_version(web, therapist) -> None:
    created = therapist.post("/api/routines", json={"name": "knee", "text": "t10a10b5\nt10b40\n"})
    assert created.status_code == 201
    routine = created.json()
    assert routine["latest_version"] == 1 and routine["latest"]["segments"] == 2
    saved = therapist.put(f"/api/routines/{routine['id']}", json={"text": "t10a10b5\nt10b60\n", "description": "more"})
    assert saved.status_code == 200 and saved.json()["latest_version"] == 2
    versions = therapist.get(f"/api/routines/{routine['id']}/versions").json()
    assert [v["text"] for v in versions] == ["t10a10b5\nt10b40\n", "t10a10b5\nt10b60\n"]
    assert therapist.get(f"/api/routines/{routine['id']}/versions/1").json()["text"] == "t10a10b5\nt10b40\n"
    assert therapist.get(f"/api/routines/{routine['id']}/versions/3").status_code == 404
    assert therapist.get("/api/routines").json()[0]["latest"]["version"] == 2


def test_a_routine_with_errors_is_not_saved_and_says_line_and_col(web, therapist) -> None:
    bad = therapist.post("/api/routines", json={"name": "bad", "text": "t10a10b5\nx12\nt0.1b130\n"})
    assert bad.status_code == 422
    errors = bad.json()["errors"]
    assert {(e["line"], e["col"]) for e in errors} >= {(2, 1)}
    assert all(set(e) == {"line", "col", "message"} and e["message"] for e in errors)
    assert "line 2, col 1" in bad.json()["detail"]
    assert _count(web, RoutineVersion) == 0
    good = therapist.post("/api/routines", json={"name": "good", "text": "a10\n"}).json()
    refused = therapist.put(f"/api/routines/{good['id']}", json={"text": "a500\n"})
    assert refused.status_code == 422 and refused.json()["errors"][0]["line"] == 1
    assert therapist.get(f"/api/routines/{good['id']}").json()["latest_version"] == 1
    assert _count(web, RoutineVersion) == 1


def test_routine_names_are_unique_and_bad_bodies_are_422(web, therapist, routine_id) -> None:
    assert therapist.post("/api/routines", json={"name": "short", "text": "a1"}).status_code == 409
    other = therapist.post("/api/routines", json={"name": "other", "text": "a1"}).json()
    assert therapist.put(f"/api/routines/{other['id']}", json={"name": "short", "text": "a2"}).status_code == 409
    assert therapist.post("/api/routines", json={"name": "", "text": "a1"}).status_code == 422
    assert therapist.post("/api/routines", json={"text": "a1"}).status_code == 422
    assert therapist.put("/api/routines/999", json={"text": "a1"}).status_code == 404
    assert therapist.delete(f"/api/routines/{other['id']}").status_code == 204
    assert therapist.get(f"/api/routines/{other['id']}").status_code == 404


def test_check_reports_errors_for_unsaved_text_against_envelope_or_patient(web, therapist, patient_id) -> None:
    observer = web.client("observer")
    ok = observer.post("/api/routines/check", json={"text": "t10a50b80\n"})
    assert ok.status_code == 200 and ok.json()["ok"] and ok.json()["duration_s"] == 10.0
    # the patient's femur stops at 60 deg: fine for the envelope, not for them
    against = observer.post("/api/routines/check", json={"text": "t20a70b80\n", "patient_id": patient_id}).json()
    assert not against["ok"] and against["errors"][0]["line"] == 1 and "60" in against["errors"][0]["message"]
    assert observer.post("/api/routines/check", json={"text": "t20a70b80\n"}).json()["ok"]
    syntax = observer.post("/api/routines/check", json={"text": "repeat 2\nt1a1\n"}).json()
    assert not syntax["ok"] and syntax["errors"]
    assert observer.post("/api/routines/check", json={"text": "a1", "patient_id": 999}).status_code == 404
    assert observer.post("/api/routines/check", json={"txt": "a1"}).status_code == 422
