"""The webapp and `rehap up` as processes, driven only through HTTP.

- A run survives the webapp being SIGKILLed mid-run: restarted on the same
  database it backfills what it missed from the gateway's history, so its
  stored records are exactly the gateway's, with no gap.
- `rehap up` starts simulator + gateway + webapp, prints the console URL and,
  on the first start only, the admin's password; Ctrl-C stops everything.
"""

from __future__ import annotations

import os
import queue
import signal
import sqlite3
import subprocess
import sys
import threading
import time

import httpx

from rehap_webapp.auth import create_user
from rehap_webapp.db.engine import Database

from conftest import PATIENT, free_port, wait_for

REHAP = [sys.executable, "-m", "rehap_routines.command_line"]
ENV = {**os.environ, "REHAP_WEB_COOKIE_SECURE": "false"}  # plain http on loopback in these tests
LONG_ROUTINE = "t1a1b1\nd3\nt1a0.5b0.5\nd3\n"  # 8 s


def _read_until(proc: subprocess.Popen, predicate, timeout_s: float) -> list[str]:
    """Lines the process prints until one matches (a reader thread: no blocking past the deadline)."""
    if not hasattr(proc, "lines"):
        proc.lines = queue.Queue()  # type: ignore[attr-defined]
        threading.Thread(target=lambda: [proc.lines.put(l.rstrip("\n")) for l in proc.stdout], daemon=True).start()
    lines, deadline = [], time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        try:
            lines.append(proc.lines.get(timeout=0.2))
        except queue.Empty:
            continue
        if predicate(lines[-1]):
            return lines
    raise AssertionError(f"not seen in {timeout_s} s; output so far: {lines}")


def _web(db_url: str, endpoint: str, log) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([*REHAP, "web", "--port", "0", "--db", db_url, "--connect", endpoint], env=ENV,
                            stdout=subprocess.PIPE, stderr=log, text=True)
    line = _read_until(proc, lambda text: text.startswith("rehap web: http://"), 60)[-1]
    return proc, line.removeprefix("rehap web: ")


def _login(url: str, user: str, password: str) -> httpx.Client:
    client = httpx.Client(base_url=url, timeout=10)
    reply = client.post("/api/auth/login", json={"username": user, "password": password})
    assert reply.status_code == 200, reply.text
    client.headers["X-CSRF-Token"] = reply.json()["csrf_token"]
    return client


def test_a_run_has_no_gap_when_the_webapp_is_killed_and_restarted_mid_run(tmp_path, stack) -> None:
    db_url = f"sqlite:///{tmp_path / 'web.sqlite3'}"
    db = Database(db_url)
    db.migrate()
    with db.sessions() as session:
        create_user(session, "maria", "therapist", "therapist-password")
        session.commit()
    db.close()
    log = open(tmp_path / "web.log", "w")
    web, url = _web(db_url, stack.endpoint, log)
    try:
        client = _login(url, "maria", "therapist-password")
        assert wait_for(lambda: any(d["present"] and d["state"] in ("idle", "locked") for d in client.get("/api/devices").json()), 20)
        patient = client.post("/api/patients", json=PATIENT).json()["id"]
        routine = client.post("/api/routines", json={"name": "long", "text": LONG_ROUTINE}).json()["id"]
        run = client.post(f"/api/devices/{stack.device_id}/runs", json={
            "routine_id": routine, "patient_id": patient, "controller": "paper", "resistance_sensitivity": 0.0}).json()
        assert wait_for(lambda: client.get(f"/api/runs/{run['id']}").json()["progress"] > 0.1, 10)
        web.send_signal(signal.SIGKILL)
        web.wait(5)
        time.sleep(2.0)  # the run goes on without the webapp
        web, url = _web(db_url, stack.endpoint, log)
        client = _login(url, "maria", "therapist-password")
        assert wait_for(lambda: client.get(f"/api/runs/{run['id']}").json()["state"] == "completed", 30)
        time.sleep(0.3)  # the writer's last batch
        report = client.get(f"/api/runs/{run['id']}/report").json()
        with sqlite3.connect(f"file:{stack.gateway_db}?mode=ro", uri=True) as gateway_db:
            gateway = [r[0] for r in gateway_db.execute("SELECT seq FROM records WHERE job_id = ? ORDER BY seq",
                                                        (run["job_id"],))]
        assert report["records"]["holes"] == [] and report["records"]["unavailable_from_gateway"] == []
        assert (report["records"]["first_seq"], report["records"]["last_seq"], report["records"]["count"]) == (
            gateway[0], gateway[-1], len(gateway))
        assert report["state"] == "completed" and report["executed_s"] >= 7.5
    finally:
        web.terminate()
        web.wait(10)
        log.close()


def _up(tmp_path, zenoh_port: int) -> subprocess.Popen:
    return subprocess.Popen([*REHAP, "up", "--data-dir", str(tmp_path / "data"), "--port", "0",
                             "--zenoh-port", str(zenoh_port)], env=ENV, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_rehap_up_starts_everything_prints_the_url_and_the_first_password_once(tmp_path) -> None:
    from conftest import find_sim

    if find_sim() is None:
        import pytest

        pytest.skip("rehap-sim is not built")
    zenoh_port = free_port()
    up = _up(tmp_path, zenoh_port)
    try:
        lines = _read_until(up, lambda text: "console" in text, 90)
        password = lines[lines.index(next(l for l in lines if "with the password" in l)) + 2].strip()
        url = next(l for l in lines if "console" in l).split()[1]
        assert url.startswith("http://127.0.0.1:")
        page = httpx.get(url)  # the console, or the notice that it is not built
        assert "Rehap" in page.text and (page.status_code == 200 or "make console" in page.text), page.text[:300]
        client = _login(url, "admin", password)
        assert wait_for(lambda: [d["id"] for d in client.get("/api/devices").json()] == ["sim1"], 20)
        up.send_signal(signal.SIGINT)
        assert up.wait(30) == 0
        _read_until(up, lambda text: "stopped" in text, 5)
        try:
            httpx.get(url, timeout=2)
            raise AssertionError("the webapp still answers after Ctrl-C")
        except httpx.TransportError:
            pass
    finally:
        if up.poll() is None:
            up.kill()
    again = _up(tmp_path, zenoh_port)
    try:
        lines = _read_until(again, lambda text: "console" in text, 90)
        assert not any("password" in l for l in lines)  # shown only on the first start
        again.send_signal(signal.SIGINT)
        assert again.wait(30) == 0
    finally:
        if again.poll() is None:
            again.kill()
