"""Benchmark: the gateway's Zenoh path at 100 Hz, measured from another process.

Three processes, all on 127.0.0.1 (scouting off, explicit endpoints):

``source``      a synthetic device: sends real ``state_report`` frames (the
                protocol codec's bytes) over TCP at 100 Hz, like rehap-sim
                behind ``socket://``. Its ``device_time_us`` is its own
                Unix time in µs (mod 2**32) so the end-to-end delay can be
                computed at the far end.
``gateway``     what the gateway does per report: read the bytes, resync and
                CRC-check (FrameDecoder), decode, build the state message (``LiveState``),
                stamp and record it (Recorder, SQLite WAL, synchronous=FULL,
                real file), and publish it with ``GatewayServer`` as a Zenoh
                router. It stamps ``received_unix_ns`` when the bytes were read.
``subscriber``  a Zenoh client in its own process subscribed to
                ``rehap/<id>/state``; parses every payload into the model.

Reported per run, each with its goal beside it: the state rate the
subscriber sees (and seq gaps); the latency the gateway adds = subscriber
receive time - gateway read time (decode + model + record + Zenoh + loopback
+ the subscriber's parse), p50/p99/max (goal p99 <= 2 ms); the end-to-end
delay from the source's send (synthetic source only); the gateway's CPU
share of one core (utime+stime from /proc over the window; goal <= 5 %) and
the same as CPU time per report in µs, which depends far less on the
machine's load than the latency tails do; and the 1-min load average while
measuring. ``--runs N`` repeats and summarises. Last, the per-report floor:
the real path back to back in one process (:func:`run_micro`).

``--real`` runs rehap-sim (build/device) as the source and the real
``rehap gateway`` process; ``--gateway-cmd`` / ``--source-cmd`` run any
other command lines (``{zenoh_port}``, ``{source_port}``, ``{tmp}``,
``{python}`` substituted). Run: ``python bench/gateway/bench_zenoh.py --real --runs 3``.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import shlex
import socket
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[2] / "tests"))
from support.processes import stop_processes  # noqa: E402  (shared with the tests; the other benches import it from here)

DEVICE = "bench"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


# --------------------------------------------------------------------------- source


def run_source(port: int, rate_hz: float, duration_s: float) -> None:
    from rehap_gateway.protocol import DeviceState, StateReport, encode_message_frame

    server = socket.socket()
    server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
    server.bind(("127.0.0.1", port))
    server.listen(1)
    print("ready", flush=True)
    conn, _ = server.accept()
    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    period = 1.0 / rate_hz
    start = time.monotonic()
    n = 0
    seq = 0
    while time.monotonic() - start < duration_s:
        target = start + n * period
        delay = target - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        t = n * period
        report = StateReport(
            device_time_us=(time.time_ns() // 1000) & 0xFFFFFFFF, state=DeviceState.RUNNING, queue_credits=6,
            fault_code=0, config_crc=0x1234, segment_id=1 + n // 100, segment_elapsed_ms=(n % 100) * 10,
            femur_reference_deg=30.0 + 10.0 * (t % 1.0), femur_position_deg=30.0, femur_velocity_deg_s=5.0,
            femur_output_duty=0.25, tibia_reference_deg=45.0, tibia_position_deg=44.8, tibia_velocity_deg_s=-2.0,
            tibia_output_duty=-0.1, frames_accepted=n, bad_frames=0, naks_sent=0, overruns=0, tx_dropped=0,
            faults_raised=0, events_emitted=0, commands_rejected=0, last_completed_segment_id=n // 100,
        )
        try:
            conn.sendall(encode_message_frame(seq, report))
        except OSError:
            break
        seq = (seq + 1) & 0x0F
        n += 1
    conn.close()
    server.close()


# --------------------------------------------------------------------------- gateway


class _SyntheticService:
    """Reads frames from the source and emits each report (a ``LiveState``) like the device service."""

    def __init__(self, source_port: int) -> None:
        self.source_port = source_port
        self.listeners: list = []
        self.reports = 0

    def subscribe(self, listener):
        self.listeners.append(listener)
        return lambda: self.listeners.remove(listener)

    async def command(self, request):
        from rehap_gateway.api.models import CommandReply

        return CommandReply.refuse(request, "not_connected", "benchmark source")

    async def run(self) -> None:
        from rehap_gateway.api.live_state import LiveState
        from rehap_gateway.protocol import FrameDecoder, StateReport, decode_frame

        reader, _ = await asyncio.open_connection("127.0.0.1", self.source_port)
        decoder = FrameDecoder()
        while True:
            data = await reader.read(4096)
            if not data:
                return
            now_ns = time.time_ns()
            for frame in decoder.feed(data):
                message = decode_frame(frame)
                if isinstance(message, StateReport):
                    state = LiveState(message, device_id=DEVICE, received_unix_ns=now_ns)
                    self.reports += 1
                    for listener in self.listeners:
                        listener(state)


def run_gateway(zenoh_port: int, source_port: int, db: str) -> None:
    from rehap_gateway.api.server import serve
    from rehap_gateway.api.zenoh_config import ZenohSettings
    from rehap_gateway.recording import Recorder

    async def main() -> None:
        service = _SyntheticService(source_port)
        settings = ZenohSettings.for_gateway(listen=[f"tcp/127.0.0.1:{zenoh_port}"])
        recorder = Recorder(db, device_id=DEVICE, synchronous=os.environ.get("BENCH_SYNC", "FULL"),
                            flush_interval_s=float(os.environ.get("BENCH_FLUSH_S", "0.1")))
        try:
            async with serve(service, DEVICE, settings=settings, recorder=recorder):
                print("ready", flush=True)
                await service.run()
        finally:
            recorder.close()

    asyncio.run(main())


# --------------------------------------------------------------------------- subscriber


def run_subscriber(zenoh_port: int, warmup_s: float, duration_s: float, e2e: bool) -> None:
    import zenoh

    from rehap_gateway.api.client import open_session
    from rehap_gateway.api.keys import DeviceKeys
    from rehap_gateway.api.models import State
    from rehap_gateway.api.zenoh_config import ZenohSettings

    samples: list[tuple[int, int, int, int]] = []
    measuring = [False]
    streaming = threading.Event()

    def on_state(sample: zenoh.Sample) -> None:
        recv_ns = time.time_ns()
        state = State.model_validate_json(sample.payload.to_bytes())
        streaming.set()
        if measuring[0]:
            samples.append((recv_ns, state.seq, state.received_unix_ns, state.device_time_us))

    # retries until the router is up (a profiler may start it after this process)
    session = open_session(ZenohSettings.for_client([f"tcp/127.0.0.1:{zenoh_port}"]), connect_timeout_s=20)
    try:
        sub = session.declare_subscriber(DeviceKeys(DEVICE).state, on_state)
        print("ready", flush=True)
        # The warm-up starts at the first state: a gateway's session opens early in its start
        # (imports, the recording, the device's identify come after), and its start is no part
        # of what it costs at 100 Hz.
        print("streaming" if streaming.wait(30) else "no states in 30 s", flush=True)
        time.sleep(warmup_s)
        measuring[0] = True
        t0 = time.monotonic()
        time.sleep(duration_s)
        measuring[0] = False
        window = time.monotonic() - t0
        sub.undeclare()
    finally:
        session.close()
    added_ms, e2e_ms = [], []
    for recv_ns, _seq, read_ns, device_us in samples:
        if read_ns:
            added_ms.append((recv_ns - read_ns) / 1e6)
        if e2e:  # the synthetic source's device clock is Unix time in µs mod 2**32
            e2e_ms.append((((recv_ns // 1000) - device_us) % 2**32) / 1000.0)
    seqs = [s[1] for s in samples]
    gaps = sum(1 for a, b in zip(seqs, seqs[1:]) if b != a + 1)
    print(json.dumps({
        "received": len(samples), "window_s": window, "rate_hz": len(samples) / window, "seq_gaps": gaps,
        "added_ms": _stats(added_ms), "end_to_end_ms": _stats(e2e_ms),
    }), flush=True)


def _stats(values: list[float]) -> dict[str, float]:
    if not values:
        return {}
    ordered = sorted(values)
    pick = lambda q: ordered[min(len(ordered) - 1, int(q * len(ordered)))]  # noqa: E731
    return {"p50": statistics.median(ordered), "p99": pick(0.99), "max": ordered[-1], "n": len(ordered)}


# --------------------------------------------------------------------------- per-report CPU


def run_micro(reports: int, db: str) -> dict[str, float]:
    """CPU per state report of the real gateway's path, in one process:
    the bytes of each report frame go into the real ``DeviceLink`` of a real
    ``GatewayService`` (frame decode, the sender's acknowledgement
    bookkeeping, decode, ConnectionManager, DeviceControl, the job runner's
    and the service's listeners, ``LiveState``; the first report on the loop's
    path, the rest on the reader thread's, as in the gateway), then ``GatewayServer.publish``
    (Recorder: seq, JSON, SQLite batch) and a Zenoh put to a subscribed
    client session. Back to back, so wake-ups and idle costs are excluded:
    the floor that the 100 Hz figure adds to, and independent of the
    machine's load to the extent CPU time is."""
    import zenoh

    from rehap_gateway.api.server import GatewayServer
    from rehap_gateway.api.zenoh_config import ZenohSettings, build_config
    from rehap_gateway.connection import ConnectionState, DeviceIdentity
    from rehap_gateway.link import DeviceLink
    from rehap_gateway.protocol import PROTOCOL_HASH, DeviceState, StateReport, encode_message_frame
    from rehap_gateway.recording import Recorder
    from rehap_gateway.service import GatewayService

    port = _free_port()
    router = zenoh.open(build_config(ZenohSettings.for_gateway(listen=[f"tcp/127.0.0.1:{port}"])))
    client = zenoh.open(build_config(ZenohSettings.for_client([f"tcp/127.0.0.1:{port}"])))
    got = [0]
    sub = client.declare_subscriber(f"rehap/{DEVICE}/state", lambda s: got.__setitem__(0, got[0] + 1))
    recorder = Recorder(db, device_id=DEVICE)

    async def run() -> tuple[float, float]:
        service = GatewayService("socket://127.0.0.1:1", device_id=DEVICE)  # never opened
        connection = service.connection
        # no transport: nothing is written; reports take the reader thread's path (off_loop) as in the gateway
        link = DeviceLink(connection._on_message, lambda reason: None, off_loop=connection._off_loop)
        connection._link = link
        # The calls below are the reader thread's (its shortcut for a lone
        # report frame); what it hands to the loop, the loop delivers.
        link._loop, link._loop_thread = asyncio.get_running_loop(), -1
        connection.state = ConnectionState.CONNECTED
        connection.identity = DeviceIdentity(1, "bench", PROTOCOL_HASH, 16, 8)
        service.control.on_connected(connection.identity, None)
        connection._off_loop_ok = True
        server = GatewayServer(service, router, DEVICE, recorder=recorder)
        await server.start()
        frames = []
        for n in range(reports):
            report = StateReport(
                device_time_us=n * 10_000, state=DeviceState.IDLE, queue_credits=6, fault_code=0, config_crc=1,
                segment_id=0, segment_elapsed_ms=0, femur_reference_deg=n * 0.01, femur_position_deg=1.0,
                femur_velocity_deg_s=1.0, femur_output_duty=0.1, tibia_reference_deg=2.0, tibia_position_deg=2.0,
                tibia_velocity_deg_s=0.0, tibia_output_duty=0.0, frames_accepted=n, bad_frames=0, naks_sent=0,
                overruns=0, tx_dropped=0, faults_raised=0, events_emitted=0, commands_rejected=0,
                last_completed_segment_id=0, position_valid=1,
            )
            frames.append(b"\x7e" + encode_message_frame(0, report))
        await asyncio.sleep(0.3)
        connection._last_tick_ms = link._clock()  # supervision's clock starts now (no stall warning)
        cpu0, wall0 = time.process_time(), time.perf_counter()
        chunk = 250  # the calling thread's CPU per chunk: its minimum is the least disturbed by other load
        best = float("inf")
        for i in range(0, len(frames), chunk):
            t0 = time.thread_time()
            for data in frames[i:i + chunk]:
                link._on_data(data)
            best = min(best, (time.thread_time() - t0) / len(frames[i:i + chunk]))
            await asyncio.sleep(0.02)  # let Zenoh's threads drain: a pause, as between reports
            connection._last_tick_ms = link._clock()
        recorder.flush()
        cpu1, wall1 = time.process_time(), time.perf_counter()
        await asyncio.sleep(0.3)
        await server.close()
        return cpu1 - cpu0, best

    try:
        cpu, best = asyncio.run(run())
    finally:
        sub.undeclare()
        client.close()
        router.close()
        recorder.close()
    return {"reports": reports, "cpu_us_per_report": cpu / reports * 1e6,
            "path_thread_us_per_report_min": best * 1e6, "delivered": got[0]}


# --------------------------------------------------------------------------- orchestration


def _cpu_s(pid: int) -> float:
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    ticks = os.sysconf("SC_CLK_TCK")
    return (int(fields[11]) + int(fields[12])) / ticks  # utime, stime


def _spawn(args: list[str]) -> subprocess.Popen:
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, text=True)
    return proc


def _wait_ready(proc: subprocess.Popen, what: str, word: str = "ready") -> None:
    line = proc.stdout.readline().strip()
    if line != word:
        raise SystemExit(f"{what} did not start (said {line!r})")


GOAL_P99_MS = 2.0
GOAL_CPU_PERCENT = 5.0
REAL_SOURCE = "{sim} --tcp 127.0.0.1:{source_port}"  # {sim}: $REHAP_SIM, else build/device/rehap-sim
REAL_GATEWAY = ("{python} -m rehap_gateway.cli gateway --serial socket://127.0.0.1:{source_port} --device-id bench "
                "--listen tcp/127.0.0.1:{zenoh_port} --db {tmp}/bench-gateway.db")


def _loadavg() -> float:
    return float(Path("/proc/loadavg").read_text().split()[0])


def run_once(args: argparse.Namespace) -> dict:
    """One measurement: source, gateway and subscriber processes, a window."""
    me = [sys.executable, os.path.abspath(__file__)]
    zenoh_port, source_port = _free_port(), _free_port()
    total_s = args.warmup_s + args.duration_s + 3.0
    procs: list[subprocess.Popen] = []
    with tempfile.TemporaryDirectory() as tmp:
        subst = {"zenoh_port": zenoh_port, "source_port": source_port, "tmp": tmp, "python": sys.executable,
                 "root": str(Path(__file__).resolve().parents[2]),
                 "sim": os.environ.get("REHAP_SIM") or str(Path(__file__).resolve().parents[2] / "build/device/rehap-sim")}
        source_cmd = REAL_SOURCE if args.real and not args.source_cmd else args.source_cmd
        gateway_cmd = REAL_GATEWAY if args.real and not args.gateway_cmd else args.gateway_cmd
        source_cmd = source_cmd and source_cmd.format(**subst)
        gateway_cmd = gateway_cmd and gateway_cmd.format(**subst)
        try:
            if source_cmd:
                source = subprocess.Popen(shlex.split(source_cmd), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                procs.append(source)
                time.sleep(1.0)
            else:
                source = _spawn(me + ["--role", "source", "--source-port", str(source_port),
                                      "--rate-hz", str(args.rate_hz), "--duration-s", str(total_s + 2)])
                procs.append(source)
                _wait_ready(source, "source")
            if gateway_cmd:
                gateway = subprocess.Popen(shlex.split(gateway_cmd), stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                procs.append(gateway)
            else:
                gateway = _spawn(me + ["--role", "gateway", "--zenoh-port", str(zenoh_port),
                                       "--source-port", str(source_port), "--db", str(Path(tmp) / "bench.db")])
                procs.append(gateway)
                _wait_ready(gateway, "gateway")
            subscriber = _spawn(me + ["--role", "subscriber", "--zenoh-port", str(zenoh_port),
                                      "--warmup-s", str(args.warmup_s), "--duration-s", str(args.duration_s)]
                                + ([] if source_cmd else ["--e2e"]))
            procs.append(subscriber)
            _wait_ready(subscriber, "subscriber")
            _wait_ready(subscriber, "the state stream", "streaming")
            time.sleep(args.warmup_s)
            load0 = _loadavg()
            cpu0, wall0 = _cpu_s(gateway.pid), time.monotonic()
            time.sleep(args.duration_s)
            cpu1, wall1 = _cpu_s(gateway.pid), time.monotonic()
            load1 = _loadavg()
            result = json.loads(subscriber.stdout.readline())
            subscriber.wait(10)
        finally:
            stop_processes(reversed(procs))
    window = wall1 - wall0
    result["gateway_cpu_percent_of_core"] = 100.0 * (cpu1 - cpu0) / window
    # per report of the rate the gateway was fed (the subscriber may miss some)
    result["gateway_cpu_us_per_report"] = (cpu1 - cpu0) / (args.rate_hz * window) * 1e6
    result["loadavg_1m"] = (load0 + load1) / 2
    result["loadavg_1m_range"] = [load0, load1]
    result["source"] = source_cmd or "synthetic 100 Hz state_report frames over TCP"
    result["gateway"] = gateway_cmd or "built-in: FrameDecoder + decode + State + Recorder(SQLite) + GatewayServer"
    return result


def _met(ok: bool) -> str:
    return "met" if ok else "NOT met"


def print_run(result: dict, rate_hz: float) -> None:
    a, e = result["added_ms"], result["end_to_end_ms"]
    cpu, per = result["gateway_cpu_percent_of_core"], result["gateway_cpu_us_per_report"]
    print(f"  rate seen by a subscriber in another process  {result['rate_hz']:7.2f} Hz   (target {rate_hz:g}; "
          f"{result['received']} in {result['window_s']:.1f} s, {result['seq_gaps']} seq gaps)")
    if a:
        print(f"  gateway-added latency p50 / p99 / max        {a['p50']:6.3f} / {a['p99']:6.3f} / {a['max']:6.3f} ms"
              f"   goal p99 <= {GOAL_P99_MS:g} ms: {_met(a['p99'] <= GOAL_P99_MS)}")
    if e:
        print(f"  end to end (source send -> subscriber)       {e['p50']:6.3f} / {e['p99']:6.3f} / {e['max']:6.3f} ms")
    print(f"  gateway CPU                                  {cpu:6.2f} % of one core   goal <= {GOAL_CPU_PERCENT:g} %: "
          f"{_met(cpu <= GOAL_CPU_PERCENT)}")
    print(f"  gateway CPU per report (all its threads)     {per:6.0f} us   (load-independent-ish; "
          f"{GOAL_CPU_PERCENT:g} % at {rate_hz:g} Hz = {GOAL_CPU_PERCENT * 1e4 / rate_hz:.0f} us)")
    lo, hi = result["loadavg_1m_range"]
    print(f"  machine load while measuring                 {result['loadavg_1m']:6.2f}   (1-min load average, "
          f"{lo:.2f} -> {hi:.2f}, {os.cpu_count()} CPUs)")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--role", choices=("source", "gateway", "subscriber"), help=argparse.SUPPRESS)
    parser.add_argument("--zenoh-port", type=int)
    parser.add_argument("--source-port", type=int)
    parser.add_argument("--db")
    parser.add_argument("--rate-hz", type=float, default=100.0)
    parser.add_argument("--warmup-s", type=float, default=5.0,
                        help="after the subscriber's first state (default 5)")
    parser.add_argument("--duration-s", type=float, default=20.0)
    parser.add_argument("--runs", type=int, default=1, help="repeat the measurement (a summary follows)")
    parser.add_argument("--real", action="store_true",
                        help="rehap-sim ($REHAP_SIM, else build/device) as the source and the real `rehap gateway` process")
    parser.add_argument("--gateway-cmd", help="run this instead of the built-in gateway ({zenoh_port}, {source_port}, {tmp})")
    parser.add_argument("--source-cmd", help="run this instead of the synthetic source ({source_port})")
    parser.add_argument("--json", action="store_true", help="print the results as JSON only")
    parser.add_argument("--e2e", action="store_true", help=argparse.SUPPRESS)
    parser.add_argument("--micro-reports", type=int, default=3000, help="reports for the per-report CPU floor (0 = skip)")
    args = parser.parse_args()
    if args.role == "source":
        run_source(args.source_port, args.rate_hz, args.duration_s)
        return 0
    if args.role == "gateway":
        run_gateway(args.zenoh_port, args.source_port, args.db)
        return 0
    if args.role == "subscriber":
        run_subscriber(args.zenoh_port, args.warmup_s, args.duration_s, args.e2e)
        return 0

    results = []
    for n in range(args.runs):
        result = run_once(args)
        results.append(result)
        if not args.json:
            if n == 0:
                print(f"source:  {result['source']}\ngateway: {result['gateway']}")
            print(f"run {n + 1}/{args.runs}, {args.duration_s:g} s at {args.rate_hz:g} Hz:")
            print_run(result, args.rate_hz)
    micro = None
    if args.micro_reports:
        with tempfile.TemporaryDirectory() as tmp:
            micro = run_micro(args.micro_reports, str(Path(tmp) / "micro.db"))
    if args.json:
        print(json.dumps({"runs": results, "per_report_floor": micro, "rate_target_hz": args.rate_hz}, indent=2))
        return 0
    if len(results) > 1:
        p99 = sorted(r["added_ms"].get("p99", float("nan")) for r in results)
        cpu = sorted(r["gateway_cpu_percent_of_core"] for r in results)
        per = sorted(r["gateway_cpu_us_per_report"] for r in results)
        load = sorted(r["loadavg_1m"] for r in results)
        print(f"summary of {len(results)} runs (min .. max):")
        print(f"  p99 {p99[0]:.3f} .. {p99[-1]:.3f} ms (goal <= {GOAL_P99_MS:g}: met in "
              f"{sum(x <= GOAL_P99_MS for x in p99)}/{len(p99)})   CPU {cpu[0]:.2f} .. {cpu[-1]:.2f} % (goal <= "
              f"{GOAL_CPU_PERCENT:g}: met in {sum(x <= GOAL_CPU_PERCENT for x in cpu)}/{len(cpu)})   "
              f"{per[0]:.0f} .. {per[-1]:.0f} us/report   load {load[0]:.2f} .. {load[-1]:.2f}")
    if micro:
        print(f"per-report floor, back to back in one process (the real DeviceLink -> GatewayService -> "
              f"GatewayServer path, Recorder + Zenoh put): {micro['cpu_us_per_report']:.0f} us CPU of the process, "
              f"{micro['path_thread_us_per_report_min']:.0f} us on the calling thread (least-disturbed chunk); "
              f"{micro['delivered']} of {micro['reports']} reports reached the subscriber")
    return 0


if __name__ == "__main__":
    sys.exit(main())
