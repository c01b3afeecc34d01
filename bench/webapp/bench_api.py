"""Webapp API latency with live WebSocket clients (a benchmark: it prints figures, gates nothing).

Starts rehap-sim, the gateway (a Zenoh router, as `rehap up` runs it) and
`rehap web` as processes on loopback (stack.py), opens N WebSocket clients
on /api/live at R Hz each (default 20 at 10 Hz), and meanwhile times REST
requests (device list, patient list, routine check, run list) one after
another (load.py). Goal: p99 <= 100 ms with 20 clients at 10 Hz.
bench/scale/run.py is the same with many devices.

    .venv/bin/python bench/webapp/bench_api.py [--clients 20] [--hz 10] [--seconds 15]
"""

from __future__ import annotations

import argparse
import asyncio
import statistics
import sys
import tempfile
import time
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parent))
from load import LiveStats, latency_lines, live_client, sign_in, timed  # noqa: E402
from stack import Processes, add_users, find_sim, free_port, sim_address, start_gateway, start_sim, start_webapp, webapp_url  # noqa: E402

PASSWORD = "bench-password"


async def measure(url: str, args: argparse.Namespace) -> None:
    async with httpx.AsyncClient(base_url=url, timeout=10) as admin:
        await sign_in(admin, "bench", PASSWORD)
        token = (await admin.post("/api/auth/tokens", json={"name": "bench", "role": "therapist"})).json()["token"]
    headers = {"Authorization": f"Bearer {token}"}
    async with httpx.AsyncClient(base_url=url, timeout=10, headers=headers) as api:
        deadline = time.monotonic() + 30
        while time.monotonic() < deadline and not [d for d in (await timed(api, {}, "", "GET", "/api/devices")).json()
                                                   if d["present"]]:
            await asyncio.sleep(0.1)
        await api.post("/api/patients", json={"name": "Bench", "height_m": 1.7, "weight_kg": 70, "side": "left"})
        stop = asyncio.Event()
        stats = [LiveStats(device=None) for _ in range(args.clients)]
        clients = []
        for one in stats:  # one after another: a burst of handshakes is not what is measured
            clients.append(asyncio.create_task(live_client(url, one, stop, args.hz, headers)))
            await asyncio.sleep(0.05)
        while not all(s.connected.is_set() for s in stats):
            for failed in (c for c in clients if c.done()):
                failed.result()  # raises what went wrong
            await asyncio.sleep(0.05)
        requests = [("GET", "/api/devices", None), ("GET", "/api/patients", None),
                    ("POST", "/api/routines/check", {"text": "t10a10b5\nrepeat 10\n t30b60\n d3\n t30b5\nend\n"}),
                    ("GET", "/api/runs", None)]
        latencies: dict[str, list[float]] = {}
        server: dict[str, list[float]] = {}  # the webapp's own time (Server-Timing)
        started = time.monotonic()
        while time.monotonic() - started < args.seconds:
            for method, path, body in requests:
                await timed(api, latencies, path, method, path, body, server=server)
        ended = time.monotonic()
        stop.set()
        await asyncio.gather(*clients)
    count = sum(len(v) for v in latencies.values())
    print(f"webapp API latency with {args.clients} WebSocket clients at {args.hz:g} Hz, {ended - started:.1f} s, "
          f"{count} requests (one at a time)")
    print("\n".join(latency_lines(latencies)))
    print("  the webapp's own time for them (Server-Timing):")
    print("\n".join(latency_lines(server, goal_ms=None)))
    rates = [len(s.states_between(started, ended)) / (ended - started) for s in stats]
    if rates:
        print(f"  state messages per client: mean {statistics.mean(rates):.1f}/s, min {min(rates):.1f}/s, "
              f"max {max(rates):.1f}/s (asked {args.hz:g}/s)")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--clients", type=int, default=20)
    parser.add_argument("--hz", type=float, default=10.0)
    parser.add_argument("--seconds", type=float, default=15.0)
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="rehap-bench-web-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    db_url = f"sqlite:///{workdir / 'web.sqlite3'}"
    add_users(db_url, {"bench": ("admin", PASSWORD)})
    with Processes(workdir) as procs:
        sim = start_sim(procs, "sim", find_sim())
        start_gateway(procs, "bench", sim_address(sim), ["--listen", endpoint])
        url = webapp_url(start_webapp(procs, db_url, ["--connect", endpoint]))
        asyncio.run(measure(url, args))


if __name__ == "__main__":
    main()
