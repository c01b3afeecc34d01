"""Browser-like load on the webapp: signed-in users, /api/live WebSocket clients, timed REST calls.

Shared by bench/webapp/bench_api.py and bench/scale/run.py.
"""

from __future__ import annotations

import asyncio
import json
import time
from dataclasses import dataclass, field

import httpx
import websockets

from rehap_webapp.timing import server_time_ms


async def sign_in(client: httpx.AsyncClient, username: str, password: str) -> None:
    """Logs ``client`` in as a browser does: the session cookie in its jar, the CSRF header set."""
    reply = await client.post("/api/auth/login", json={"username": username, "password": password})
    if reply.status_code != 200:
        raise RuntimeError(f"login as {username}: {reply.status_code} {reply.text}")
    client.headers["X-CSRF-Token"] = reply.json()["csrf_token"]


def browser_headers(client: httpx.AsyncClient) -> dict[str, str]:
    """What a browser sends on the console's WebSocket: its cookies and this site's Origin."""
    origin = str(client.base_url).rstrip("/")
    return {"Cookie": "; ".join(f"{name}={value}" for name, value in client.cookies.items()), "Origin": origin}


@dataclass
class LiveStats:
    """What one /api/live client received: (monotonic arrival time, device, seq) per state message."""

    device: str | None
    states: list[tuple[float, str, int]] = field(default_factory=list)
    jobs: int = 0
    events: int = 0
    dropped_by_server: int = 0
    connected: asyncio.Event = field(default_factory=asyncio.Event)

    def states_between(self, start: float, end: float) -> list[tuple[float, str, int]]:
        return [s for s in self.states if start <= s[0] < end]


async def live_client(base_url: str, stats: LiveStats, stop: asyncio.Event, hz: float,
                      headers: dict[str, str]) -> None:
    """An /api/live client at ``hz`` (one device if ``stats.device``, like the console), until ``stop``."""
    query = f"state_hz={hz:g}" + (f"&devices={stats.device}" if stats.device else "")
    ws_url = base_url.replace("http://", "ws://").rstrip("/") + f"/api/live?{query}"
    async with websockets.connect(ws_url, additional_headers=headers, open_timeout=60, max_queue=None) as ws:
        while not stop.is_set():
            try:
                message = json.loads(await asyncio.wait_for(ws.recv(), timeout=0.5))
            except asyncio.TimeoutError:
                continue
            topic = message.get("topic")
            if topic == "state":
                stats.states.append((time.monotonic(), message["device_id"], message["seq"]))
            elif topic == "job":
                stats.jobs += 1
            elif topic == "event":
                stats.events += 1
            elif topic == "hello":
                stats.connected.set()


async def timed(api: httpx.AsyncClient, latencies: dict[str, list[float]], label: str, method: str, path: str,
                body: object = None, expect: tuple[int, ...] = (200,),
                server: dict[str, list[float]] | None = None) -> httpx.Response:
    """One request, its latency (ms) appended under ``label``; an unexpected status is an error.
    With ``server``, the webapp's own time for it (its Server-Timing header) goes there."""
    t0 = time.perf_counter()
    try:
        reply = await api.request(method, path, json=body)
    finally:  # a request that failed took its time too: never left out of the figures
        latencies.setdefault(label, []).append((time.perf_counter() - t0) * 1000)
    took = server_time_ms(reply.headers.get("server-timing")) if server is not None else None
    if took is not None:
        server.setdefault(label, []).append(took)
    if reply.status_code not in expect:
        raise RuntimeError(f"{method} {path}: {reply.status_code} {reply.text[:500]}")
    return reply


def percentile(values: list[float], p: float) -> float:
    """Nearest rank on sorted ``values``."""
    return values[min(len(values) - 1, int(p / 100 * len(values)))]


def latency_lines(latencies: dict[str, list[float]], goal_ms: float | None = 100.0) -> list[str]:
    """One line per label and one for all of them: p50, p95, p99, max."""
    def line(label: str, values: list[float]) -> str:
        values = sorted(values)
        return (f"  {label:44s} n {len(values):5d}  p50 {percentile(values, 50):6.1f} ms  "
                f"p95 {percentile(values, 95):6.1f} ms  p99 {percentile(values, 99):6.1f} ms  max {values[-1]:6.1f} ms")

    lines = [line(label, values) for label, values in latencies.items() if values]
    every = [v for values in latencies.values() for v in values]
    if every:
        lines.append(line("all", every) + (f"   (goal p99 <= {goal_ms:g} ms)" if goal_ms is not None else ""))
    return lines
