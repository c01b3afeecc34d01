"""The FastAPI application: ``create_app(settings, zenoh)``.

The database is migrated when the app is made; the Zenoh side (device hub,
recorder, live push) starts with the app's lifespan and stops with it.
``zenoh=None`` makes an app without devices (their routes answer 503).
"""

from __future__ import annotations

import asyncio
import os
from contextlib import asynccontextmanager
from importlib import resources
from typing import Any, AsyncIterator

from fastapi import FastAPI
from fastapi.responses import HTMLResponse

from rehap_gateway.api.zenoh_config import ZenohSettings

from .admission import Admission, admission_limit
from .auth import Throttle
from .bodylimit import BodyLimit
from .db.engine import Database
from .errors import install_handlers
from .gateways import DeviceHub
from .live import LiveHub
from .live import router as live_router
from .recorder import RunRecorder
from .report import Reports
from .routers import auth, capture, devices, patients, preferences, routines, runs
from .routers import teach as teach_router
from .session_cache import SessionCache
from .settings import WebSettings
from .teach import TeachServer
from .threads import ESTOP, STOPS, on_worker_thread
from .timing import ServerTiming

__all__ = ["create_app"]

NOT_BUILT = ("<!doctype html><title>Rehap</title><h1>Rehap</h1><p>The console is not built: run <code>make console</code> "
             "(or <code>make run</code>), which bundles <code>webapp/console/</code>. The REST API is at <a href=\"/docs\">/docs</a>.</p>")


def create_app(settings: WebSettings, zenoh: ZenohSettings | None = None) -> FastAPI:
    db = Database(settings.database_url)
    db.migrate()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.live.attach(asyncio.get_running_loop())
        app.state.teach.attach(asyncio.get_running_loop())  # viser starts on first use
        app.state.recorder.start()
        if app.state.hub is not None:
            app.state.hub.start()
        try:
            yield
        finally:
            await asyncio.to_thread(app.state.teach.stop)
            if app.state.hub is not None:
                await asyncio.to_thread(app.state.hub.close)
            await asyncio.to_thread(app.state.recorder.idle, 2.0)
            app.state.recorder.close()
            db.close()

    app = FastAPI(
        title="Rehap webapp",
        version="0.1.0",
        description="REST API of the Rehap lower-limb rehabilitation robot: accounts, patients, routines, devices, "
                    "runs, telemetry, reports and FHIR export. See webapp/README.md.",
        lifespan=lifespan,
    )
    app.state.settings = settings
    app.state.db = db
    app.state.throttle = Throttle(settings.login_max_failures, settings.login_window_s, settings.login_lockout_s)
    app.state.session_cache = SessionCache(settings.session_cache_s)
    app.state.live = LiveHub()
    app.state.recorder = RunRecorder(db)
    app.state.reports = Reports()
    app.state.recorder.on_stored = app.state.reports.stored
    app.state.hub = DeviceHub(zenoh) if zenoh is not None and settings.zenoh_enabled else None
    if app.state.hub is not None:
        app.state.recorder.tap = app.state.hub.tap  # the recorder's feed is the device's one subscription
        app.state.hub.on_device(app.state.recorder.attach)
        app.state.hub.on_present(app.state.recorder.reconcile_soon)  # runs whose job no gateway runs any more
        app.state.hub.add_listener(app.state.live.publish)
    app.state.teach = TeachServer(device_state=teach_router.device_pose_reader(app.state.hub))
    install_handlers(app)
    app.add_middleware(Admission, limit=admission_limit(db.connections, ESTOP.count + STOPS.count))
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)  # before routing and authentication
    app.add_middleware(ServerTiming)  # outermost: the admission door's wait is the app's time too
    for module in (auth, preferences, patients, routines, devices, runs, capture):
        app.include_router(module.router)
    app.include_router(live_router)
    app.include_router(teach_router.router)
    # The therapist console: one page, static/index.html with its bundle (static/console/, built by
    # `make console` from webapp/console/) inlined, so that the public surface stays this one page.
    # It holds no data: everything it shows comes from the API behind the login.
    console = _ConsolePage(resources.files("rehap_webapp") / "static")

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    @on_worker_thread
    def home() -> HTMLResponse:
        page = console.html()
        if page is None:
            return HTMLResponse(NOT_BUILT, status_code=503)
        return HTMLResponse(page, headers={"Cache-Control": "no-cache"})

    return app


class _ConsolePage:
    """index.html with the bundle's CSS and JS inlined; rebuilt when the bundle changes."""

    def __init__(self, static: Any) -> None:
        self.index = static / "index.html"
        self.js, self.css = static / "console" / "console.js", static / "console" / "console.css"
        self.key: tuple[float, float] | None = None
        self.page: str | None = None

    def html(self) -> str | None:
        try:
            key = (os.stat(str(self.js)).st_mtime, os.stat(str(self.css)).st_mtime)
        except OSError:
            return None
        if key != self.key:
            js = self.js.read_text("utf-8").replace("</script", "<\\/script")
            css = self.css.read_text("utf-8").replace("</style", "<\\/style")
            page = self.index.read_text("utf-8")
            self.page = page.replace("<!-- console.css -->", f"<style>{css}</style>").replace(
                "<!-- console.js -->", f'<script type="module">{js}</script>')
            self.key = key
        return self.page
