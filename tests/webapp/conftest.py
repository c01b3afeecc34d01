"""Fixtures for the webapp tests.

- ``web``: the app in-process (FastAPI TestClient over https://testserver, so
  the Secure cookie travels), without Zenoh, on a fresh SQLite database, with
  one user per role and helpers to sign in as each.
- ``stack``: the real ``rehap-sim`` and the real ``rehap gateway`` in their own
  processes, on free 127.0.0.1 ports (one per test module).
- ``live_web``: ``web`` connected to that gateway through Zenoh.

The simulator is found as tests/gateway/conftest.py finds it; tests that need
it are skipped, saying so, when none is built.
"""

from __future__ import annotations

import contextlib
import os
import warnings

# starlette's TestClient still works with httpx (pinned); its nudge towards httpx2 is not our concern
warnings.filterwarnings("ignore", message="Using `httpx` with `starlette.testclient`")
warnings.filterwarnings("ignore", message="The opentelemetry._logs module is deprecated")
import socket
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Iterator

import anyio
import pytest
from fastapi.testclient import TestClient

from rehap_gateway.api.zenoh_config import ZenohSettings
from rehap_webapp.app import create_app
from rehap_webapp.auth import create_user
from rehap_webapp.settings import WebSettings
from support.processes import stop_process

ROOT = Path(__file__).resolve().parents[2]
PASSWORDS = {"admin": "admin-password-1", "therapist": "therapist-password-1", "observer": "observer-password-1"}
PATIENT = {"name": "Ana Example", "identifier": "MRN-0001", "height_m": 1.70, "weight_kg": 70.0, "side": "left",
           "notes": "post-op knee",
           "limits": {"femur": {"min_deg": 0.0, "max_deg": 60.0, "max_speed_deg_s": 10.0},
                      "tibia": {"min_deg": 0.0, "max_deg": 90.0, "max_speed_deg_s": 10.0}}}
SHORT_ROUTINE = "; small slow moves the simulated plant follows with the paper controller\nt1a1b1\nd1\nt1a0.5b0.5\nd0.5\n"


def find_sim() -> str | None:
    if os.environ.get("REHAP_SIM"):
        return os.environ["REHAP_SIM"]
    for candidate in (ROOT / "build/device/rehap-sim", Path("/tmp/build-gw/rehap-sim"), Path("/tmp/build-sim/rehap-sim")):
        if candidate.is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    return None


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def wait_for(predicate, timeout_s: float, interval_s: float = 0.05) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(interval_s)
    return bool(predicate())


class Web:
    """The in-process app with a user per role."""

    def __init__(self, app: Any) -> None:
        self.app = app
        self.anon = TestClient(app, base_url="https://testserver")
        self.anon.__enter__()
        self._clients: dict[str, TestClient] = {}
        self.csrf: dict[str, str] = {}
        with app.state.db.sessions() as session:
            for role, password in PASSWORDS.items():
                create_user(session, role, role, password)
            session.commit()

    def client(self, role: str) -> TestClient:
        """A TestClient signed in (session cookie) as the user ``role``, CSRF header set."""
        if role not in self._clients:
            client = TestClient(self.app, base_url="https://testserver")
            reply = client.post("/api/auth/login", json={"username": role, "password": PASSWORDS[role]})
            assert reply.status_code == 200, reply.text
            self.csrf[role] = reply.json()["csrf_token"]
            client.headers["X-CSRF-Token"] = self.csrf[role]
            self._clients[role] = client
        return self._clients[role]

    def token(self, role: str, name: str | None = None) -> str:
        reply = self.client("admin").post("/api/auth/tokens", json={"name": name or f"sys-{role}", "role": role})
        assert reply.status_code == 201, reply.text
        return reply.json()["token"]

    @contextlib.contextmanager
    def shared_pool_taken(self) -> Iterator[None]:
        """Every thread of AnyIO's shared worker pool taken (what a sync endpoint runs on) while inside."""
        portal = self.anon.portal
        limiter = portal.call(anyio.to_thread.current_default_thread_limiter)
        borrowers = [object() for _ in range(int(limiter.total_tokens))]
        for borrower in borrowers:
            portal.call(limiter.acquire_on_behalf_of_nowait, borrower)
        try:
            yield
        finally:
            for borrower in borrowers:
                portal.call(limiter.release_on_behalf_of, borrower)

    def close(self) -> None:
        for client in self._clients.values():
            client.close()
        self.anon.__exit__(None, None, None)


def make_web(tmp_path: Path, zenoh: ZenohSettings | None = None, **settings: Any) -> Web:
    config = WebSettings(data_dir=tmp_path, **settings)
    return Web(create_app(config, zenoh))


@pytest.fixture(autouse=True)
def cheap_argon2(monkeypatch) -> None:
    """argon2id with small costs: the tests sign in often; production keeps argon2-cffi's defaults."""
    from argon2 import PasswordHasher

    import rehap_webapp.auth as auth

    monkeypatch.setattr(auth, "_hasher", PasswordHasher(time_cost=1, memory_cost=1024, parallelism=1))


@pytest.fixture
def web(tmp_path) -> Iterator[Web]:
    w = make_web(tmp_path / "web", zenoh=None)
    yield w
    w.close()


@pytest.fixture
def therapist(web) -> TestClient:
    return web.client("therapist")


@pytest.fixture
def patient_id(therapist) -> int:
    reply = therapist.post("/api/patients", json=PATIENT)
    assert reply.status_code == 201, reply.text
    return reply.json()["id"]


@pytest.fixture
def routine_id(therapist) -> int:
    reply = therapist.post("/api/routines", json={"name": "short", "text": SHORT_ROUTINE})
    assert reply.status_code == 201, reply.text
    return reply.json()["id"]


class Stack:
    """rehap-sim + rehap gateway, each in its own process, on loopback."""

    def __init__(self, workdir: Path, device_id: str = "sim-web") -> None:
        self.device_id = device_id
        self.workdir = workdir
        self.sim_port, self.zenoh_port = free_port(), free_port()
        self.endpoint = f"tcp/127.0.0.1:{self.zenoh_port}"
        self.gateway_db = workdir / "gateway.sqlite3"
        self.procs: list[subprocess.Popen] = []

    def start(self) -> "Stack":
        sim = find_sim()
        self.procs.append(subprocess.Popen([sim, "--tcp", f"127.0.0.1:{self.sim_port}"], stdout=subprocess.DEVNULL,
                                           stderr=open(self.workdir / "sim.log", "wb")))
        time.sleep(0.3)
        self.procs.append(subprocess.Popen(
            [sys.executable, "-m", "rehap_gateway.cli", "gateway", "--serial", f"socket://127.0.0.1:{self.sim_port}",
             "--device-id", self.device_id, "--listen", self.endpoint, "--db", str(self.gateway_db)],
            stdout=subprocess.DEVNULL, stderr=open(self.workdir / "gateway.log", "wb")))
        return self

    def zenoh(self) -> ZenohSettings:
        return ZenohSettings.for_client([self.endpoint])

    def stop(self) -> None:
        for proc in reversed(self.procs):
            stop_process(proc)


@pytest.fixture(scope="module")
def stack(tmp_path_factory) -> Iterator[Stack]:
    if find_sim() is None:
        pytest.skip("rehap-sim is not built (make device, or set REHAP_SIM): the webapp's device tests need it")
    s = Stack(tmp_path_factory.mktemp("stack")).start()
    yield s
    s.stop()


def device_ready(client: TestClient, device_id: str) -> bool:
    reply = client.get(f"/api/devices/{device_id}")
    return reply.status_code == 200 and reply.json()["present"] and reply.json()["state"] in ("idle", "locked")


@pytest.fixture
def live_web(tmp_path, stack) -> Iterator[Web]:
    w = make_web(tmp_path / "web", zenoh=stack.zenoh())
    assert wait_for(lambda: device_ready(w.client("observer"), stack.device_id), 20), "the device never showed up idle"
    yield w
    w.close()

