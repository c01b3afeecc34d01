"""The fault suite's rig: a Zenoh router, rehap-sim, the gateway and the
webapp, each in its own process, on 127.0.0.1, and the ways to hurt them.

- the **router** is a Python zenoh session in router mode (as in
  tests/deploy/test_zenoh_acl.py), so it can be killed and restarted on its
  port while the others keep running;
- **rehap-sim** serves TCP on a fixed port, so a crashed simulator comes back
  where the gateway looks for it;
- the **gateway** and the **webapp** are Zenoh clients of the router with an
  explicit ``tcp/127.0.0.1:PORT`` endpoint (scouting off, as always);
- this process never opens a Zenoh session (it starts and kills processes,
  and nothing may fork after ``zenoh.open``): it drives the webapp over HTTP,
  reads the gateway's recording read-only, and sends an operator's command
  (``clear_fault``) from a short-lived child process, as the monitor would.

Every process is stopped by :meth:`Rig.stop` (SIGTERM, then SIGKILL).
"""

from __future__ import annotations

import json
import os
import select
import signal
import socket
import sqlite3
import subprocess
import sys
import time
from pathlib import Path
from typing import Any, Callable

import httpx

from support.processes import stop_process

ROOT = Path(__file__).resolve().parents[2]
REHAP = [sys.executable, "-m", "rehap_routines.command_line"]
DEVICE = "faults1"
THERAPIST = ("maria", "therapist-password-1")
PATIENT = {"name": "Ana Example", "identifier": "MRN-F001", "height_m": 1.70, "weight_kg": 70.0, "side": "left",
           "notes": "", "limits": {"femur": {"min_deg": 0.0, "max_deg": 60.0, "max_speed_deg_s": 10.0},
                                   "tibia": {"min_deg": 0.0, "max_deg": 90.0, "max_speed_deg_s": 10.0}}}
# 12 s of small slow moves the simulated leg follows; run with the "paper" controller, with which
# docs/FAULTS-AND-OUTCOMES.md's figures were measured ("rehap" follows it too since issue 4's tuning)
ROUTINE = "; fault suite\nt2a3b3\nd1\nt2a1b1\nd1\nt2a3b3\nd1\nt2a1b1\nd1\n"
FINAL = ("completed", "cancelled", "failed", "interrupted")

ROUTER_SCRIPT = """
import json, sys, zenoh
config = zenoh.Config.from_json5(json.dumps({"mode": "router", "listen": {"endpoints": [sys.argv[1]]},
    "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}}}))
with zenoh.open(config):
    print("ready", flush=True)
    sys.stdin.read()
"""

# The operator's tool in a child process: one command to the device, the reply as one JSON line.
OPERATOR_SCRIPT = """
import sys
from rehap_gateway.api.client import GatewayClient
from rehap_gateway.api.models import parse_command
from rehap_gateway.api.zenoh_config import ZenohSettings
with GatewayClient.open(sys.argv[2], ZenohSettings.for_client([sys.argv[1]]), connect_timeout_s=10) as client:
    print(client.command(parse_command(sys.argv[3]), timeout_s=10).model_dump_json(), flush=True)
"""


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def find_sim() -> str | None:
    for candidate in (os.environ.get("REHAP_SIM"), ROOT / "build/device/rehap-sim", ROOT / ".venv/bin/rehap-sim"):
        if candidate and Path(candidate).is_file() and os.access(candidate, os.X_OK):
            return str(candidate)
    return None


def wait_for(predicate: Callable[[], Any], timeout_s: float, interval_s: float = 0.1) -> Any:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        value = predicate()
        if value:
            return value
        time.sleep(interval_s)
    return predicate()


def _first_line(proc: subprocess.Popen, timeout_s: float, what: str) -> str:
    ready, _, _ = select.select([proc.stdout], [], [], timeout_s)
    line = proc.stdout.readline().decode(errors="replace").strip() if ready else ""
    if not line:
        raise RuntimeError(f"{what} said nothing within {timeout_s} s (exit {proc.poll()})")
    return line


class Rig:
    def __init__(self, workdir: Path, sim: str) -> None:
        self.workdir = workdir
        self.sim_binary = sim
        self.router_endpoint = f"tcp/127.0.0.1:{free_port()}"
        self.sim_port = free_port()
        self.gateway_db = workdir / "gateway.sqlite3"
        self.web_dir = workdir / "web"
        self.web_dir.mkdir(exist_ok=True)
        self.procs: dict[str, subprocess.Popen] = {}
        self.web_url = ""
        self.http: httpx.Client | None = None
        self.patient_id = 0
        self.routine_id = 0
        self.web_env: dict[str, str] = {}
        self.gateway_env: dict[str, str] = {}

    # ------------------------------------------------------------------ processes

    def _spawn(self, name: str, argv: list[str], env: dict[str, str] | None = None, **kw: Any) -> subprocess.Popen:
        kw.setdefault("stdin", subprocess.DEVNULL)
        log = open(self.workdir / f"{name}.log", "ab")
        proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=log, env={**os.environ, **(env or {})}, **kw)
        log.close()  # the child has its own descriptor
        self.procs[name] = proc
        return proc

    def start_router(self) -> None:
        proc = self._spawn("router", [sys.executable, "-c", ROUTER_SCRIPT, self.router_endpoint], stdin=subprocess.PIPE)
        assert _first_line(proc, 30, "the Zenoh router") == "ready"

    def start_sim(self, *extra: str) -> None:
        proc = self._spawn("sim", [self.sim_binary, "--tcp", f"127.0.0.1:{self.sim_port}", *extra])
        said = _first_line(proc, 10, "rehap-sim")
        assert said == f"tcp 127.0.0.1:{self.sim_port}", said

    def start_gateway(self, env: dict[str, str] | None = None) -> None:
        self.gateway_env = dict(env or {})
        self._spawn("gateway", [*REHAP, "gateway", "--serial", f"socket://127.0.0.1:{self.sim_port}",
                                "--device-id", DEVICE, "--db", str(self.gateway_db),
                                "--zenoh-mode", "client", "--connect", self.router_endpoint], env=self.gateway_env)

    def start_web(self, env: dict[str, str] | None = None, **popen: Any) -> None:
        self.web_env = dict(env or {})
        proc = self._spawn("web", [*REHAP, "web", "--port", "0", "--db", self.web_db_url,
                                   "--connect", self.router_endpoint],
                           env={"REHAP_WEB_COOKIE_SECURE": "false", **self.web_env}, **popen)
        line = _first_line(proc, 90, "rehap web")
        assert line.startswith("rehap web: http://127.0.0.1:"), line
        self.web_url = line.removeprefix("rehap web: ")
        self.login()

    def kill(self, name: str) -> float:
        """SIGKILL a child; the monotonic time it was sent."""
        proc = self.procs[name]
        at = time.monotonic()
        proc.send_signal(signal.SIGKILL)
        proc.wait(10)
        proc.stdout.close()
        if proc.stdin:
            proc.stdin.close()
        return at

    def stop_one(self, name: str) -> None:
        proc = self.procs.pop(name, None)
        if proc is not None:
            stop_process(proc)
            for pipe in (proc.stdin, proc.stdout):
                if pipe:
                    pipe.close()

    def stop(self) -> None:
        if self.http is not None:
            self.http.close()
        for name in ("web", "gateway", "sim", "router"):
            self.stop_one(name)

    def alive(self, name: str) -> bool:
        proc = self.procs.get(name)
        return proc is not None and proc.poll() is None

    # ------------------------------------------------------------------ webapp

    @property
    def web_db_path(self) -> Path:
        return self.web_dir / "webapp.sqlite3"

    @property
    def web_db_url(self) -> str:
        return f"sqlite:///{self.web_db_path}"

    def login(self) -> None:
        if self.http is not None:
            self.http.close()
        self.http = httpx.Client(base_url=self.web_url, timeout=20)
        reply = self.http.post("/api/auth/login", json={"username": THERAPIST[0], "password": THERAPIST[1]})
        assert reply.status_code == 200, reply.text
        self.http.headers["X-CSRF-Token"] = reply.json()["csrf_token"]

    def device(self) -> dict[str, Any]:
        reply = self.http.get(f"/api/devices/{DEVICE}")
        return reply.json() if reply.status_code == 200 else {}

    def run(self, run_id: int) -> dict[str, Any]:
        reply = self.http.get(f"/api/runs/{run_id}")
        assert reply.status_code == 200, reply.text
        return reply.json()

    def start_run(self, routine_id: int | None = None) -> dict[str, Any]:
        reply = self.http.post(f"/api/devices/{DEVICE}/runs", json={
            "routine_id": routine_id or self.routine_id, "patient_id": self.patient_id, "controller": "paper",
            "resistance_sensitivity": 0.0})
        assert reply.status_code == 201, reply.text
        return reply.json()

    def run_under_way(self, progress: float = 0.1) -> dict[str, Any]:
        """With the device ready, a run started and past ``progress``: the moment to hurt something."""
        self.ready()
        run = self.start_run()
        self.wait_run(run["id"], lambda r: r["state"] == "running" and r["progress"] > progress, 30, "progress")
        return run

    def wait_run(self, run_id: int, predicate: Callable[[dict[str, Any]], bool], timeout_s: float,
                 what: str) -> dict[str, Any]:
        seen: dict[str, Any] = {}

        def check() -> bool:
            seen.update(self.run(run_id))
            return predicate(seen)

        assert wait_for(check, timeout_s, 0.05), f"run {run_id}: {what} not seen in {timeout_s} s; last {seen}"
        return seen

    def report(self, run_id: int) -> dict[str, Any]:
        reply = self.http.get(f"/api/runs/{run_id}/report")
        assert reply.status_code == 200, reply.text
        return reply.json()

    # ------------------------------------------------------------------ device

    def operator(self, command: dict[str, Any]) -> dict[str, Any]:
        """One command from an operator's tool (a child process with its own Zenoh session)."""
        done = subprocess.run([sys.executable, "-c", OPERATOR_SCRIPT, self.router_endpoint, DEVICE,
                               json.dumps(command)], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr[-2000:]
        return json.loads(done.stdout.strip().splitlines()[-1])

    def revive(self) -> None:
        """Starts again whatever a failed test left dead (so one failure does not fail the rest)."""
        if not self.alive("router"):
            self.start_router()
        if not self.alive("sim"):
            self.start_sim()
        if not self.alive("gateway"):
            self.start_gateway(self.gateway_env)
        if not self.alive("web"):
            self.start_web(self.web_env)

    def ready(self, timeout_s: float = 60.0) -> dict[str, Any]:
        """Waits until the webapp sees the device present and startable; a fault latched
        while no gateway spoke to it (host silence) is cleared, as the operator would."""
        self.revive()
        deadline = time.monotonic() + timeout_s
        called_at = time.time()
        last_seen = None
        moved = 0  # consecutive polls at which last_seen_s moved on, past called_at
        while time.monotonic() < deadline:
            device = self.device()
            job = device.get("job") or {}
            # Reports flowing (100 Hz: last_seen_s moves on between every two polls), not the last state of a
            # lost link. Any record moves last_seen_s, so one move can be the tail of a device stopped just
            # before this call (its fault and "link lost" events arriving late, its state the last it had):
            # only two moves in a row, both since the call, show a stream.
            seen = device.get("last_seen_s")
            moved = moved + 1 if last_seen is not None and seen not in (None, last_seen) and seen > called_at else 0
            fresh = moved >= 2
            last_seen = seen
            if device.get("present") and fresh and device.get("state") in ("idle", "locked") and (
                    job.get("state") in FINAL + (None,) or (job.get("run_id") and self.run(job["run_id"])["state"] in FINAL)):
                return device
            if device.get("present") and fresh and device.get("state") == "fault" and device.get("fault"):
                self.operator({"command": "clear_fault", "fault_code": device["fault"]["code"],
                               "issued_by": "fault-suite"})
            time.sleep(0.2)
        raise AssertionError(f"the device never became ready: {self.device()}")

    # ------------------------------------------------------------------ the gateway's recording

    def gateway_records(self, job_id: str) -> list[dict[str, Any]]:
        """Every record the gateway stored for the job, in seq order (read-only, WAL: safe while it writes)."""
        with sqlite3.connect(f"file:{self.gateway_db}?mode=ro", uri=True, timeout=10) as db:
            rows = db.execute("SELECT payload FROM records WHERE job_id = ? ORDER BY seq", (job_id,)).fetchall()
        return [json.loads(row[0]) for row in rows]

    def gateway_job_state(self, job_id: str) -> str | None:
        """The job's latest state in the gateway's recording."""
        with sqlite3.connect(f"file:{self.gateway_db}?mode=ro", uri=True, timeout=10) as db:
            row = db.execute("SELECT payload FROM records WHERE job_id = ? AND topic = 'job' ORDER BY seq DESC LIMIT 1",
                             (job_id,)).fetchone()
        return json.loads(row[0])["state"] if row else None

    def gateway_records_after(self, seq: int, limit: int = 2000) -> list[dict[str, Any]]:
        with sqlite3.connect(f"file:{self.gateway_db}?mode=ro", uri=True, timeout=10) as db:
            rows = db.execute("SELECT payload FROM records WHERE seq > ? ORDER BY seq LIMIT ?", (seq, limit)).fetchall()
        return [json.loads(row[0]) for row in rows]


def largest_gap(values: list[float]) -> float:
    return max((b - a for a, b in zip(values, values[1:])), default=0.0)


def state_times_s(records: list[dict[str, Any]]) -> list[float]:
    """Device time (s) of the state records, in seq order."""
    return [r["device_time_us"] / 1e6 for r in records if r["topic"] == "state"]


def assert_webapp_has_the_gateways_records(rig: Rig, run: dict[str, Any], gateway_crashed: bool = False) -> dict[str, Any]:
    """The webapp stored the gateway's records of the job: same first, last and count, no hole. After a
    gateway crash the webapp may hold more at the end: the gateway's last batch (≤ 100 ms, ≤ 200 records),
    published live but never committed (gateway/README.md, Recording); returns the report."""
    gateway: list[int] = []
    report: dict[str, Any] = {}

    def same() -> bool:  # both read again: each commits its last batch within ~100 ms
        gateway[:] = [r["seq"] for r in rig.gateway_records(run["job_id"])]
        report.update(rig.report(run["id"]))
        records = report["records"]
        if not gateway or records["first_seq"] != gateway[0] or \
                records["count"] != records["last_seq"] - records["first_seq"] + 1:
            return False
        if gateway_crashed:
            return 0 <= records["last_seq"] - gateway[-1] <= 200
        return (records["last_seq"], records["count"]) == (gateway[-1], len(gateway))

    assert wait_for(same, 15), f"webapp {report['records']} vs gateway {gateway[:1]}..{gateway[-1:]} ({len(gateway)})"
    assert gateway == list(range(gateway[0], gateway[-1] + 1)), "the gateway's own records of the job have a hole"
    assert report["records"]["holes"] == [] and report["records"]["unavailable_from_gateway"] == []
    return report
