"""The shipped router config (deploy/zenoh/router.json5), for real: its
user/password authentication and access-control rules on a live router.

The router is a Python zenoh 1.10.2 session opened from the shipped file
(the same library as the eclipse/zenoh image's zenohd of that version),
with only its listen endpoint (127.0.0.1, a free port) and its credentials
file (made here, in a tmp dir, with random passwords) replaced. A real
``rehap gateway`` serves rehap-sim through it as ``gateway-sim1`` with the
compose client config (deploy/zenoh/client.json5, its endpoint overridden by
``--connect``); the webapp's and a monitor's identities then connect as
clients. Every process is started before this process opens a session (no
fork after zenoh.open), and every session is closed.
"""

from __future__ import annotations

import json
import os
import pathlib
import secrets
import select
import socket
import subprocess
import sys
import time
from typing import Iterator

import pytest
import zenoh

from rehap_gateway.api.client import GatewayClient, list_devices
from rehap_gateway.api.models import Cancel, Estop, Hold, Jog, Resume
from rehap_gateway.api.zenoh_config import PASSWORD_ENV, ZenohSettings, load_config_file
from support.processes import stop_processes

REPO = pathlib.Path(__file__).resolve().parents[2]
ROUTER_CONFIG = REPO / "deploy/zenoh/router.json5"
CLIENT_CONFIG = REPO / "deploy/zenoh/client.json5"
DEVICE = "sim1"
SCOUTING_OFF = {"multicast": {"enabled": False}, "gossip": {"enabled": False}}

# The router in its own process: the shipped file, two values replaced.
ROUTER = """
import json, sys, zenoh
from rehap_gateway.api.zenoh_config import load_config_file
config = load_config_file(sys.argv[1])
config.insert_json5("listen/endpoints", json.dumps([sys.argv[2]]))
config.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(sys.argv[3]))
with zenoh.open(config):
    print("ready", flush=True)
    sys.stdin.read()
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def find_sim() -> pathlib.Path | None:
    for candidate in (os.environ.get("REHAP_SIM"), REPO / "build/device/rehap-sim", REPO / ".venv/bin/rehap-sim"):
        if candidate and pathlib.Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return pathlib.Path(candidate)
    return None


def first_line(proc: subprocess.Popen, timeout_s: float, what: str) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline().decode().strip() if ready else ""
    if not line:
        raise RuntimeError(f"{what} said nothing within {timeout_s} s (exit {proc.poll()})")
    return line


class Stack:
    def __init__(self, tmp: pathlib.Path) -> None:
        self.tmp = tmp
        self.endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.passwords = {user: secrets.token_hex(16) for user in ("webapp", "gateway-sim1", "monitor")}
        users = tmp / "zenoh-users.txt"
        users.write_text("".join(f"{u}:{p}\n" for u, p in self.passwords.items()))
        users.chmod(0o600)
        self.users_file = users
        self.procs: list[subprocess.Popen] = []
        self.sessions: list[object] = []

    def start(self, sim_binary: pathlib.Path) -> None:
        sim = self._spawn([str(sim_binary), "--tcp", "127.0.0.1:0"], "sim")
        said = first_line(sim, 10, "rehap-sim").split()
        assert said[0] == "tcp", said
        router = self._spawn([sys.executable, "-c", ROUTER, str(ROUTER_CONFIG), self.endpoint, str(self.users_file)],
                             "router", stdin=subprocess.PIPE)
        assert first_line(router, 15, "the router") == "ready"
        env = {**os.environ, PASSWORD_ENV: self.passwords["gateway-sim1"]}
        # the compose service's command line, the endpoint overridden
        self._spawn([sys.executable, "-m", "rehap_gateway.cli", "gateway", "--serial", f"socket://{said[1]}",
                     "--device-id", DEVICE, "--db", str(self.tmp / "gateway.sqlite3"),
                     "--zenoh-config", str(CLIENT_CONFIG), "--connect", self.endpoint,
                     "--zenoh-user", "gateway-sim1"], "gateway", env=env)

    def _spawn(self, argv: list[str], name: str, **kw) -> subprocess.Popen:
        kw.setdefault("stdin", subprocess.DEVNULL)
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=open(self.tmp / f"{name}.log", "wb"), **kw)
        self.procs.append(proc)
        return proc

    def client_config(self, user: str | None, password: str | None = None) -> zenoh.Config:
        config: dict = {"mode": "client", "connect": {"endpoints": [self.endpoint]}, "scouting": SCOUTING_OFF}
        if user is not None:
            config["transport"] = {"auth": {"usrpwd": {"user": user, "password": password}}}
        return zenoh.Config.from_json5(json.dumps(config))

    def raw(self, user: str) -> zenoh.Session:
        session = zenoh.open(self.client_config(user, self.passwords[user]))
        self.sessions.append(session)
        return session

    def gateway_client(self, user: str) -> GatewayClient:
        settings = ZenohSettings(mode="client", connect=[self.endpoint], user=user, password=self.passwords[user])
        client = GatewayClient.open(DEVICE, settings, connect_timeout_s=10)
        self.sessions.append(client)
        return client

    def stop(self) -> None:
        for session in reversed(self.sessions):
            session.close()
        stop_processes(reversed(self.procs))


def wait_for(condition, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


@pytest.fixture(scope="module")
def stack(tmp_path_factory) -> Iterator[Stack]:
    sim_binary = find_sim()
    if sim_binary is None:
        pytest.skip("rehap-sim is not built (make device, or set REHAP_SIM)")
    stack = Stack(tmp_path_factory.mktemp("acl"))
    try:
        stack.start(sim_binary)
        stack.webapp = stack.gateway_client("webapp")
        stack.monitor = stack.gateway_client("monitor")
        present = wait_for(lambda: stack.webapp.present(timeout_s=0.5), 15)
        assert present, "the gateway never became present: " + (stack.tmp / "gateway.log").read_text()[-2000:]
        yield stack
    finally:
        stack.stop()


def test_the_shipped_router_config_passes_the_projects_own_check() -> None:
    config = load_config_file(ROUTER_CONFIG)  # refuses scouting, unnamed endpoints
    acl = json.loads(config.get_json("access_control"))
    assert acl["enabled"] is True and acl["default_permission"] == "deny"
    assert json.loads(config.get_json("transport/auth/usrpwd/dictionary_file")) == "/run/secrets/zenoh_users"


def test_the_webapp_identity_sends_commands_and_the_gateway_answers(stack) -> None:
    reply = stack.webapp.command(Resume(issued_by="acl-test-webapp"), timeout_s=5)
    assert reply.status == "refused" and reply.refusal not in ("timeout", "internal_error"), reply  # the gateway's answer
    raw = stack.raw("webapp")
    answers = list(raw.get(f"rehap/{DEVICE}/cmd", payload=b'{"command": "hold"}', timeout=5))
    assert len(answers) == 1 and answers[0].ok is not None
    assert json.loads(answers[0].ok.payload.to_bytes())["command"] == "hold"


def test_a_monitor_may_not_send_commands_nor_jog(stack) -> None:
    for command in (Hold(issued_by="acl-test-monitor"), Estop(issued_by="acl-test-monitor"),
                    Cancel(issued_by="acl-test-monitor"), Jog(femur_deg=10.0, issued_by="acl-test-monitor")):
        started = time.monotonic()
        reply = stack.monitor.command(command, timeout_s=3)
        assert reply.refusal == "timeout", reply  # no gateway answered: the router dropped the query
        assert time.monotonic() - started < 3.5
    raw = stack.raw("monitor")
    assert list(raw.get(f"rehap/{DEVICE}/cmd", payload=b'{"command": "estop"}', timeout=2)) == []
    raw.put(f"rehap/{DEVICE}/cmd", b'{"command": "estop"}')
    # the gateway records every command it receives: none of the monitor's arrived
    time.sleep(0.3)
    commands = [r for r in stack.webapp.history(after_seq=0, limit=10_000, topics=["event"]).records
                if getattr(r, "kind", None) == "command"]
    issuers = {c.issued_by for c in commands}
    assert "acl-test-monitor" not in issuers and len(commands) >= 1


def test_a_monitor_reads_state_history_and_presence(stack) -> None:
    assert DEVICE in list_devices(stack.monitor.session, timeout_s=2)
    states = []
    subscription = stack.monitor.on_state(states.append)
    try:
        assert wait_for(lambda: len(states) >= 5, 5), "a monitor got no state"
    finally:
        subscription.close()
    page = stack.monitor.history(after_seq=0, limit=50)
    assert page.error is None and len(page.records) > 0


def test_a_monitor_follows_the_device_through_the_router_batched_states_included(stack) -> None:
    """follow() (the webapp's recorder, rehap monitor) takes state records
    from rehap/*/states: the router's rules must let them through."""
    got, live_states = [], []

    def on_record(record, live: bool) -> None:
        got.append(record)
        if live and record.topic == "state":
            live_states.append(record)

    follower = stack.monitor.follow(on_record)
    try:
        assert wait_for(lambda: len(live_states) >= 20, 10), "no state records came live"
    finally:
        follower.close()
    assert follower.silences == 0  # live, not caught up from history in a silence
    seqs = [r.seq for r in got]
    assert seqs == list(range(seqs[0], seqs[0] + len(seqs)))  # gap-free, in order


def test_a_monitor_may_not_publish_or_serve_as_a_device(stack) -> None:
    monitor, webapp = stack.raw("monitor"), stack.raw("webapp")
    seen: list[bytes] = []
    subscriber = webapp.declare_subscriber(f"rehap/{DEVICE}/event", lambda s: seen.append(s.payload.to_bytes()))
    fake = monitor.declare_queryable("rehap/fake/cmd", lambda q: q.reply(q.key_expr, b'{"status": "accepted"}'))
    token = monitor.liveliness().declare_token("rehap/fake/alive")
    try:
        time.sleep(0.3)
        monitor.put(f"rehap/{DEVICE}/event", b'{"spoofed": true}')
        time.sleep(0.5)
        assert b'{"spoofed": true}' not in seen
        assert list(webapp.get("rehap/fake/cmd", payload=b'{"command": "hold"}', timeout=1)) == []
        assert "fake" not in list_devices(webapp, timeout_s=1)
    finally:
        token.undeclare()
        fake.undeclare()
        subscriber.undeclare()


@pytest.mark.parametrize("user, password", [("monitor", "wrong"), ("nobody", "x"), (None, None)],
                         ids=["wrong-password", "unknown-user", "no-credentials"])
def test_a_session_without_valid_credentials_is_refused(stack, user, password) -> None:
    with pytest.raises(zenoh.ZError):
        session = zenoh.open(stack.client_config(user, password))
        session.close()  # not reached when refused
