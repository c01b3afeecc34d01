"""The processes a webapp benchmark runs, on loopback: rehap-sim, rehap gateway, a Zenoh router, rehap web.

Shared by bench/webapp/bench_api.py and bench/scale/run.py. Every child
runs in its own session (a terminal's Ctrl-C reaches only the benchmark,
which then stops them in order) and is SIGKILLed by the kernel if the
benchmark dies however it dies (PR_SET_PDEATHSIG), so nothing is left
running. Children are spawned before the benchmark starts any thread or
event loop (``preexec_fn`` is only safe then) and write their output to
log files, which is also where their first line (a port, a URL) is read.

The benchmark process itself never opens a Zenoh session: the router is a
child too (zenoh-python in router mode, the library of the eclipse/zenoh
image's zenohd at the pinned version).
"""

from __future__ import annotations

import ctypes
import json
import os
import signal
import socket
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
REHAP = [sys.executable, "-m", "rehap_routines.command_line"]
SHIPPED_ROUTER = ROOT / "deploy/zenoh/router.json5"

# The router child. Plain: a loopback router with scouting off. Shipped: deploy/zenoh/router.json5
# (user/password, access control) with its listen endpoint, credentials file and gateway user names
# replaced. It says "ready" once it listens and runs until its stdin closes or it is signalled.
ROUTER_SCRIPT = """
import json, sys, zenoh
from rehap_gateway.api.zenoh_config import ZenohSettings, build_config, load_config_file
endpoint, shipped = sys.argv[1], sys.argv[2]
if shipped == "-":
    config = build_config(ZenohSettings(mode="router", listen=[endpoint]))
else:
    config = load_config_file(shipped)
    config.insert_json5("listen/endpoints", json.dumps([endpoint]))
    config.insert_json5("transport/auth/usrpwd/dictionary_file", json.dumps(sys.argv[3]))
    acl = json.loads(config.get_json("access_control"))
    for subject in acl["subjects"]:
        if subject["id"] == "gateways":
            subject["usernames"] = json.loads(sys.argv[4])
    config.insert_json5("access_control", json.dumps(acl))
with zenoh.open(config):
    print("ready", flush=True)
    sys.stdin.read()
"""


def find_sim() -> str:
    for candidate in (os.environ.get("REHAP_SIM"), ROOT / "build/device/rehap-sim", ROOT / ".venv/bin/rehap-sim"):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    raise SystemExit("no rehap-sim: build it (make sim) or set REHAP_SIM")


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _die_with_parent() -> None:
    """In the child before exec: its own session, and SIGKILL when the benchmark dies."""
    libc = ctypes.CDLL(None, use_errno=True)
    libc.prctl(1, signal.SIGKILL)  # PR_SET_PDEATHSIG
    if os.getppid() == 1:  # the parent died before prctl took effect
        os._exit(1)


@dataclass
class Child:
    kind: str  # what the figures are grouped by: sim, gateway, router, webapp
    name: str
    proc: subprocess.Popen
    log: Path

    def first_line(self, timeout_s: float) -> str:
        """The first line the child wrote to its log (its stdout), or an error naming the log."""
        return self.first_lines(1, timeout_s)[0]

    def first_lines(self, count: int, timeout_s: float) -> list[str]:
        """The first ``count`` lines the child wrote to its log, or an error naming the log."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            lines = self.log.read_text(errors="replace").split("\n")
            if len(lines) > count:
                return [line.strip() for line in lines[:count]]
            if self.proc.poll() is not None:
                break
            time.sleep(0.05)
        raise RuntimeError(f"{self.name} did not say {count} line(s) within {timeout_s:g} s "
                           f"(exit {self.proc.poll()}); see {self.log}")


@dataclass
class Processes:
    """Every child started, stopped in reverse order; a context manager that stops them whatever happens."""

    workdir: Path
    children: list[Child] = field(default_factory=list)

    def spawn(self, kind: str, name: str, argv: list[str], env: dict[str, str] | None = None,
              stdin: int | None = subprocess.DEVNULL) -> Child:
        log = self.workdir / f"{name}.log"
        with open(log, "wb") as out:  # the child keeps its own descriptor
            proc = subprocess.Popen(argv, stdout=out, stderr=subprocess.STDOUT, stdin=stdin,
                                    env={**os.environ, **(env or {})}, start_new_session=True,
                                    preexec_fn=_die_with_parent)
        child = Child(kind, name, proc, log)
        self.children.append(child)
        return child

    def check_alive(self) -> None:
        for child in self.children:
            if child.proc.poll() is not None:
                raise RuntimeError(f"{child.name} stopped (exit {child.proc.returncode}); see {child.log}")

    def stop(self, kinds: tuple[str, ...] | None = None, timeout_s: float = 15.0) -> None:
        """SIGTERM (in reverse start order), then SIGKILL what is still there after ``timeout_s``."""
        chosen = [c for c in reversed(self.children) if kinds is None or c.kind in kinds]
        for child in chosen:
            if child.proc.poll() is None:
                if child.proc.stdin:
                    child.proc.stdin.close()
                child.proc.send_signal(signal.SIGTERM)
        deadline = time.monotonic() + timeout_s
        for child in chosen:
            try:
                child.proc.wait(max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                child.proc.kill()
                child.proc.wait(5)

    def __enter__(self) -> "Processes":
        return self

    def __exit__(self, *_exc: object) -> None:
        self.stop()


def start_router(procs: Processes, endpoint: str, gateway_users: dict[str, str] | None = None,
                 webapp_password: str | None = None) -> Child:
    """A Zenoh router on ``endpoint``: plain, or the shipped one when given credentials."""
    if gateway_users is None:
        args = ["-"]
    else:
        users = procs.workdir / "zenoh-users.txt"
        users.write_text("".join(f"{u}:{p}\n" for u, p in {**gateway_users, "webapp": webapp_password}.items()))
        users.chmod(0o600)
        args = [str(SHIPPED_ROUTER), str(users), json.dumps(sorted(gateway_users))]
    return procs.spawn("router", "router", [sys.executable, "-c", ROUTER_SCRIPT, endpoint, *args],
                       stdin=subprocess.PIPE)


def start_sim(procs: Processes, name: str, sim: str, extra: list[str] | None = None, devices: int = 1) -> Child:
    """rehap-sim on a free TCP port of 127.0.0.1 (it says ``tcp 127.0.0.1:PORT``: see sim_address); with
    ``devices`` > 1 one process serving that many independent devices, a free port each (sim_addresses)."""
    many = ["--devices", str(devices)] if devices > 1 else []
    return procs.spawn("sim", name, [sim, "--tcp", "127.0.0.1:0", *many, *(extra or [])])


def sim_addresses(child: Child, devices: int, timeout_s: float = 20.0) -> list[str]:
    """Each device's HOST:PORT, in order: rehap-sim prints ``tcp HOST:PORT`` per device before anything else."""
    addresses = []
    for line in child.first_lines(devices, timeout_s):
        said = line.split()
        if len(said) != 2 or said[0] != "tcp":
            raise RuntimeError(f"{child.name} said {line!r}, not 'tcp HOST:PORT'; see {child.log}")
        addresses.append(said[1])
    return addresses


def sim_address(child: Child, timeout_s: float = 20.0) -> str:
    return sim_addresses(child, 1, timeout_s)[0]


def start_gateway(procs: Processes, device_id: str, address: str, zenoh_args: list[str],
                  env: dict[str, str] | None = None) -> Child:
    return procs.spawn("gateway", f"gateway-{device_id}",
                       [*REHAP, "gateway", "--serial", f"socket://{address}", "--device-id", device_id,
                        "--db", str(procs.workdir / f"gateway-{device_id}.sqlite3"), *zenoh_args], env=env)


def start_webapp(procs: Processes, db_url: str, zenoh_args: list[str], env: dict[str, str] | None = None) -> Child:
    """``rehap web`` on a free port (plain HTTP: the session cookie is not Secure); see webapp_url."""
    return procs.spawn("webapp", "webapp", [*REHAP, "web", "--port", "0", "--db", db_url, *zenoh_args],
                       env={"REHAP_WEB_COOKIE_SECURE": "false", **(env or {})})


def webapp_url(child: Child, timeout_s: float = 90.0) -> str:
    line = child.first_line(timeout_s)
    if not line.startswith("rehap web: http://"):
        raise RuntimeError(f"the webapp said {line!r}; see {child.log}")
    return line.removeprefix("rehap web: ")


ADD_USERS_SCRIPT = """
import json, sys
from rehap_webapp.auth import create_user
from rehap_webapp.db.engine import Database
db = Database(sys.argv[1])
db.migrate()
with db.sessions() as session:
    for name, (role, password) in json.loads(sys.stdin.read()).items():
        create_user(session, name, role, password)
    session.commit()
db.close()
"""


def add_users(db_url: str, users: dict[str, tuple[str, str]]) -> None:
    """name -> (role, password): the webapp's own migration and hashing, in one child process."""
    added = subprocess.run([sys.executable, "-c", ADD_USERS_SCRIPT, db_url], input=json.dumps(users), text=True,
                           capture_output=True)
    if added.returncode != 0:
        raise RuntimeError(f"adding the users failed: {added.stderr.strip()[-2000:]}")
