"""Shared fixtures for the Zenoh API tests: a loopback router, an asyncio
loop in a thread for the server, and a fake device service.

Only 127.0.0.1 and free ports; every session is closed at teardown (an open
session with a callback subscriber would hang interpreter exit).
"""

from __future__ import annotations

import asyncio
import socket
import threading
from typing import Any, Callable, Iterator

import pytest
import zenoh

from rehap_gateway.api.models import CommandReply, JobProgress, LinkState, State
from rehap_gateway.api.server import GatewayServer
from rehap_gateway.api.zenoh_config import ZenohSettings, build_config
from rehap_gateway.recording import Recorder

DEVICE = "rig-test"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def endpoint(port: int) -> str:
    return f"tcp/127.0.0.1:{port}"


class LoopThread:
    """An asyncio loop running in its own thread (the gateway's loop)."""

    def __init__(self) -> None:
        self.loop = asyncio.new_event_loop()
        self.thread = threading.Thread(target=self.loop.run_forever, daemon=True)
        self.thread.start()

    def run(self, coro: Any, timeout: float = 10.0) -> Any:
        return asyncio.run_coroutine_threadsafe(coro, self.loop).result(timeout)

    def call(self, fn: Callable[..., Any], *args: Any) -> Any:
        async def go() -> Any:
            return fn(*args)

        return self.run(go())

    def close(self) -> None:
        self.loop.call_soon_threadsafe(self.loop.stop)
        self.thread.join(5)
        self.loop.close()


class FakeService:
    """A GatewayService stand-in: a tiny job state machine and an emit()."""

    def __init__(self) -> None:
        self.listeners: list[Callable[[Any], None]] = []
        self.job_state: str | None = None
        self.job_id: str | None = None
        self.received: list[Any] = []
        self.delay_s = 0.0
        self.fail = False

    def subscribe(self, listener: Callable[[Any], None]) -> Callable[[], None]:
        self.listeners.append(listener)
        return lambda: self.listeners.remove(listener)

    def emit(self, message: Any) -> None:
        for listener in list(self.listeners):
            listener(message)

    def snapshot(self) -> dict[str, Any]:
        return {"job_state": self.job_state}

    async def command(self, request: Any) -> CommandReply:
        self.received.append(request)
        if self.delay_s:
            await asyncio.sleep(self.delay_s)
        if self.fail:
            raise RuntimeError("boom")
        name = request.command
        if name == "start_job":
            if self.job_state in ("running", "held"):
                return CommandReply.refuse(request, "job_active", f"job {self.job_id} is {self.job_state}")
            self.job_id, self.job_state = request.job_id or "job-1", "running"
            return CommandReply.accept(request, job_id=self.job_id)
        if name == "hold":
            if self.job_state != "running":
                return CommandReply.refuse(request, "wrong_state", f"no running job to hold ({self.job_state})")
            self.job_state = "held"
            return CommandReply.accept(request, job_id=self.job_id)
        if name == "resume":
            if self.job_state != "held":
                return CommandReply.refuse(request, "wrong_state", "nothing is held")
            self.job_state = "running"
            return CommandReply.accept(request, job_id=self.job_id)
        return CommandReply.accept(request)


def make_state(i: int = 0, job_id: str | None = None, state: str = "running") -> State:
    link = LinkState(reference_deg=float(i), position_deg=float(i) - 0.1, velocity_deg_s=1.0, output_duty=0.2)
    return State(device_time_us=i * 10_000, state=state, queue_credits=8, femur=link, tibia=link, job_id=job_id)


def make_progress(i: int, total: int, job_id: str = "job-1", state: str = "running") -> JobProgress:
    return JobProgress(job_id=job_id, state=state, progress=i / total, elapsed_s=i * 0.01,
                       remaining_s=(total - i) * 0.01, total_s=total * 0.01)


class Rig:
    """A router session serving a FakeService, plus helpers to open clients."""

    def __init__(self, tmp_path: Any, recorder: bool = True, command_timeout_s: float = 2.0) -> None:
        self.port = free_port()
        self.loop = LoopThread()
        self.service = FakeService()
        self.recorder = Recorder(tmp_path / "rec.db", device_id=DEVICE) if recorder else None
        self.session = zenoh.open(build_config(ZenohSettings.for_gateway(listen=[endpoint(self.port)])))
        self.server = GatewayServer(self.service, self.session, DEVICE, recorder=self.recorder,
                                    command_timeout_s=command_timeout_s)
        self.loop.run(self.server.start())
        self._clients: list[Any] = []

    def client_settings(self) -> ZenohSettings:
        return ZenohSettings.for_client([endpoint(self.port)])

    def client_session(self) -> zenoh.Session:
        session = zenoh.open(build_config(self.client_settings()))
        self._clients.append(session)
        return session

    def emit(self, message: Any) -> None:
        self.loop.call(self.service.emit, message)

    def close(self) -> None:
        for session in self._clients:
            session.close()
        try:
            self.loop.run(self.server.close())
        finally:
            self.session.close()
            if self.recorder is not None:
                self.recorder.close()
            self.loop.close()


@pytest.fixture
def rig(tmp_path: Any) -> Iterator[Rig]:
    rig = Rig(tmp_path)
    try:
        yield rig
    finally:
        rig.close()


def wait_for(predicate: Callable[[], bool], timeout_s: float = 5.0, step_s: float = 0.01) -> bool:
    import time

    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if predicate():
            return True
        time.sleep(step_s)
    return predicate()


def wait_subscribed(rig: "Rig", *topics: str, timeout_s: float = 10.0) -> None:
    """Until the gateway's publishers see a matching subscriber (instead of
    guessing a sleep); by default those of a follower (`states`, `event`, `job`)."""
    for topic in topics or ("states", "event", "job"):
        publisher = rig.server._states if topic == "states" else rig.server._publishers[topic]
        assert wait_for(lambda: publisher.matching_status.matching, timeout_s), f"no subscriber on {topic}"
        if topic == "states":  # and the server has heard so (its matching listener, then its loop)
            assert wait_for(lambda: rig.server._states_wanted, timeout_s), "the server does not batch states"
        if topic == "state":  # likewise (its matching listener)
            assert wait_for(lambda: rig.server._state_heard, timeout_s), "the server does not put states"
