"""The therapist console in a real browser (Debian's chromium via Playwright)
against a real stack: rehap-sim + gateway + webapp on 127.0.0.1.

Order matters: the e-stop test is last (the fault it latches stays on the
session's device), and the screenshots come after the runs so that the
patient's history has sessions to plot.
"""

from __future__ import annotations

import json
import math
import time

import pytest

from rehap_routines import trajectory

from console_harness import ROOT, SCREENSHOTS, SIZES, new_page, screenshot, sign_in, wait_for

SHORT = "; small slow moves the simulated plant follows\nt1a1b1\nd1\nt1a0.5b0.5\nd0.5\n"
LONG = "t1a1b1\nd3\nt1a0.5b0.5\nd6\n"
PERF_FILE = ROOT / "var" / "console-perf.json"
TEACH_PANEL_TIMEOUT_MS = 240_000  # viser's page is 800 kB of script on a software-rendered canvas: slow on a loaded 2-core VM


def set_routine(page, text: str) -> None:
    page.click(".cm-content")
    page.keyboard.press("Control+a")
    page.keyboard.press("Delete")
    page.keyboard.type(text)


def new_routine(page, console, name: str, text: str) -> int:
    page.goto(console.url + "/#/editor")
    page.wait_for_selector(".cm-content")
    page.select_option("#patient-select", str(console.patient_id))
    page.fill("#routine-name", name)
    set_routine(page, text)
    page.wait_for_selector("#editor-status:has-text('no errors')")
    page.click("#save-routine")
    page.wait_for_url("**/#/editor/*")
    page.wait_for_selector("#editor-status:has-text('version 1')")
    page.wait_for_selector("#editor-status:has-text('no errors')")
    return int(page.url.rsplit("/", 1)[1])


def start_run(page) -> None:
    page.select_option("#run-controller", "paper")  # choosing one works; "rehap" runs in tests/gateway
    page.fill("#run-sensitivity", "0")
    page.click("#run-start")
    page.wait_for_selector("#run-state[data-state], .toast-error")
    assert page.locator(".toast-error").count() == 0, page.inner_text("#toasts")


def wait_idle(console) -> None:
    assert wait_for(console.device_ready, 20), f"the device is not idle: {console.device()}"


def test_sign_in_is_refused_with_a_wrong_password_then_works(browser, console) -> None:
    page = new_page(browser, console, role=None)
    page.goto(console.url + "/")
    page.fill("#username", "therapist")
    page.fill("#password", "wrong-password")
    page.click("#signin-button")
    page.wait_for_selector(".form-error:has-text('wrong user name or password')")
    screenshot(page, "signin-desktop")
    sign_in(page, console)
    page.wait_for_selector("#estop", state="visible")  # the top bar comes first; wait, do not peek
    assert page.url.endswith("#/editor")
    page.context.close()


def test_language_is_a_preference_of_the_user(page, console) -> None:
    page.select_option("#language-select", "es")
    page.wait_for_selector(".topbar nav a:has-text('Pacientes')")
    assert page.is_visible("#estop:has-text('PARO')")
    other = new_page(page.context.browser, console)  # a new sign-in reads it back from the server
    other.wait_for_selector(".topbar nav a:has-text('Pacientes')")
    assert other.evaluate("document.documentElement.lang") == "es"
    other.select_option("#language-select", "en")
    other.wait_for_selector(".topbar nav a:has-text('Patients')")
    other.context.close()


def test_an_error_is_marked_as_you_type_then_the_fixed_routine_runs_to_100_percent(page, console) -> None:
    page.goto(console.url + "/#/editor")
    page.wait_for_selector(".cm-content")
    page.select_option("#patient-select", str(console.patient_id))
    page.fill("#routine-name", f"knee {time.time():.0f}")
    set_routine(page, "t1a1b1\nx5\nd1\n")
    page.wait_for_selector(".cm-lintRange-error")
    page.wait_for_selector("#editor-status:has-text('1 error(s)')")
    assert page.locator(".cm-lint-marker-error").count() == 1  # in the gutter of line 2
    page.hover(".cm-lintRange-error >> nth=0")
    page.wait_for_selector(".cm-tooltip-lint:has-text('unknown command')")
    screenshot(page, "editor-errors-desktop")
    set_routine(page, SHORT)
    page.wait_for_selector("#editor-status:has-text('no errors')")
    assert page.locator(".cm-lintRange-error").count() == 0
    assert "3.5 s" in page.inner_text("#routine-duration")
    page.click("#save-routine")
    page.wait_for_url("**/#/editor/*")
    page.wait_for_selector("#editor-status:has-text('version 1')")
    page.select_option("#patient-select", str(console.patient_id))

    wait_idle(console)
    page.evaluate("window.__rehapPerf.reset()")
    start_run(page)
    page.wait_for_selector("#run-state[data-state='running']", timeout=10_000)
    page.wait_for_selector("#run-percent:has-text('100 %')", timeout=30_000)
    page.wait_for_selector("#run-state[data-state='completed']", timeout=10_000)
    perf = page.evaluate("({...window.__rehapPerf})")
    screenshot(page, "editor-completed-desktop")
    longest = max([t["duration"] for t in perf["longTasks"]], default=0.0)
    PERF_FILE.parent.mkdir(parents=True, exist_ok=True)
    PERF_FILE.write_text(json.dumps({"longest_task_ms": longest, "long_tasks": len(perf["longTasks"]),
                                     "max_frame_gap_ms": perf["maxFrameGapMs"], "live_states": perf["liveStates"],
                                     "plot_draws": perf["plotDraws"], "plot_draw_ms_max": perf["plotDrawMsMax"]},
                                    indent=1))
    # measured here, judged by bench/console (no timed assertion: on a loaded VM a task waiting for a core is "long")
    assert perf["liveStates"] >= 40, perf  # 20 Hz over a 3.5 s run
    assert perf["plotDraws"] >= 20, perf
    assert perf["frames"] > 0 and perf["plotDrawMsMax"] > 0, perf
    run = console.http.get("/api/runs", params={"patient_id": console.patient_id}).json()[0]
    assert run["state"] == "completed" and run["controller"] == "paper"


def test_a_second_run_is_held_resumed_and_cancelled(page, console) -> None:
    new_routine(page, console, f"long {time.time():.0f}", LONG)
    wait_idle(console)
    start_run(page)
    page.wait_for_selector("#run-state[data-state='running']", timeout=10_000)
    time.sleep(1.5)
    screenshot(page, "editor-running-desktop")  # not in the measured run: a screenshot is itself a long task
    page.click("#run-hold")
    page.wait_for_selector("#run-state[data-state='held']")
    page.click("#run-resume")
    page.wait_for_selector("#run-state[data-state='running']")
    page.click("#run-cancel")
    page.wait_for_selector("#run-state[data-state='cancelled']", timeout=15_000)
    assert page.inner_text("#run-percent") != "100 %"
    assert console.http.get("/api/runs", params={"patient_id": console.patient_id}).json()[0]["state"] == "cancelled"


@pytest.mark.parametrize("size", ["desktop", "tablet-portrait"])
def test_every_module_renders_for_screenshots(browser, console, size) -> None:
    page = new_page(browser, console, size)
    shots = {"patients": "#/patients", "patient": f"#/patients/{console.patient_id}", "routines": "#/routines",
             "devices": "#/devices"}
    for name, hash_ in shots.items():
        page.goto(console.url + "/" + hash_)
        page.wait_for_selector("main.page .card")
        if name == "patient":
            page.wait_for_selector("#history-plot canvas")
        screenshot(page, f"{name}-{size}")
    routine = console.http.get("/api/routines").json()[0]["id"]
    page.goto(console.url + f"/#/editor/{routine}")
    page.wait_for_selector(".cm-content")
    page.select_option("#patient-select", str(console.patient_id))
    for tab in ("run", "capture", "teach"):
        page.click(f"#tab-{tab}")
        time.sleep(0.4)
        screenshot(page, f"editor-{tab}-{size}")
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= SIZES[size][0], f"the page scrolls sideways at {size}: {width} px"
    assert page.is_visible("#estop")
    assert page.errors == []
    page.context.close()


def test_discomfort_holds_the_run_and_is_logged_with_the_angles(page, console) -> None:
    new_routine(page, console, f"ouch {time.time():.0f}", LONG)
    wait_idle(console)
    start_run(page)
    page.wait_for_selector("#run-state[data-state='running']", timeout=10_000)
    time.sleep(1.5)
    page.click("#run-discomfort")
    page.wait_for_selector(".toast:has-text('Discomfort logged')")
    page.wait_for_selector("#run-state[data-state='held']", timeout=10_000)
    reports = console.http.get(f"/api/patients/{console.patient_id}/discomfort").json()
    assert reports and reports[0]["run_id"] is not None and reports[0]["femur_deg"] is not None
    page.goto(console.url + f"/#/patients/{console.patient_id}")
    page.wait_for_selector(".discomfort-list li")
    run = console.http.get("/api/runs", params={"patient_id": console.patient_id}).json()[0]
    if run["state"] not in ("completed", "cancelled", "failed", "interrupted"):
        console.http.post(f"/api/runs/{run['id']}/cancel")


def _shortest_ms(*moves_deg: float, speed_deg_s: float = 10.0) -> str:
    """The duration (as written) a taught line takes for these moves at the patient's speed limit."""
    seconds = max(trajectory.shortest_duration(abs(d), speed_deg_s) for d in moves_deg)
    return f"{math.ceil(seconds * 1000 - 1e-9) / 1000:g}"


def test_teach_mode_moves_the_virtual_leg_and_enter_writes_lines(page, console) -> None:
    new_routine(page, console, f"taught {time.time():.0f}", "; taught\n")
    page.click("#tab-teach")
    page.wait_for_selector("#teach-status:has-text('Ana Example')")  # the view is open (before the frame loads)
    page.set_default_timeout(60_000)  # viser's frame (WebGL in software, on the page's main thread) keeps it busy
    frame = page.frame_locator("#teach-frame")
    frame.get_by_role("button", name="Add position").wait_for(timeout=TEACH_PANEL_TIMEOUT_MS)  # viser, proxied
    software = frame.locator("#webgl-software-rendering button")  # headless chromium renders WebGL in software
    if software.count():
        software.first.click()
        software.first.wait_for(state="detached")
    view = page.get_attribute("#teach-status", "data-view")
    teach = console.app.state.teach

    def pose(femur: float, tibia: float) -> None:
        assert console.http.post("/api/teach/pose", json={"view": view, "femur_deg": femur,
                                                          "tibia_deg": tibia}).status_code == 200

    def editor_lines() -> list[str]:
        return page.evaluate("window.__rehapEditor.state.doc.toString()").strip().splitlines()[1:]

    # Enter with the focus on the page (not in the editor)
    pose(20, 30)
    page.click("#teach-status")
    page.keyboard.press("Enter")
    assert wait_for(lambda: len(editor_lines()) == 1, 10), editor_lines()
    # Enter with the focus inside the viser frame (its canvas)
    pose(50, 10)
    canvas = frame.locator("canvas[data-engine]")  # three.js's
    canvas.click(position={"x": 20, "y": canvas.bounding_box()["height"] - 20})
    assert page.evaluate("document.activeElement.id") == "teach-frame"
    page.keyboard.press("Enter")
    assert wait_for(lambda: len(editor_lines()) == 2, 10), editor_lines()
    # the console's button; and Enter while typing in the editor is a new line there, not a position
    pose(35, 60)
    page.click("#teach-add")
    assert wait_for(lambda: len(editor_lines()) == 3, 10), editor_lines()
    assert editor_lines() == [f"t{_shortest_ms(20, 30)}a20b30", f"t{_shortest_ms(30, 20)}a50b10",
                              f"t{_shortest_ms(15, 50)}a35b60"]
    page.wait_for_selector("#editor-status:has-text('no errors')")  # within the patient's limits, from where they start
    assert len(teach.views[view].lines) == 3
    page.wait_for_timeout(1000)  # the ghost legs and the panel redraw
    screenshot(page, "editor-teach-live-desktop")
    page.set_viewport_size({"width": SIZES["tablet-portrait"][0], "height": SIZES["tablet-portrait"][1]})
    page.wait_for_timeout(1500)
    screenshot(page, "editor-teach-live-tablet-portrait")
    width = page.evaluate("document.documentElement.scrollWidth")
    assert width <= SIZES["tablet-portrait"][0], f"the teach page scrolls sideways: {width} px"


def test_a_starting_run_is_shown_as_starting_in_both_languages(page, console) -> None:
    """A run the webapp has recorded but the gateway has not taken (``starting``): its own label,
    cancel allowed (it forbids a late start), hold, resume and a new run not."""
    from rehap_webapp.db.models import Run

    routine_id = new_routine(page, console, f"starting {time.time():.0f}", SHORT)
    with console.app.state.db.sessions() as db:
        run = Run(job_id=f"web-test-starting-{time.time_ns()}", device_id=console.device_id,
                  patient_id=console.patient_id, routine_id=routine_id, routine_version=1, controller="paper",
                  limits={}, state="starting", progress=0.0, planned_s=3.5, segments_total=4, created_by="therapist",
                  created_s=time.time(), gaps=[])
        db.add(run)
        db.commit()
        run_id = run.id
    try:
        for language, label in (("en", "starting"), ("es", "iniciando")):
            page.select_option("#language-select", language)
            page.goto(console.url + f"/#/editor/{routine_id}")
            page.click("#tab-run")
            page.wait_for_selector(f"#run-state[data-state='starting']:has-text('{label}')")
            assert page.inner_text("#run-state").endswith(label) and f"{run_id}" in page.inner_text("#run-state")
            assert page.inner_text("#run-note").strip(), "no word on what starting means"
            assert page.is_enabled("#run-cancel")
            assert not page.is_enabled("#run-hold") and not page.is_enabled("#run-resume")
            assert not page.is_enabled("#run-start")
            screenshot(page, f"editor-run-starting-{language}-desktop")
        page.goto(console.url + f"/#/patients/{console.patient_id}")  # the history names it too
        page.wait_for_selector("main.page .card td:has-text('iniciando')")
    finally:
        page.select_option("#language-select", "en")
        with console.app.state.db.sessions() as db:
            db.get(Run, run_id).state = "failed"
            db.commit()


def test_capture_mode_jogs_the_simulated_device_and_records_a_line(page, console) -> None:
    # The jog runs with the gateway's default controller (a jog command cannot ask for "paper" as
    # start_job can), so the move is small and the test follows the device's reference.
    new_routine(page, console, f"captured {time.time():.0f}", "; captured\n")
    wait_idle(console)
    sent: list[tuple[float, str]] = []
    page.on("request", lambda r: sent.append((time.monotonic(), r.url.rsplit("/", 1)[1])) if "/jog" in r.url else None)
    reference = "() => window.__rehapLive.state && window.__rehapLive.state.femur.reference_deg"
    start = page.evaluate(reference)
    page.click("#tab-capture")
    slider = page.locator("#capture-femur")
    slider.wait_for()
    box = slider.bounding_box()
    y = box["y"] + box["height"] / 2
    page.mouse.move(box["x"] + 8, y)
    page.mouse.down()
    page.mouse.move(box["x"] + 8 + (box["width"] - 16) * 0.06, y, steps=4)  # about 3.5 deg of 0..60
    page.wait_for_selector("#capture-state:has-text('moving')")
    moved = wait_for(lambda: page.evaluate(reference) > start + 0.5 or console.device()["state"] == "fault", 6)
    screenshot(page, "capture-desktop")
    page.mouse.up()
    released = time.monotonic()
    page.wait_for_selector("#capture-state:has-text('held')")
    time.sleep(1.0)  # the gateway's dead-man (500 ms) holds the leg
    # the console's side: jogs, then keep-alives only while the slider was held
    assert [u for _, u in sent][:1] == ["jog"] and "keepalive" in [u for _, u in sent], sent
    assert not [u for at, u in sent if at > released + 0.3], f"requests after the slider was let go: {sent}"
    with console.app.state.db.sessions() as db:
        from rehap_webapp.db.models import AuditEntry
        from sqlalchemy import select

        jogs = db.scalars(select(AuditEntry).where(AuditEntry.action == "jog")).all()
        assert jogs and all(j.actor == "therapist" and j.outcome == "accepted" for j in jogs)
    page.click("#capture-record")
    page.wait_for_selector(".toast:has-text('Recorded')")
    text = page.evaluate("window.__rehapEditor.state.doc.toString()")
    line = text.strip().splitlines()[-1]
    assert line.startswith("t") and "a" in line and "b" in line, text
    page.wait_for_selector("#editor-status:has-text('no errors')")
    device = console.device()
    assert moved and device["state"] != "fault", (
        f"the gateway accepted every jog but its reference did not move or the device faulted "
        f"({device['state']}, {device['fault']})")
    stopped = page.evaluate(reference)
    time.sleep(0.6)
    assert abs(page.evaluate(reference) - stopped) < 0.05, "the reference kept moving after the slider was let go"


def test_estop_from_the_button_on_every_page(page, console) -> None:
    page.goto(console.url + "/#/routines")
    page.wait_for_selector("#routines-table")
    page.click("#estop")
    page.wait_for_selector(".toast:has-text('E-stop sent')")
    assert wait_for(lambda: console.device()["state"] == "fault", 5), console.device()
    with console.app.state.db.sessions() as db:
        from rehap_webapp.db.models import AuditEntry
        from sqlalchemy import select

        entry = db.scalars(select(AuditEntry).where(AuditEntry.action == "estop").order_by(AuditEntry.id.desc())).first()
        assert entry is not None and entry.outcome == "accepted" and entry.actor == "therapist"
    assert SCREENSHOTS.is_dir()
