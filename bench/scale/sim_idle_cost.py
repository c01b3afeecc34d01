"""What one real-time rehap-sim costs the machine: CPU and wake-ups, and the round trip a host byte sees.

    .venv/bin/python bench/scale/sim_idle_cost.py                       # $REHAP_SIM or build/device/rehap-sim
    .venv/bin/python bench/scale/sim_idle_cost.py --sim OLD --sim NEW   # side by side

For each binary, four situations, each measured over --window-s after --warmup-s:

- ``idle``: ``rehap-sim --tcp 127.0.0.1:0`` with no client;
- ``gateway``: a real ``rehap gateway`` attached (its default report rate), running nothing;
- ``routine``: the same gateway running the scale benchmark's routine (``paper`` controller, resistance
  detection off), started by a client in a child process (this process never opens a Zenoh session, so
  it can keep spawning) that says what the device was doing at the end of the window;
- ``round trip``: a raw TCP host sends an identify_request (a new session nonce each time) at random
  moments and times the identify_response: the device reads it at its next comm release (every
  2 ms), as the Due does, so 0-2 ms plus the simulator's own delay is what to expect.

CPU is utime + stime of the sim over the window (/proc/PID/stat), in % of one core; wake-ups are
voluntary context switches per second (/proc/PID/status; the sim is one thread). The scale benchmark
(bench/scale/run.py) runs 20 of these on 2 cores.
"""

from __future__ import annotations

import argparse
import os
import random
import socket
import statistics
import struct
import sys
import tempfile
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "webapp"))
from stack import Processes, find_sim, free_port, sim_address, start_gateway, start_sim  # noqa: E402  (bench/webapp/stack.py)

from run import ROUTINE  # noqa: E402  (the scale benchmark's hour of small slow cycles)

from rehap_gateway.protocol.codec import decode_frame, encode_message_frame  # noqa: E402
from rehap_gateway.protocol.frame import FrameDecoder  # noqa: E402
from rehap_gateway.protocol.messages import IdentifyRequest, IdentifyResponse  # noqa: E402

TICKS = os.sysconf("SC_CLK_TCK")
DEVICE = "simcost"

# Starts the routine, then after argv[3] seconds says what the device is doing (one state).
START_JOB = """
import sys, threading, time
from rehap_gateway.api.client import GatewayClient
from rehap_gateway.api.models import StartJob
from rehap_gateway.api.zenoh_config import ZenohSettings
from rehap_routines.limits import DEFAULT_LIMITS
client = GatewayClient.open(sys.argv[1], ZenohSettings.for_client([sys.argv[2]]), connect_timeout_s=20)
try:
    reply = client.command(StartJob(routine=sys.stdin.read(), limits=DEFAULT_LIMITS, controller="paper",
                                  resistance_sensitivity=0.0), timeout_s=20)
    print(reply.status, flush=True)
    if reply.status != "accepted":
        sys.exit(1)
    time.sleep(float(sys.argv[3]))
    seen, got = [], threading.Event()
    subscription = client.on_state(lambda state: (seen.append(state), got.set()))
    got.wait(10)
    subscription.close()
    print(f"{seen[0].state} segment {seen[0].segment_id} fault {seen[0].fault.name if seen[0].fault else None}" if seen else "no state", flush=True)
finally:
    client.close()
"""


def sim_counters(pid: int) -> tuple[int, int]:
    """(utime + stime in ticks, voluntary context switches) of ``pid``."""
    stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
    return int(stat[11]) + int(stat[12]), int(fields["voluntary_ctxt_switches"])


def measure(pid: int, window_s: float) -> tuple[float, float]:
    """(CPU % of one core, wake-ups per second) of ``pid`` over ``window_s``."""
    (cpu0, wake0), t0 = sim_counters(pid), time.monotonic()
    time.sleep(window_s)
    (cpu1, wake1), t1 = sim_counters(pid), time.monotonic()
    return 100.0 * (cpu1 - cpu0) / TICKS / (t1 - t0), (wake1 - wake0) / (t1 - t0)


def wait_for_log(child, text: str, timeout_s: float) -> None:
    deadline = time.monotonic() + timeout_s
    while text not in child.log.read_text(errors="replace"):
        if child.proc.poll() is not None or time.monotonic() > deadline:
            raise RuntimeError(f"{child.name} never logged {text!r}; see {child.log}")
        time.sleep(0.1)


def round_trips(address: str, count: int) -> list[float]:
    """Milliseconds from writing an identify_request to reading its identify_response, ``count`` times."""
    host, port = address.rsplit(":", 1)
    out = []
    with socket.create_connection((host, int(port)), timeout=5) as s:
        s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        decoder = FrameDecoder()
        for _ in range(count):
            time.sleep(random.uniform(0.005, 0.02))  # a random phase against the device's comm task
            nonce = random.getrandbits(32)
            request = encode_message_frame(0, IdentifyRequest(session_nonce=nonce))
            t0 = time.perf_counter()
            s.sendall(b"\x7e" + request)
            answered = False
            while not answered:
                for frame in decoder.feed(s.recv(4096)):
                    message = decode_frame(frame)
                    if isinstance(message, IdentifyResponse):
                        answered = True
            out.append((time.perf_counter() - t0) * 1e3)
    return out


def percentile(values: list[float], q: float) -> float:
    return statistics.quantiles(values, n=100, method="inclusive")[q - 1] if len(values) > 1 else values[0]


def run_binary(binary: str, args: argparse.Namespace, workdir: Path) -> dict[str, str]:
    rows: dict[str, str] = {}
    with Processes(workdir) as procs:
        sim = start_sim(procs, "sim-idle", binary)
        sim_address(sim)
        time.sleep(args.warmup_s)
        cpu, wakes = measure(sim.proc.pid, args.window_s)
        rows["idle (no client)"] = f"{cpu:6.2f} % {wakes:8.0f} /s"
    with Processes(workdir) as procs:
        sim = start_sim(procs, "sim-gw", binary)
        zenoh = f"tcp/127.0.0.1:{free_port()}"
        start_gateway(procs, DEVICE, sim_address(sim), ["--listen", zenoh])
        wait_for_log(sim, "client connected", 30)
        time.sleep(args.warmup_s)
        cpu, wakes = measure(sim.proc.pid, args.window_s)
        rows["gateway, nothing running"] = f"{cpu:6.2f} % {wakes:8.0f} /s"
        with tempfile.TemporaryFile("w+") as routine:
            routine.write(ROUTINE)
            routine.seek(0)
            starter = procs.spawn("client", "start-job", [sys.executable, "-c", START_JOB, DEVICE, zenoh,
                                                          str(args.warmup_s + args.window_s)], stdin=routine)
        if starter.first_line(60) != "accepted":
            raise RuntimeError(f"start_job was not accepted; see {starter.log}")
        time.sleep(args.warmup_s)
        for child in procs.children:
            if child.kind != "client" and child.proc.poll() is not None:
                raise RuntimeError(f"{child.name} stopped (exit {child.proc.returncode}); see {child.log}")
        cpu, wakes = measure(sim.proc.pid, args.window_s)
        starter.proc.wait(30)
        said = starter.log.read_text(errors="replace").splitlines()
        rows["gateway, routine running"] = f"{cpu:6.2f} % {wakes:8.0f} /s   (then: {said[-1] if len(said) > 1 else '?'})"
    with Processes(workdir) as procs:
        times = round_trips(sim_address(start_sim(procs, "sim-rt", binary)), args.round_trips)
        rows["round trip p50 / p99 / max"] = (f"{statistics.median(times):5.2f} / {percentile(times, 99):5.2f} / "
                                              f"{max(times):5.2f} ms")
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sim", action="append", help="a rehap-sim binary (repeatable; default $REHAP_SIM or build/)")
    parser.add_argument("--warmup-s", type=float, default=3.0)
    parser.add_argument("--window-s", type=float, default=10.0)
    parser.add_argument("--round-trips", type=int, default=300)
    args = parser.parse_args()
    binaries = args.sim or [find_sim()]
    print(f"rehap-sim cost, {args.window_s:g} s windows, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f} at start")
    for binary in binaries:
        with tempfile.TemporaryDirectory(prefix="sim-cost-") as tmp:
            try:
                rows = run_binary(binary, args, Path(tmp))
            except RuntimeError as error:  # the logs named are about to go: show the one that says why
                log = Path(str(error).rsplit("see ", 1)[-1])
                raise SystemExit(f"{error}\n{log.read_text(errors='replace')[-3000:] if log.is_file() else ''}")
        print(f"\n{binary}")
        print(f"  {'situation':28s} {'CPU core':>8s} {'wake-ups':>10s}")
        for what, figures in rows.items():
            print(f"  {what:28s} {figures}")
    print(f"\nload {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
