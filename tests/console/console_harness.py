"""The console browser tests' harness (fixtures in conftest.py; a module of
its own name so that tests/console and tests/teach collect together, and so
that bench/console can use it):

- ``Console``: one real stack: ``rehap-sim`` and ``rehap gateway`` in their
  own processes (tests/webapp/conftest.py's ``Stack``) and the webapp served
  by uvicorn on a free 127.0.0.1 port, with a user per role, a patient and
  the device present;
- ``new_page``: a fresh browser context (a size of ``SIZES``) signed in;
- ``screenshot``: into var/screenshots/ (gitignored).
"""

from __future__ import annotations

import os
import shutil
import threading
from pathlib import Path
from typing import Any

from support.modules import load_module

ROOT = Path(__file__).resolve().parents[2]
SCREENSHOTS = ROOT / "var" / "screenshots"
BUNDLE = ROOT / "webapp/src/rehap_webapp/static/console/console.js"
SIZES = {"desktop": (1280, 800), "tablet-landscape": (1280, 800), "tablet-portrait": (800, 1280)}

webapp_fixtures = load_module("webapp_fixtures", ROOT / "tests/webapp/conftest.py")
PASSWORDS, PATIENT = webapp_fixtures.PASSWORDS, webapp_fixtures.PATIENT
wait_for, free_port = webapp_fixtures.wait_for, webapp_fixtures.free_port


def chromium_path() -> str | None:
    path = os.environ.get("REHAP_CHROMIUM") or shutil.which("chromium") or "/usr/bin/chromium"
    return path if os.path.isfile(path) and os.access(path, os.X_OK) else None


class Console:
    """The webapp on uvicorn (in a thread) in front of a real sim + gateway."""

    def __init__(self, workdir: Path) -> None:
        self.stack = webapp_fixtures.Stack(workdir, device_id="sim-console").start()
        self.server: Any = None
        try:
            self._serve(workdir)
        except BaseException:
            self.close()  # never a simulator or gateway left behind
            raise

    def _serve(self, workdir: Path) -> None:
        import uvicorn

        from rehap_webapp.app import create_app
        from rehap_webapp.auth import create_user
        from rehap_webapp.settings import WebSettings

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

        self.http = httpx.Client(base_url=self.url, timeout=30)  # generous: a loaded VM
        reply = self.http.post("/api/auth/login", json={"username": "therapist", "password": PASSWORDS["therapist"]})
        assert reply.status_code == 200, reply.text
        self.http.headers["X-CSRF-Token"] = reply.json()["csrf_token"]
        self.http.cookies.set("rehap_session", reply.cookies.get("rehap_session"))
        self.patient_id = self.http.post("/api/patients", json=PATIENT).json()["id"]
        assert wait_for(self.device_ready, 60), "the simulated device never showed up idle"

    def device(self) -> dict[str, Any]:
        return self.http.get(f"/api/devices/{self.device_id}").json()

    def device_ready(self) -> bool:
        reply = self.http.get(f"/api/devices/{self.device_id}")
        return reply.status_code == 200 and reply.json()["present"] and reply.json()["state"] in ("idle", "locked")

    def close(self) -> None:
        if self.server is not None:
            self.server.should_exit = True
            if getattr(self, "thread", None) is not None:
                self.thread.join(15)
        self.stack.stop()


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
    context.set_default_timeout(30_000)  # generous: a loaded 2-core VM
    page = context.new_page()
    page.on("pageerror", lambda error: page.errors.append(str(error)))
    page.errors = []
    if role:
        sign_in(page, console, role)
    return page


def screenshot(page: Any, name: str) -> Path:
    SCREENSHOTS.mkdir(parents=True, exist_ok=True)
    path = SCREENSHOTS / f"{name}.png"
    page.screenshot(path=str(path), full_page=False)
    return path
