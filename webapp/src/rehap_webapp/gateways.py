"""The webapp's one Zenoh session: which devices are present, each one's
latest state and job, commands to them, and the feed the recorder and the
live push read.

The session is a Zenoh client of the gateway's router (``ZenohSettings``
from the same flags as every other command: scouting off, loopback by
default). It is opened in a thread that keeps trying, so the webapp can
start before the gateway. Presence comes from the gateways' liveliness
tokens (``rehap/*/alive``). Zenoh's callbacks only queue work; a worker
thread makes each device's client. The device's records come from the
recorder's ``follow()`` subscription, the only one per device: it hands each
live record to :meth:`DeviceHub.tap` on Zenoh's thread, which keeps the
latest state and job (parsed into the gateway's models only when an API
answer reads them) and passes the record to the listeners (the live push).
"""

from __future__ import annotations

import logging
import queue
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable

from rehap_gateway.api.client import GatewayClient, Subscription, open_session, watch_presence
from rehap_gateway.api.models import TERMINAL_JOB_STATES, Command, CommandReply, JobProgress, State
from rehap_gateway.api.zenoh_config import ZenohSettings

from .records import GatewayRecord

__all__ = ["DeviceHub", "DeviceView"]

log = logging.getLogger(__name__)


@dataclass
class DeviceView:
    device_id: str
    present: bool = False
    state_record: GatewayRecord | None = None  # the latest of each, as it came
    job_record: GatewayRecord | None = None
    last_seen_s: float | None = None

    @property
    def state(self) -> State | None:
        return _model(self.state_record)

    @property
    def job(self) -> JobProgress | None:
        return _model(self.job_record)


def _model(record: GatewayRecord | None) -> Any:
    if record is None:
        return None
    try:
        return record.model()
    except ValueError as error:  # it had the fields the webapp stores, not all the model's
        log.warning("the latest %s of %s does not validate: %s", record.topic, record.device_id, error)
        return None


Listener = Callable[[str, Any], None]  # (device_id, record or {"presence": bool})


class DeviceHub:
    def __init__(self, zenoh: ZenohSettings | None) -> None:
        self.zenoh = zenoh
        self.session: Any = None
        self._views: dict[str, DeviceView] = {}
        self._clients: dict[str, GatewayClient] = {}
        self._lock = threading.Lock()
        self._listeners: list[Listener] = []
        self._on_device: list[Callable[[GatewayClient], None]] = []
        self._on_present: list[Callable[[GatewayClient], None]] = []
        self._work: queue.Queue[tuple[str, bool] | None] = queue.Queue()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._presence: Subscription | None = None

    # ------------------------------------------------------------------ wiring

    def add_listener(self, listener: Listener) -> None:
        self._listeners.append(listener)

    def on_device(self, callback: Callable[[GatewayClient], None]) -> None:
        """``callback(client)`` once per device, the first time it is present (worker thread)."""
        self._on_device.append(callback)

    def on_present(self, callback: Callable[[GatewayClient], None]) -> None:
        """``callback(client)`` each time a device becomes present: the first time, and again after
        its gateway went away and came back (worker thread; keep it short)."""
        self._on_present.append(callback)

    def start(self) -> None:
        if self.zenoh is None or self._thread is not None:
            return
        self._thread = threading.Thread(target=self._run, name="rehap-web-zenoh", daemon=True)
        self._thread.start()

    @property
    def connected(self) -> bool:
        return self.session is not None

    def wait_connected(self, timeout_s: float) -> bool:
        deadline = time.monotonic() + timeout_s
        while not self.connected and time.monotonic() < deadline:
            time.sleep(0.02)
        return self.connected

    def close(self) -> None:
        self._stop.set()
        self._work.put(None)
        if self._thread is not None:
            self._thread.join(timeout=10)
        with self._lock:
            clients = list(self._clients.values())
            self._clients.clear()
        for client in clients:
            client.close()
        if self._presence is not None:
            self._presence.close()
        if self.session is not None:
            self.session.close()
            self.session = None

    # ------------------------------------------------------------------ worker

    def _run(self) -> None:
        while not self._stop.is_set():
            try:
                session = open_session(self.zenoh, connect_timeout_s=2.0)  # type: ignore[arg-type]
                break
            except ConnectionError as error:
                log.info("waiting for the Zenoh router: %s", error)
                self._stop.wait(0.5)
        else:
            return
        if self._stop.is_set():
            session.close()
            return
        self.session = session
        self._presence = watch_presence(session, lambda device_id, alive: self._work.put((device_id, alive)))
        while not self._stop.is_set():
            item = self._work.get()
            if item is None:
                break
            self._presence_changed(*item)

    def _presence_changed(self, device_id: str, alive: bool) -> None:
        with self._lock:
            view = self._views.setdefault(device_id, DeviceView(device_id))
            appeared = alive and not view.present
            view.present = alive
            if appeared and view.job_record is not None and view.job_record.state not in TERMINAL_JOB_STATES:
                # a gateway back from a restart runs no job; one back from a router restart still
                # runs it and says so within 100 ms: never show a job "running" that nothing runs
                view.job_record = None
            new = alive and device_id not in self._clients
            if new:
                client = GatewayClient(self.session, device_id)
                self._clients[device_id] = client
            present_client = self._clients.get(device_id)
        if appeared and present_client is not None:
            for callback in self._on_present:
                try:
                    callback(present_client)
                except Exception:
                    log.exception("presence callback failed for %s", device_id)
        if new:
            for callback in self._on_device:
                try:
                    callback(client)
                except Exception:
                    log.exception("device callback failed for %s", device_id)
        self._notify(device_id, {"presence": alive})

    def tap(self, device_id: str) -> Callable[[GatewayRecord], None]:
        """Where the device's live records go (the recorder's feed calls it on Zenoh's thread)."""
        return lambda record: self._record(device_id, record)

    def _record(self, device_id: str, record: GatewayRecord) -> None:
        view = self._views.get(device_id)
        if view is not None:
            view.last_seen_s = time.time()
            topic = record.topic
            if topic == "state":
                view.state_record = record
            elif topic == "job":
                view.job_record = record
        self._notify(device_id, record)

    def _notify(self, device_id: str, item: Any) -> None:
        for listener in self._listeners:
            try:
                listener(device_id, item)
            except Exception:
                log.exception("listener failed")

    # ------------------------------------------------------------------ reads and commands

    def views(self) -> list[DeviceView]:
        with self._lock:
            return sorted(self._views.values(), key=lambda v: v.device_id)

    def view(self, device_id: str) -> DeviceView | None:
        with self._lock:
            return self._views.get(device_id)

    def client(self, device_id: str) -> GatewayClient | None:
        if self.session is None:
            return None
        with self._lock:
            return self._clients.get(device_id) or GatewayClient(self.session, device_id)

    def command(self, device_id: str, request: Command, timeout_s: float) -> CommandReply:
        client = self.client(device_id)
        if client is None:
            return CommandReply.refuse(request, "not_connected", "the webapp is not connected to Zenoh (no gateway router reachable)",
                                       device_id=device_id)
        return client.command(request, timeout_s=timeout_s)
