"""Fixtures for the console's browser tests.

- ``console``: one real stack for the whole session: ``rehap-sim`` and
  ``rehap gateway`` in their own processes (tests/webapp/conftest.py's
  ``Stack``) and the webapp served by uvicorn on a free 127.0.0.1 port, with
  a user per role, a patient and the device present.
- ``browser``: Debian's chromium (``/usr/bin/chromium``, or ``$REHAP_CHROMIUM``)
  driven by Playwright for Python; no browser is ever downloaded. Where
  there is none (or the console is not bundled) the tests are skipped,
  saying so; in CI (``CI`` set, .ci/run installs chromium) they fail instead.
- ``page``: a fresh context (1280×800) signed in as the therapist.

Screenshots go to var/screenshots/ (gitignored).
"""

from __future__ import annotations

import importlib.util
import os
import shutil
import threading
import time
from pathlib import Path
from typing import Any, Iterator

import pytest

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "var" / "screenshots"
BUNDLE = ROOT / "webapp/src/rehap_webapp/static/console/console.js"
SIZES = {"desktop": (1280, 800), "tablet-landscape": (1280, 800), "tablet-portrait": (800, 1280)}

_spec = importlib.util.spec_from_file_location("webapp_fixtures", ROOT / "tests/webapp/conftest.py")
webapp_fixtures = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(webapp_fixtures)
PASSWORDS, PATIENT = webapp_fixtures.PASSWORDS, webapp_fixtures.PATIENT
wait_for, free_port = webapp_fixtures.wait_for, webapp_fixtures.free_port


def chromium_path() -> str | None:
    path = os.environ.get("REHAP_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    return path if os.path.isfile(path) and os.access(path, os.X_OK) else None


def _missing(reason: str) -> None:
    if os.environ.get("CI"):
        pytest.fail(f"{reason} (CI must run the browser tests: .ci/run installs chromium)")
    pytest.skip(reason)


class Console:
    """The webapp on uvicorn (in a thread) in front of a real sim + gateway."""

    def __init__(self, workdir: Path) -> None:
        import uvicorn

        from rehap_webapp.app import create_app
        from rehap_webapp.auth import create_user
        from rehap_webapp.settings import WebSettings

        self.stack = webapp_fixtures.Stack(workdir, device_id="sim-console").start()
        self.device_id = self.stack.device_id
        self.port = free_port()
        self.url = f"http://127.0.0.1:{self.port}"
        self.app = create_app(WebSettings(data_dir=workdir / "web", host="127.0.0.1", port=self.port), self.stack.zenoh())
        with self.app.state.db.sessions() as db:
            for role, password in PASSWORDS.items():
                create_user(db, role, role, password)
            db.commit()
        config = uvicorn.Config(self.app, host="127.0.0.1", port=self.port, log_level="warning", ws="websockets-sansio")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, name="console-uvicorn", daemon=True)
        self.thread.start()
        assert wait_for(lambda: self.server.started, 20), "uvicorn did not start"
        import httpx

        self.http = httpx.Client(base_url=self.url, timeout=10)
        reply = self.http.post("/api/auth/login", json={"username": "therapist", "password": PASSWORDS["therapist"]})
        assert reply.status_code == 200, reply.text
        self.http.headers["X-CSRF-Token"] = reply.json()["csrf_token"]
        self.http.cookies.set("rehap_session", reply.cookies.get("rehap_session"))
        self.patient_id = self.http.post("/api/patients", json=PATIENT).json()["id"]
        assert wait_for(self.device_ready, 20), "the simulated device never showed up idle"

    def device(self) -> dict[str, Any]:
        return self.http.get(f"/api/devices/{self.device_id}").json()

    def device_ready(self) -> bool:
        reply = self.http.get(f"/api/devices/{self.device_id}")
        return reply.status_code == 200 and reply.json()["present"] and reply.json()["state"] in ("idle", "locked")

    def close(self) -> None:
        self.server.should_exit = True
        self.thread.join(15)
        self.stack.stop()


@pytest.fixture(scope="session")
def console(tmp_path_factory) -> Iterator[Console]:
    if webapp_fixtures.find_sim() is None:
        _missing("rehap-sim is not built (make device): the console tests drive it")
    c = Console(tmp_path_factory.mktemp("console"))
    yield c
    c.close()


@pytest.fixture(scope="module")  # not session: a live sync Playwright leaves its loop "running", and every later asyncio.run() in the session fails
def browser() -> Iterator[Any]:
    path = chromium_path()
    if path is None:
        _missing("no chromium here (apt-get install chromium, or set REHAP_CHROMIUM): browser tests skipped")
    if not BUNDLE.is_file():
        _missing("the console is not bundled (make console): browser tests skipped")
    from playwright.sync_api import sync_playwright

    with sync_playwright() as p:
        browser = p.chromium.launch(executable_path=path, headless=True, args=[
            "--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage", "--no-first-run",
            "--disable-background-networking", "--disable-component-update", "--disable-sync",
            "--host-resolver-rules=MAP * ~NOTFOUND, EXCLUDE 127.0.0.1"])  # loopback only, even outside the netns
        yield browser
        browser.close()


def sign_in(page: Any, console: Console, role: str = "therapist") -> None:
    page.goto(console.url + "/")
    page.fill("#username", role)
    page.fill("#password", PASSWORDS[role])
    page.click("#signin-button")
    page.wait_for_selector(".topbar")


def new_page(browser: Any, console: Console, size: str = "desktop", role: str | None = "therapist") -> Any:
    width, height = SIZES[size]
    context = browser.new_context(viewport={"width": width, "height": height}, device_scale_factor=1,
                                  has_touch=size.startswith("tablet"))
    context.set_default_timeout(10_000)
    page = context.new_page()
    page.on("pageerror", lambda error: page.errors.append(str(error)))
    page.errors = []
    if role:
        sign_in(page, console, role)
    return page


@pytest.fixture
def page(browser, console) -> Iterator[Any]:
    p = new_page(browser, console)
    yield p
    assert p.errors == [], f"errors in the page: {p.errors}"
    p.context.close()


def screenshot(page: Any, name: str) -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=False)
    return path


# the in-process webapp fixtures (TestClient, no Zenoh) for test_console_api.py
web = webapp_fixtures.web
therapist = webapp_fixtures.therapist
patient_id = webapp_fixtures.patient_id
cheap_argon2 = webapp_fixtures.cheap_argon2
