"""Teach mode in a real browser: Debian's chromium (no download) through
Playwright, the webapp on uvicorn at 127.0.0.1, viser behind /teach/. The
leg is posed through the API (dragging a ring headless is impractical), the
panel's "Add position" is clicked, and a t line comes out. Screenshot:
var/screenshots/teach.png. Skipped, saying why, without Playwright or chromium."""

from __future__ import annotations

import math
import os
import shutil
import threading
from pathlib import Path

import pytest

from rehap_routines import trajectory

from teach_harness import PASSWORDS, PATIENT, free_port, wait_for

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "var" / "screenshots"
PANEL_TIMEOUT_MS = 240_000  # viser's page is 800 kB of script on a software-rendered canvas: slow on a loaded 2-core VM


def _chromium() -> str | None:
    path = os.environ.get("REHAP_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    return path if os.path.isfile(path) and os.access(path, os.X_OK) else None


@pytest.fixture
def served(tmp_path):
    import httpx
    import uvicorn

    from rehap_webapp.app import create_app
    from rehap_webapp.auth import create_user
    from rehap_webapp.settings import WebSettings

    port = free_port()
    app = create_app(WebSettings(data_dir=tmp_path / "web", host="127.0.0.1", port=port, cookie_secure=False))
    with app.state.db.sessions() as db:
        create_user(db, "therapist", "therapist", PASSWORDS["therapist"])
        db.commit()
    server = uvicorn.Server(uvicorn.Config(app, host="127.0.0.1", port=port, log_level="warning",
                                           ws="websockets-sansio"))
    thread = threading.Thread(target=server.run, name="teach-uvicorn", daemon=True)
    thread.start()
    assert wait_for(lambda: server.started, 20), "uvicorn did not start"
    url = f"http://127.0.0.1:{port}"
    http = httpx.Client(base_url=url, timeout=15, trust_env=False)
    reply = http.post("/api/auth/login", json={"username": "therapist", "password": PASSWORDS["therapist"]})
    http.headers["X-CSRF-Token"] = reply.json()["csrf_token"]
    yield url, http, app
    http.close()
    server.should_exit = True
    thread.join(20)
    assert not app.state.teach.started


def _launch(sync_api, playwright):
    chromium = _chromium()
    if chromium is None:
        pytest.skip("no chromium at /usr/bin/chromium (apt-get install chromium): the teach browser test needs it")
    return playwright.chromium.launch(executable_path=chromium, headless=True,
                                      args=["--enable-unsafe-swiftshader", "--use-angle=swiftshader",
                                            "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1"])


def _signed_in_page(browser, url: str, size=(1280, 800)):
    context = browser.new_context(viewport={"width": size[0], "height": size[1]})
    context.set_default_timeout(60_000)  # viser's page keeps a loaded 2-core VM busy
    login = context.request.post(f"{url}/api/auth/login",
                                 data={"username": "therapist", "password": PASSWORDS["therapist"]})
    assert login.ok, login.text()
    return context.new_page()


def test_teach_mode_in_chromium_shows_the_leg_and_writes_a_line(served) -> None:
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is not installed")
    url, http, app = served
    patient_id = http.post("/api/patients", json=PATIENT).json()["id"]
    session = http.post("/api/teach/session", json={"patient_id": patient_id, "routine_text": "t10a10b5\n"}).json()
    view = session["view"]
    with sync_api.sync_playwright() as playwright:
        browser = _launch(sync_api, playwright)
        try:
            page = _signed_in_page(browser, url)
            page.goto(url + session["url"])
            add = page.get_by_role("button", name="Add position")
            add.wait_for(timeout=PANEL_TIMEOUT_MS)  # the panel came over the proxied WebSocket
            assert page.get_by_text("Ana Example").first.is_visible()
            for femur, tibia in ((40, 70), (25, 30)):
                assert http.post("/api/teach/pose", json={"view": view, "femur_deg": femur,
                                                          "tibia_deg": tibia}).status_code == 200
                page.wait_for_timeout(400)
                add.click()
                assert wait_for(lambda: len(http.get("/api/teach/lines", params={
                    "view": view, "after": session["last_seq"]}).json()["lines"]) >= (1 if femur == 40 else 2), 10)
            page.wait_for_timeout(1500)  # let the ghost legs and the panel redraw
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            page.screenshot(path=str(SCREENSHOTS / "teach.png"))
        finally:
            browser.close()
    lines = http.get("/api/teach/lines", params={"view": view, "after": session["last_seq"]}).json()["lines"]
    # the knee is the slower link both times: 65 deg, then 40 deg, at 10 deg/s
    expected = [math.ceil(trajectory.shortest_duration(d, 10) * 1000) / 1000 for d in (65, 40)]
    assert [line["text"] for line in lines] == [f"t{expected[0]:g}a40b70", f"t{expected[1]:g}a25b30"]


def test_two_browser_contexts_teach_two_patients_apart(served) -> None:
    """Two therapists' tabs (two browser contexts), two patients: each sees its own patient's leg and
    panel, moves only its own leg, and its Add position writes only its own lines."""
    sync_api = pytest.importorskip("playwright.sync_api", reason="Playwright for Python is not installed")
    url, http, app = served
    ana = http.post("/api/patients", json=PATIENT).json()["id"]
    bo = http.post("/api/patients", json={**PATIENT, "name": "Bo Tall", "identifier": "MRN-0002", "height_m": 1.95})
    assert bo.status_code == 201, bo.text
    views = [http.post("/api/teach/session", json={"patient_id": pid, "routine_text": ""}).json()
             for pid in (ana, bo.json()["id"])]
    teach = app.state.teach
    with sync_api.sync_playwright() as playwright:
        browser = _launch(sync_api, playwright)
        try:
            pages = [_signed_in_page(browser, url), _signed_in_page(browser, url, (800, 1280))]
            for page, view in zip(pages, views):
                page.goto(url + view["url"])
                page.get_by_role("button", name="Add position").wait_for(timeout=PANEL_TIMEOUT_MS)
            assert pages[0].get_by_text("Ana Example").first.is_visible()
            assert pages[1].get_by_text("Bo Tall").first.is_visible()
            assert pages[0].get_by_text("Bo Tall").count() == 0 and pages[1].get_by_text("Ana Example").count() == 0
            for page, height_m in zip(pages, (1.70, 1.95)):  # each patient's own link lengths
                assert page.get_by_text(f"Thigh {0.245 * height_m:.3f} m").first.is_visible()
            scenes = [teach.scenes(view["view"]) for view in views]
            assert [len(s) for s in scenes] == [1, 1] and scenes[0][0].client.client_id != scenes[1][0].client.client_id
            http.post("/api/teach/pose", json={"view": views[1]["view"], "femur_deg": 30, "tibia_deg": 20})
            pages[1].wait_for_timeout(400)
            pages[1].get_by_role("button", name="Add position").click()
            assert wait_for(lambda: teach.views[views[1]["view"]].lines, 10)
            pages[0].wait_for_timeout(800)
            assert teach.views[views[0]["view"]].lines == [] and teach.views[views[0]["view"]].pose.femur_deg == 0
            SCREENSHOTS.mkdir(parents=True, exist_ok=True)
            for name, page in zip(("teach-two-a", "teach-two-b-portrait"), pages):
                page.screenshot(path=str(SCREENSHOTS / f"{name}.png"))
        finally:
            browser.close()
    assert [line.text for line in teach.views[views[1]["view"]].lines] == [
        f"t{math.ceil(trajectory.shortest_duration(30, 10) * 1000) / 1000:g}a30b20"]
