"""Webapp API latency with live WebSocket clients (a benchmark: it prints figures, gates nothing).

Starts rehap-sim, the gateway and `rehap web` as processes on loopback, opens
N WebSocket clients on /api/live at R Hz each (default 20 at 10 Hz), and
meanwhile times REST requests (device list, patient list, routine check,
run list) one after another. Goal: p99 <= 100 ms with 20 clients at 10 Hz.

    .venv/bin/python bench/webapp/bench_api.py [--clients 20] [--hz 10] [--seconds 15]
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import socket
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import httpx
import websockets

ROOT = Path(__file__).resolve().parents[2]
REHAP = [sys.executable, "-m", "rehap_routines.command_line"]


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def start_stack(workdir: Path) -> tuple[list[subprocess.Popen], str]:
    sim = os.environ.get("REHAP_SIM") or str(ROOT / "build/device/rehap-sim")
    sim_port, zenoh_port = free_port(), free_port()
    endpoint = f"tcp/127.0.0.1:{zenoh_port}"
    procs = [subprocess.Popen([sim, "--tcp", f"127.0.0.1:{sim_port}"], stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)]
    time.sleep(0.3)
    procs.append(subprocess.Popen([*REHAP, "gateway", "--serial", f"socket://127.0.0.1:{sim_port}", "--device-id", "bench",
                                   "--listen", endpoint, "--db", str(workdir / "gw.sqlite3")],
                                  stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    db_url = f"sqlite:///{workdir / 'web.sqlite3'}"
    add = subprocess.run([*REHAP, "users", "add", "bench", "--role", "admin", "--password-stdin", "--db", db_url],
                         input="bench-password\n", text=True, capture_output=True)
    assert add.returncode == 0, add.stderr
    web = subprocess.Popen([*REHAP, "web", "--port", "0", "--db", db_url, "--connect", endpoint],
                           env={**os.environ, "REHAP_WEB_COOKIE_SECURE": "false"}, stdout=subprocess.PIPE, text=True,
                           stderr=subprocess.DEVNULL)
    procs.append(web)
    url = web.stdout.readline().strip().removeprefix("rehap web: ")
    return procs, url


async def ws_client(url: str, token: str, hz: float, stop: asyncio.Event, counts: list[int]) -> None:
    ws_url = url.replace("http://", "ws://") + f"api/live?state_hz={hz}"
    async with websockets.connect(ws_url, additional_headers={"Authorization": f"Bearer {token}"}, open_timeout=60) as ws:
        index = len(counts)
        counts.append(0)
        while not stop.is_set():
            try:
                message = json.loads(await asyncio.wait_for(ws.recv(), timeout=0.5))
            except asyncio.TimeoutError:
                continue
            if message.get("topic") == "state":
                counts[index] += 1


async def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--hz", type=float, default=10.0)
    parser.add_argument("--seconds", type=float, default=15.0)
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="rehap-bench-web-"))
    procs, url = start_stack(workdir)
    try:
        async with httpx.AsyncClient(base_url=url, timeout=10) as admin:
            login = (await admin.post("/api/auth/login", json={"username": "bench", "password": "bench-password"})).json()
            admin.headers["X-CSRF-Token"] = login["csrf_token"]
            token = (await admin.post("/api/auth/tokens", json={"name": "bench", "role": "therapist"})).json()["token"]
        headers = {"Authorization": f"Bearer {token}"}
        async with httpx.AsyncClient(base_url=url, timeout=10, headers=headers) as api:
            deadline = time.monotonic() + 20
            while time.monotonic() < deadline and not [d for d in (await api.get("/api/devices")).json() if d["present"]]:
                await asyncio.sleep(0.1)
            await api.post("/api/patients", json={"name": "Bench", "height_m": 1.7, "weight_kg": 70, "side": "left"})
            stop, counts = asyncio.Event(), []
            clients = []
            for _ in range(args.clients):  # one after another: a burst of handshakes is not what is measured
                clients.append(asyncio.create_task(ws_client(url, token, args.hz, stop, counts)))
                await asyncio.sleep(0.05)
            while len(counts) < args.clients:
                failed = [c for c in clients if c.done()]
                if failed:
                    failed[0].result()  # raises what went wrong
                await asyncio.sleep(0.05)
            requests = [("GET", "/api/devices", None), ("GET", "/api/patients", None),
                        ("POST", "/api/routines/check", {"text": "t10a10b5\nrepeat 10\n t30b60\n d3\n t30b5\nend\n"}),
                        ("GET", "/api/runs", None)]
            latencies: dict[str, list[float]] = {path: [] for _, path, _ in requests}
            start_counts, started = list(counts), time.monotonic()
            while time.monotonic() - started < args.seconds:
                for method, path, body in requests:
                    t0 = time.perf_counter()
                    reply = await api.request(method, path, json=body)
                    latencies[path].append((time.perf_counter() - t0) * 1000)
                    assert reply.status_code == 200, reply.text
            elapsed = time.monotonic() - started
            stop.set()
            await asyncio.gather(*clients)
        rates = [(c - s) / elapsed for c, s in zip(counts, start_counts)]
        every = sorted(v for values in latencies.values() for v in values)

        def pct(values: list[float], p: float) -> float:
            return values[min(len(values) - 1, int(p / 100 * len(values)))]

        print(f"webapp API latency with {args.clients} WebSocket clients at {args.hz:g} Hz, {elapsed:.1f} s, "
              f"{len(every)} requests (one at a time)")
        for path, values in latencies.items():
            values.sort()
            print(f"  {path:22s} p50 {pct(values, 50):6.1f} ms  p95 {pct(values, 95):6.1f} ms  "
                  f"p99 {pct(values, 99):6.1f} ms  max {values[-1]:6.1f} ms")
        print(f"  {'all':22s} p50 {pct(every, 50):6.1f} ms  p95 {pct(every, 95):6.1f} ms  "
              f"p99 {pct(every, 99):6.1f} ms  max {every[-1]:6.1f} ms   (goal p99 <= 100 ms)")
        if rates:
            print(f"  state messages per client: mean {statistics.mean(rates):.1f}/s, min {min(rates):.1f}/s, "
                  f"max {max(rates):.1f}/s (asked {args.hz:g}/s)")
    finally:
        for proc in reversed(procs):
            proc.terminate()
            proc.wait(10)


if __name__ == "__main__":
    asyncio.run(main())
