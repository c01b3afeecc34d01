"""Scale benchmark (issue 8 part 5): N simulated devices with their gateways running routines at once,
one webapp, one Zenoh router, and N browser-like clients (a WebSocket on /api/live at 10 Hz each plus
the console's REST calls), all on this machine. It prints figures and gates nothing.

    .venv/bin/python bench/scale/run.py [--devices 20] [--seconds 60] [--plain-router]

Layout (deploy/): one Zenoh router, the shipped deploy/zenoh/router.json5 (user/password, access
control) on 127.0.0.1 unless --plain-router; every gateway and the webapp are its clients
(`rehap gateway --zenoh-mode client`), as in docker-compose.yml. The devices are one `rehap-sim --tcp
127.0.0.1:0 --devices N` (one real-time loop for all, so N simulators cost the machine about what one
does: a real device costs the host nothing); --sim-per-device runs one rehap-sim process each.

Per browser i (signed in as its own therapist, session cookie and Origin like the console): a
WebSocket watching device i at --hz, a run of a long routine started through the API, and every
second the run panel's poll of its run plus, at random, the other pages' calls (MIX). After the
measured window the runs are cancelled through the API and everything is stopped; then

- CPU and RSS per component kind come from /proc over the window;
- telemetry loss compares, per run, the device's reports as its gateway recorded them (the
  gateway's seq numbers for the job, and the device's 10 ms report clock for reports lost on the
  serial link) with what the webapp's recorder stored for that run, and what each WebSocket
  client received with what it asked for (--hz over the window).

bench/scale/README.md says what the figures mean; docs/SCALE.md has the measured ones.
"""

from __future__ import annotations

import argparse
import asyncio
import contextlib
import json
import os
import random
import secrets
import signal
import sqlite3
import sys
import tempfile
import time
from dataclasses import dataclass, field
from pathlib import Path

import httpx

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "webapp"))
from load import LiveStats, browser_headers, latency_lines, live_client, percentile, sign_in, timed  # noqa: E402
from stack import (Processes, add_users, find_sim, free_port, sim_address, sim_addresses,  # noqa: E402
                   start_gateway, start_router, start_sim, start_webapp, webapp_url)

from proc_stats import ProcSampler  # noqa: E402
from profile_summary import summarize  # noqa: E402

PASSWORD_ENV = "REHAP_ZENOH_PASSWORD"  # rehap_gateway.api.zenoh_config's (not imported: that imports zenoh)
START_TRIES = 10
WARMUP_S = 3.0  # after the runs start, before the window: every run is past its start
# A long routine of small slow cycles, 1 h. On today's device build the paper controller follows it
# without a fault (bench/scale/README.md: most larger moves trip the stall monitor on the default plant).
ROUTINE = "; scale benchmark: small hip and knee cycles\nrepeat 450\n t3a3b3\n d1\n t3a1b1\n d1\nend\n"
# The console's calls besides the run panel's 1 Hz poll of its run: (probability per second, label).
MIX = [(0.5, "GET /api/devices"), (0.2, "GET /api/devices/{device}"), (0.1, "GET /api/patients"),
       (0.1, "GET /api/routines"), (0.1, "POST /api/routines/check"), (0.1, "GET /api/runs?patient_id"),
       (0.05, "GET /api/runs/{run}/report"), (0.05, "GET /api/runs/{run}/telemetry?max_points=500"),
       (0.05, "GET /api/auth/me")]


@dataclass
class Browser:
    index: int
    device: str
    username: str
    password: str
    client: httpx.AsyncClient | None = None
    patient_id: int = 0
    run_id: int = 0
    live: LiveStats | None = None


@dataclass
class Outcome:
    started: float = 0.0
    ended: float = 0.0
    latencies: dict[str, list[float]] = field(default_factory=dict)
    server_latencies: dict[str, list[float]] = field(default_factory=dict)  # the webapp's own (Server-Timing)
    loop_late_ms: list[float] = field(default_factory=list)  # this process's event loop (loop_lateness)
    start_latencies: dict[str, list[float]] = field(default_factory=dict)
    browsers: list[Browser] = field(default_factory=list)
    runs: dict[int, dict] = field(default_factory=dict)  # run id -> the webapp's run at the end
    errors: list[str] = field(default_factory=list)  # REST calls of the mix that failed
    refused_starts: list[str] = field(default_factory=list)
    lag: list[list[int]] = field(default_factory=list)  # per sample, per run: gateway's records - webapp's
    profiles: list[str] = field(default_factory=list)  # profile_summary lines (--py-spy)


def read_only(path: Path) -> contextlib.closing[sqlite3.Connection]:
    return contextlib.closing(sqlite3.connect(f"file:{path}?mode=ro", uri=True))


def recorder_lag(workdir: Path, browsers: list[Browser]) -> list[int]:
    """Per run, how many of its job's records the gateway has recorded that the webapp has not (yet)."""
    lags = []
    with read_only(workdir / "webapp.sqlite3") as web:
        for b in (b for b in browsers if b.run_id):
            job_id, stored = web.execute("SELECT job_id, (SELECT count(*) FROM run_records WHERE run_id = runs.id) "
                                         "FROM runs WHERE id = ?", (b.run_id,)).fetchone()
            with read_only(workdir / f"gateway-{b.device}.sqlite3") as gw:
                recorded = gw.execute("SELECT count(*) FROM records WHERE job_id = ?", (job_id,)).fetchone()[0]
            lags.append(max(0, recorded - stored))  # the gateway commits every 100 ms: the webapp may be ahead
    return lags


async def loop_lateness(late_ms: list[float], stop: asyncio.Event, period_s: float = 0.005) -> None:
    """How late this process's event loop wakes a task (ms), every ``period_s``: a request's answer
    that arrives while the loop is late is timed late by as much."""
    while not stop.is_set():
        asked = time.perf_counter() + period_s
        await asyncio.sleep(period_s)
        late_ms.append(max(0.0, (time.perf_counter() - asked) * 1000))


def request_for(label: str, b: Browser) -> tuple[str, str, object]:
    method, path = label.split(" ", 1)
    path = path.format(device=b.device, run=b.run_id)
    if path == "/api/runs?patient_id":
        path = f"/api/runs?patient_id={b.patient_id}&limit=30"
    body = {"text": ROUTINE} if path == "/api/routines/check" else None
    return method, path, body


async def browse(b: Browser, out: Outcome, stop: asyncio.Event) -> None:
    """The browser's REST calls, open loop: each at its own time, whether or not the last one answered."""
    rng = random.Random(b.index)
    pending: set[asyncio.Task] = set()
    tick = time.monotonic() + rng.random()

    async def one(label: str, delay: float) -> None:
        await asyncio.sleep(delay)
        method, path, body = request_for(label, b)
        try:
            await timed(b.client, out.latencies, label, method, path, body, server=out.server_latencies)
        except Exception as error:  # counted and shown, never hidden
            out.errors.append(f"{label}: {type(error).__name__}: {error}")

    while not stop.is_set():
        await asyncio.sleep(max(0.0, tick - time.monotonic()))
        if stop.is_set():
            break
        labels = ["GET /api/runs/{run}"] + [label for p, label in MIX if rng.random() < p]
        if not b.run_id:  # its device never took the run: the pages without one
            labels = [label for label in labels if "{run}" not in label]
        for label in labels:
            task = asyncio.create_task(one(label, rng.random() * 0.9))
            pending.add(task)
            task.add_done_callback(pending.discard)
        tick += 1.0
    await asyncio.gather(*pending)


BEGAN = time.monotonic()


def say(text: str) -> None:
    """Progress on stderr (the figures go to stdout)."""
    print(f"[{time.monotonic() - BEGAN:6.1f} s] {text}", file=sys.stderr, flush=True)


async def wait_until(predicate, timeout_s: float, what: str, fatal: bool = True) -> bool:
    deadline = time.monotonic() + timeout_s
    while not await predicate():
        if time.monotonic() > deadline:
            if fatal:
                raise RuntimeError(f"timed out after {timeout_s:g} s waiting for {what}")
            say(f"gave up waiting for {what} after {timeout_s:g} s")
            return False
        await asyncio.sleep(0.5)
    return True


async def finish(tasks: list[asyncio.Task], timeout_s: float, what: str) -> None:
    """Waits for ``tasks``; past ``timeout_s`` they are cancelled, and that is said."""
    done, late = await asyncio.wait(tasks, timeout=timeout_s)
    for task in late:
        task.cancel()
    if late:
        say(f"{len(late)} {what} still busy after {timeout_s:g} s: cancelled")
    for task in done:
        task.result()  # raises what went wrong


async def start_profiles(py_spy: str, procs: Processes, seconds: float) -> list[tuple[Path, asyncio.subprocess.Process]]:
    """py-spy on the webapp and the first gateway for the window (the router is native code; spawned without
    preexec_fn: this process has threads by now; py-spy ends by itself after ``seconds``)."""
    profiles = []
    for kind in ("webapp", "gateway"):
        child = next(c for c in procs.children if c.kind == kind)
        out = procs.workdir / f"profile-{child.name}.raw"
        spy = await asyncio.create_subprocess_exec(
            py_spy, "record", "--nonblocking", "-r", "50", "-d", str(int(seconds)), "-f", "raw",
            "-p", str(child.proc.pid), "-o", str(out),
            stdout=asyncio.subprocess.DEVNULL, stderr=asyncio.subprocess.DEVNULL)
        profiles.append((out, spy))
    return profiles


async def drive(url: str, args: argparse.Namespace, browsers: list[Browser],
                procs: Processes, sampler: ProcSampler) -> Outcome:
    out = Outcome(browsers=browsers)
    # An idle connection is dropped here before uvicorn's 5 s keep-alive timeout closes it: at equal
    # timeouts (httpx's default expiry is 5 s too) a request can go out on a socket the server is
    # closing ("Server disconnected without sending a response"), which a browser would retry.
    limits = httpx.Limits(max_connections=50, max_keepalive_connections=20, keepalive_expiry=4.0)
    try:
        for b in browsers:
            b.client = httpx.AsyncClient(base_url=url, timeout=60, limits=limits)
            await sign_in(b.client, b.username, b.password)
            reply = await timed(b.client, {}, "", "POST", "/api/patients",
                                {"name": f"Patient {b.index}", "height_m": 1.65, "weight_kg": 60.0, "side": "left"},
                                (201,))
            b.patient_id = reply.json()["id"]
        first = browsers[0].client
        routine = await timed(first, {}, "", "POST", "/api/routines", {"name": "scale", "text": ROUTINE}, (201,))
        routine_id = routine.json()["id"]
        devices = {b.device for b in browsers}

        async def all_present() -> bool:
            procs.check_alive()
            seen = {d["id"] for d in (await timed(first, {}, "", "GET", "/api/devices")).json()
                    if d["present"] and d["state"] in ("idle", "locked")}
            return devices <= seen

        say("signed in; waiting for the devices")
        await wait_until(all_present, 300, f"all {len(devices)} devices present and idle")
        say("devices present; opening the WebSockets")
        stop_live = asyncio.Event()
        live_tasks = []
        for b in browsers:  # one after another, as browsers open the console
            b.live = LiveStats(device=b.device)
            live_tasks.append(asyncio.create_task(live_client(url, b.live, stop_live, args.hz, browser_headers(b.client))))
            await asyncio.sleep(0.05)

        async def all_connected() -> bool:
            for task in live_tasks:
                if task.done():
                    task.result()  # raises what went wrong
            return all(b.live.connected.is_set() for b in browsers)

        await wait_until(all_connected, 60, "every WebSocket's hello")
        say("WebSockets open; starting the runs")
        for b in browsers:
            body = {"routine_id": routine_id, "patient_id": b.patient_id, "controller": "paper",
                    "resistance_sensitivity": 0.0}
            for attempt in range(START_TRIES):  # as a therapist presses Start again
                run = await timed(b.client, out.start_latencies, "POST /api/devices/{device}/runs", "POST",
                                  f"/api/devices/{b.device}/runs", body, (201, 409, 502, 504))
                if run.status_code == 201:
                    break
                say(f"start on {b.device} refused ({run.status_code} {run.json().get('detail')}); again in 2 s")
                out.refused_starts.append(f"{b.device}: {run.status_code} {run.json().get('detail')}")
                await asyncio.sleep(2.0)
            else:  # measured without it: the figures say which device had no run
                say(f"{b.device} refused {START_TRIES} starts: it runs nothing in this measurement")
                continue
            b.run_id = run.json()["id"]
        await asyncio.sleep(WARMUP_S)
        stop_rest = asyncio.Event()
        sampler.mark()
        out.started = time.monotonic()
        say(f"runs started; measuring for {args.seconds:g} s")
        rest = [asyncio.create_task(browse(b, out, stop_rest)) for b in browsers]
        lateness = asyncio.create_task(loop_lateness(out.loop_late_ms, stop_rest))
        profiles = await start_profiles(args.py_spy, procs, args.seconds) if args.py_spy else []
        while time.monotonic() - out.started < args.seconds:
            await asyncio.sleep(min(5.0, args.seconds - (time.monotonic() - out.started)))
            # on a thread: reading /proc and the databases here would hold up the requests being timed
            await asyncio.to_thread(sampler.sample)
            procs.check_alive()
            out.lag.append(await asyncio.to_thread(recorder_lag, procs.workdir, browsers))
            say(f"recorder behind the gateways by {max(out.lag[-1])} records (worst run)")
        out.ended = time.monotonic()
        sampler.mark()
        say("window over; stopping the clients and cancelling the runs")
        stop_rest.set()
        await finish([*rest, lateness], 90, "REST browsers")
        for path, spy in profiles:
            try:
                await asyncio.wait_for(spy.wait(), 30)
            except asyncio.TimeoutError:
                spy.kill()
            if path.exists():
                out.profiles.extend(summarize(path))
        stop_live.set()
        await finish(live_tasks, 30, "WebSocket clients")
        for b in (b for b in browsers if b.run_id):  # the therapists stop their runs
            try:
                await timed(b.client, out.start_latencies, "POST /api/runs/{run}/cancel", "POST",
                            f"/api/runs/{b.run_id}/cancel", None, (200, 409))
            except (httpx.HTTPError, RuntimeError) as error:  # said, and the figures still printed
                say(f"cancelling {b.device}'s run failed: {type(error).__name__} {error}")

        async def all_final() -> bool:
            for b in (b for b in browsers if b.run_id):
                out.runs[b.run_id] = (await timed(b.client, {}, "", "GET", f"/api/runs/{b.run_id}")).json()
            return all(r["state"] in ("completed", "cancelled", "failed", "interrupted") for r in out.runs.values())

        if await wait_until(all_final, 120, "every run to end (in the webapp)", fatal=False):
            await asyncio.sleep(2.0)  # the recorder's last batch (it writes every 100 ms)
        say("runs ended; stopping everything")
    finally:
        for b in browsers:
            if b.client is not None:
                await b.client.aclose()
    return out


# ---------------------------------------------------------------------- telemetry loss


@dataclass
class Loss:
    device: str
    run_state: str
    gateway_records: int
    webapp_records: int
    missing_in_webapp: int
    extra_in_webapp: int
    serial_lost_reports: int  # state reports the gateway never got (holes in the device's report clock)
    gaps_declared: int


def telemetry_loss(workdir: Path, web_db: Path, out: Outcome, report_hz: int) -> list[Loss]:
    period_us = 1_000_000 / report_hz
    losses = []
    with read_only(web_db) as web:
        for b in (b for b in out.browsers if b.run_id):
            run = out.runs[b.run_id]
            stored = {row[0] for row in web.execute("SELECT seq FROM run_records WHERE run_id = ?", (b.run_id,))}
            gaps = json.loads(web.execute("SELECT gaps FROM runs WHERE id = ?", (b.run_id,)).fetchone()[0] or "[]")
            with read_only(workdir / f"gateway-{b.device}.sqlite3") as gw:
                rows = gw.execute("SELECT seq, topic, payload FROM records WHERE job_id = ? ORDER BY seq",
                                  (run["job_id"],)).fetchall()
            recorded = {seq for seq, _, _ in rows}
            clock = [json.loads(payload)["device_time_us"] for _, topic, payload in rows if topic == "state"]
            lost = sum(max(0, round((later - earlier) / period_us) - 1) for earlier, later in zip(clock, clock[1:]))
            losses.append(Loss(b.device, run["state"], len(recorded), len(stored), len(recorded - stored),
                               len(stored - recorded), lost, len(gaps)))
    return losses


# ---------------------------------------------------------------------- report


def print_report(args: argparse.Namespace, out: Outcome, sampler: ProcSampler, losses: list[Loss]) -> None:
    window = out.ended - out.started
    print(f"\nScale benchmark: {args.devices} devices + gateways, 1 webapp, 1 Zenoh router "
          f"({'plain' if args.plain_router else 'deploy/zenoh/router.json5: user/password + access control'}; "
          f"gateways in {args.gateway_mode} mode, state reports at {args.report_hz} Hz), "
          f"{len(out.browsers)} browsers (WebSocket at {args.hz:g} Hz + REST); window {window:.1f} s; "
          f"{os.cpu_count()} cores")
    print("\n".join(sampler.table()))
    print(f"  sim: {sim_layout(args)}")
    if out.profiles:
        print("  where the samples go (py-spy over the window; bench/scale/profile_summary.py):")
        print("\n".join(out.profiles))
    print(f"\nAPI latency (REST mix, {sum(len(v) for v in out.latencies.values())} requests, "
          f"{sum(len(v) for v in out.latencies.values()) / window:.1f}/s, open loop, {len(out.errors)} errors)")
    print("\n".join(latency_lines(out.latencies)))
    print("  the webapp's own time for them (Server-Timing: from its arrival at the app, the admission door\n"
          "  included, to its answer's start; the rest is the client's loop, the host's scheduler, the sockets):")
    print("\n".join(latency_lines(out.server_latencies, goal_ms=None)))
    if out.loop_late_ms:
        late = sorted(out.loop_late_ms)
        print(f"  the benchmark's own event loop (its 20 browsers): late by p50 {percentile(late, 50):.1f} ms, "
              f"p99 {percentile(late, 99):.1f} ms, max {late[-1]:.1f} ms (a 5 ms sleep, {len(late)} times)")
    print("  not in the mix (once per run):")
    print("\n".join(latency_lines(out.start_latencies)[:-1]))
    for error in out.errors[:5]:
        print(f"  error: {error}")
    for refusal in out.refused_starts:
        print(f"  a start refused (tried again): {refusal}")

    print("\nTelemetry loss per run (goal 0)")
    print(f"  {'device':10s} {'run':10s} {'gateway':>8s} {'webapp':>8s} {'missing':>8s} {'extra':>6s} "
          f"{'serial':>7s} {'gaps':>5s}")
    for loss in losses:
        print(f"  {loss.device:10s} {loss.run_state:10s} {loss.gateway_records:8d} {loss.webapp_records:8d} "
              f"{loss.missing_in_webapp:8d} {loss.extra_in_webapp:6d} {loss.serial_lost_reports:7d} "
              f"{loss.gaps_declared:5d}")
    print(f"  {'all':10s} {'':10s} {sum(l.gateway_records for l in losses):8d} "
          f"{sum(l.webapp_records for l in losses):8d} {sum(l.missing_in_webapp for l in losses):8d} "
          f"{sum(l.extra_in_webapp for l in losses):6d} {sum(l.serial_lost_reports for l in losses):7d} "
          f"{sum(l.gaps_declared for l in losses):5d}")
    print("  gateway: the job's records in the gateway's recording; webapp: stored for the run; missing: in the "
          "first, not the second; serial: state reports lost between device and gateway (device clock holes)")
    if out.lag and out.lag[-1]:
        print(f"  the webapp's recorder behind the gateways at the end of the window: worst run {max(out.lag[-1])} "
              f"records, all runs {sum(out.lag[-1])}")
    for run in out.runs.values():
        if run["state"] != "cancelled":  # cancelled is how the benchmark ends them
            print(f"  run {run['id']} on {run['device_id']}: {run['state']}: {run['reason']}")

    expected = args.hz * window
    print(f"\nWebSocket /api/live, each client one device at {args.hz:g} Hz: expected {expected:.0f} state "
          f"messages per client over the window")
    worst_gap, received = 0.0, []
    for b in out.browsers:
        states = b.live.states_between(out.started, out.ended)
        received.append(len(states))
        times = [t for t, _, _ in states]
        worst_gap = max([worst_gap, *(later - earlier for earlier, later in zip(times, times[1:]))])
    print(f"  received per client: min {min(received)}, mean {sum(received) / len(received):.1f}, max {max(received)} "
          f"({100 * sum(received) / (expected * len(received)):.1f} % of expected); longest silence "
          f"{worst_gap * 1000:.0f} ms (period {1000 / args.hz:.0f} ms)")


def sim_layout(args: argparse.Namespace) -> str:
    if args.sim_per_device:
        return f"{args.devices} rehap-sim processes, one device each (--sim-per-device)"
    return f"1 rehap-sim process serving all {args.devices} devices (--devices {args.devices}): its row is all of them"


def start_sims(procs: Processes, devices: list[str], sim_per_device: bool) -> list[str]:
    """Each device's HOST:PORT: one rehap-sim for all of them, or one each."""
    sim = find_sim()
    if sim_per_device:
        return [sim_address(child) for child in [start_sim(procs, f"sim-{d}", sim) for d in devices]]
    return sim_addresses(start_sim(procs, "sim", sim, devices=len(devices)), len(devices))


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--devices", type=int, default=20, help="devices, gateways and browsers (default 20)")
    parser.add_argument("--seconds", type=float, default=60.0, help="the measured window (default 60)")
    parser.add_argument("--hz", type=float, default=10.0, help="each WebSocket's state rate (default 10)")
    parser.add_argument("--plain-router", action="store_true", help="a router without authentication and access control")
    parser.add_argument("--gateway-mode", choices=("client", "peer"), default="client",
                        help="the gateways' Zenoh mode: client (docker-compose.yml, default) or peer (gateway/README.md's "
                             "second gateway on a host)")
    parser.add_argument("--report-hz", type=int, default=100,
                        help="each gateway's --report-hz: the devices' state report rate, 50..100 (default 100)")
    parser.add_argument("--py-spy", metavar="PATH", help="profile the webapp and a gateway over the window "
                                                         "with this py-spy binary (not a project dependency)")
    parser.add_argument("--sim-per-device", action="store_true",
                        help="one rehap-sim process per device (default: one process serving all, --devices N)")
    parser.add_argument("--workdir", help="databases and logs (default: a new temporary directory, kept)")
    args = parser.parse_args()
    workdir = Path(args.workdir or tempfile.mkdtemp(prefix="rehap-bench-scale-"))
    workdir.mkdir(parents=True, exist_ok=True)
    devices = [f"sim{i + 1:02d}" for i in range(args.devices)]
    web_db = workdir / "webapp.sqlite3"
    browsers = [Browser(i, device, f"therapist{i + 1:02d}", secrets.token_urlsafe(12)) for i, device in enumerate(devices)]
    add_users(f"sqlite:///{web_db}", {b.username: ("therapist", b.password) for b in browsers})
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    zenoh_users = {f"gateway-{d}": secrets.token_hex(12) for d in devices}
    webapp_zenoh = secrets.token_hex(12)

    def on_signal(*_: object) -> None:
        raise KeyboardInterrupt

    signal.signal(signal.SIGTERM, on_signal)
    signal.signal(signal.SIGINT, signal.default_int_handler)  # even when started with SIGINT ignored (a shell's `&`)
    print(f"workdir {workdir}", flush=True)
    with Processes(workdir) as procs:
        router = start_router(procs, endpoint, None if args.plain_router else zenoh_users, webapp_zenoh)
        if router.first_line(60) != "ready":
            raise RuntimeError(f"the router did not start; see {router.log}")
        for device, address in zip(devices, start_sims(procs, devices, args.sim_per_device)):
            auth = [] if args.plain_router else ["--zenoh-user", f"gateway-{device}"]
            start_gateway(procs, device, address, ["--zenoh-mode", args.gateway_mode, "--connect", endpoint, *auth,
                                                   "--report-hz", str(args.report_hz)],
                          env={PASSWORD_ENV: zenoh_users[f"gateway-{device}"]})
        auth = [] if args.plain_router else ["--zenoh-user", "webapp"]
        url = webapp_url(start_webapp(procs, f"sqlite:///{web_db}", ["--connect", endpoint, *auth],
                                      env={PASSWORD_ENV: webapp_zenoh}), 180)
        print(f"webapp {url}; {len(procs.children)} processes started", flush=True)
        sampler = ProcSampler(procs.children)
        out = asyncio.run(drive(url, args, browsers, procs, sampler))
        procs.stop(("webapp",))  # first: its recorder's last batch is written on the way out
        procs.stop(("gateway",))
    print_report(args, out, sampler, telemetry_loss(workdir, web_db, out, args.report_hz))
    return 0


if __name__ == "__main__":
    try:
        sys.exit(main())
    except KeyboardInterrupt:
        print("bench/scale/run.py: interrupted; every process it started was stopped", file=sys.stderr)
        sys.exit(130)
