"""The FastAPI application: ``create_app(settings, zenoh)``.

The database is migrated when the app is made; the Zenoh side (device hub,
recorder, live push) starts with the app's lifespan and stops with it.
``zenoh=None`` makes an app without devices (their routes answer 503).
"""

from __future__ import annotations

import asyncio
from contextlib import asynccontextmanager
from importlib import resources
from typing import AsyncIterator

from fastapi import FastAPI
from fastapi.responses import HTMLResponse

from rehap_gateway.api.zenoh_config import ZenohSettings

from .auth import Throttle
from .db.engine import Database
from .errors import install_handlers
from .gateways import DeviceHub
from .live import LiveHub
from .live import router as live_router
from .recorder import RunRecorder
from .routers import auth, devices, patients, routines, runs
from .settings import WebSettings

__all__ = ["create_app"]


def create_app(settings: WebSettings, zenoh: ZenohSettings | None = None) -> FastAPI:
    db = Database(settings.database_url)
    db.migrate()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        app.state.live.attach(asyncio.get_running_loop())
        app.state.recorder.start()
        if app.state.hub is not None:
            app.state.hub.start()
        try:
            yield
        finally:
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
    app.state.live = LiveHub()
    app.state.recorder = RunRecorder(db)
    app.state.hub = DeviceHub(zenoh) if zenoh is not None and settings.zenoh_enabled else None
    if app.state.hub is not None:
        app.state.hub.on_device(app.state.recorder.attach)
        app.state.hub.add_listener(app.state.live.publish)
    install_handlers(app)
    for module in (auth, patients, routines, devices, runs):
        app.include_router(module.router)
    app.include_router(live_router)
    index = (resources.files("rehap_webapp") / "static" / "index.html").read_text("utf-8")

    @app.get("/", response_class=HTMLResponse, include_in_schema=False)
    def home() -> str:
        return index

    return app
