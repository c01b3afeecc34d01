"""The webapp endpoints the console added, in-process (no browser, no device):
the language preference, the capture line, the message catalogues."""

from __future__ import annotations

import re

from console_harness import ROOT


def test_the_language_is_kept_per_user(web) -> None:
    therapist, observer = web.client("therapist"), web.client("observer")
    assert therapist.get("/api/auth/me/preferences").json() == {"language": "en"}
    assert therapist.put("/api/auth/me/preferences", json={"language": "es"}).json() == {"language": "es"}
    assert therapist.get("/api/auth/me/preferences").json() == {"language": "es"}
    assert observer.get("/api/auth/me/preferences").json() == {"language": "en"}
    assert therapist.put("/api/auth/me/preferences", json={"language": "fr"}).status_code == 422
    no_csrf = therapist.put("/api/auth/me/preferences", json={"language": "en"}, headers={"X-CSRF-Token": ""})
    assert no_csrf.status_code == 403
    token = web.token("observer")
    assert web.anon.put("/api/auth/me/preferences", json={"language": "es"},
                        headers={"Authorization": f"Bearer {token}"}).status_code == 409


def test_a_captured_line_respects_the_patient_speed_limit(therapist, patient_id) -> None:
    reply = therapist.post("/api/capture/line", json={"patient_id": patient_id, "from": {"femur_deg": 0, "tibia_deg": 0},
                                                        "to": {"femur_deg": 30.04, "tibia_deg": 10}})
    assert reply.status_code == 200, reply.text
    body = reply.json()
    # 30 deg at 10 deg/s peaks at 2.6018 * 30 / T: T >= 7.806 s, rounded up to a tenth
    assert body == {"line": "t7.9a30b10", "duration_s": 7.9, "femur_deg": 30.0, "tibia_deg": 10.0}
    same = therapist.post("/api/capture/line", json={"patient_id": patient_id, "from": {"femur_deg": 5, "tibia_deg": 5},
                                                       "to": {"femur_deg": 5, "tibia_deg": 5}}).json()
    assert same["line"] == "t1a5b5"
    outside = therapist.post("/api/capture/line", json={"patient_id": patient_id, "from": {"femur_deg": 0, "tibia_deg": 0},
                                                          "to": {"femur_deg": 80, "tibia_deg": 0}})
    assert outside.status_code == 422 and "t" in outside.json()["detail"]


def test_capture_and_discomfort_need_a_gateway(web, patient_id) -> None:
    therapist, observer = web.client("therapist"), web.client("observer")
    assert therapist.post("/api/devices/rig-1/jog", json={"patient_id": patient_id, "femur_deg": 5}).status_code == 503
    assert observer.post("/api/devices/rig-1/jog", json={"patient_id": patient_id, "femur_deg": 5}).status_code == 403
    assert observer.post("/api/devices/rig-1/jog/keepalive").status_code == 403
    assert observer.post("/api/devices/rig-1/discomfort").status_code == 503  # any role may press it
    assert observer.get(f"/api/patients/{patient_id}/discomfort").json() == []


def test_both_message_catalogues_have_the_same_keys() -> None:
    folder = ROOT / "webapp/console/src/messages"
    keys = {name: set(re.findall(r'^\s+"?([\w.]+)"?:', (folder / f"{name}.ts").read_text(), re.M)) for name in ("en", "es")}
    assert len(keys["en"]) > 100 and keys["en"] == keys["es"], keys["en"] ^ keys["es"]


def test_the_console_page_is_served_and_needs_no_other_site(web) -> None:
    page = web.anon.get("/")
    assert page.status_code in (200, 503)  # 503 saying how to build it when the bundle is missing
    if page.status_code == 200:
        # the bundle is inlined (the public surface stays this page); nothing is loaded from elsewhere
        assert '<script type="module">' in page.text and "<!-- console.js -->" not in page.text
        assert not re.search(r'(src|href)="(https?:)?//', page.text)
