"""What one real-time rehap-sim costs the machine: CPU and wake-ups, and the round trip a host byte sees.

    .venv/bin/python bench/scale/sim_idle_cost.py                       # $REHAP_SIM or build/device/rehap-sim
    .venv/bin/python bench/scale/sim_idle_cost.py --sim OLD --sim NEW   # side by side
    .venv/bin/python bench/scale/sim_idle_cost.py --fleet 20             # 1 process x 20 devices vs 20 x 1

For each binary, four situations, each measured over --window-s after --warmup-s:

- ``idle``: ``rehap-sim --tcp 127.0.0.1:0`` with no client;
- ``gateway``: a real ``rehap gateway`` attached (its default report rate), running nothing;
- ``routine``: the same gateway running the scale benchmark's routine (``paper`` controller, resistance
  detection off), started by a client in a child process (this process never opens a Zenoh session, so
  it can keep spawning) that says what the device was doing at the end of the window;
- ``round trip``: a raw TCP host sends an identify_request (a new session nonce each time) at random
  moments and times the identify_response: the device reads it at its next comm release (every
  2 ms), as the Due does, so 0-2 ms plus the simulator's own delay is what to expect.

``--fleet N`` instead compares the scale benchmark's two layouts of N devices: one ``rehap-sim
--devices N`` against N one-device processes. Device 1 has a real ``rehap gateway``, the others a raw
TCP host (a child process) that identifies and then reads every state report; the figures are the sum
over the sim processes, with the state reports each raw host received per second (the devices' 100 Hz:
every device is really serving its line).

CPU is utime + stime of the sim over the window (/proc/PID/stat), in % of one core; wake-ups are
voluntary context switches per second (/proc/PID/status; the sim is one thread). The scale benchmark
(bench/scale/run.py) runs N = 20 devices on 2 cores.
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
from stack import (Processes, find_sim, free_port, sim_address, sim_addresses, start_gateway,  # noqa: E402
                   start_sim)  # (bench/webapp/stack.py)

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


# A raw host on each address given: identify, then read. After argv[1] s it counts the state reports
# each device sends for argv[2] s, then prints "reports/s min MIN max MAX".
READ_ALL = """
import selectors, socket, sys, time
from rehap_gateway.protocol.codec import decode_frame, encode_message_frame
from rehap_gateway.protocol.frame import FrameDecoder
from rehap_gateway.protocol.messages import IdentifyRequest, StateReport
warmup, window, addresses = float(sys.argv[1]), float(sys.argv[2]), sys.argv[3:]
selector = selectors.DefaultSelector()
for index, address in enumerate(addresses):
    host, port = address.rsplit(":", 1)
    s = socket.create_connection((host, int(port)), timeout=10)
    s.sendall(b"\\x7e" + encode_message_frame(0, IdentifyRequest(session_nonce=index + 1)))
    s.setblocking(False)
    selector.register(s, selectors.EVENT_READ, (index, FrameDecoder()))
print("connected", flush=True)
counts = [0] * len(addresses)
begin = time.monotonic() + warmup
while (now := time.monotonic()) < begin + window:
    for key, _ in selector.select(0.5):
        index, decoder = key.data
        frames = decoder.feed(key.fileobj.recv(65536))
        if now >= begin:
            counts[index] += sum(isinstance(decode_frame(f), StateReport) for f in frames)
print(f"reports/s min {min(counts) / window:.1f} max {max(counts) / window:.1f}", flush=True)
"""


def sim_counters(pid: int) -> tuple[int, int]:
    """(utime + stime in ticks, voluntary context switches) of ``pid``."""
    stat = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    fields = dict(line.split(":", 1) for line in Path(f"/proc/{pid}/status").read_text().splitlines() if ":" in line)
    return int(stat[11]) + int(stat[12]), int(fields["voluntary_ctxt_switches"])


def measure(pid: int | list[int], window_s: float) -> tuple[float, float]:
    """(CPU % of one core, wake-ups per second) of ``pid`` (or the sum over several) over ``window_s``."""
    pids = pid if isinstance(pid, list) else [pid]

    def total() -> tuple[int, int]:
        counters = [sim_counters(p) for p in pids]
        return sum(c for c, _ in counters), sum(w for _, w in counters)

    (cpu0, wake0), t0 = total(), time.monotonic()
    time.sleep(window_s)
    (cpu1, wake1), t1 = total(), time.monotonic()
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


def run_fleet(binary: str, devices: int, one_process: bool, args: argparse.Namespace, workdir: Path) -> str:
    """One layout of ``devices`` devices (one process serving all, or one process each): device 1 with a
    gateway, the others with raw hosts reading; the sims' CPU and wake-ups summed."""
    with Processes(workdir) as procs:
        if one_process:
            sims = [start_sim(procs, "sim-fleet", binary, devices=devices)]
            addresses = sim_addresses(sims[0], devices)
        else:
            sims = [start_sim(procs, f"sim-fleet-{i + 1:02d}", binary) for i in range(devices)]
            addresses = [sim_address(sim) for sim in sims]
        start_gateway(procs, DEVICE, addresses[0], ["--listen", f"tcp/127.0.0.1:{free_port()}"])
        readers = procs.spawn("client", "raw-hosts", [sys.executable, "-c", READ_ALL, str(args.warmup_s),
                                                      str(args.window_s), *addresses[1:]])
        if readers.first_line(60) != "connected":
            raise RuntimeError(f"the raw hosts did not connect; see {readers.log}")
        for sim in sims:
            wait_for_log(sim, "client connected", 30)
        time.sleep(args.warmup_s)
        cpu, wakes = measure([sim.proc.pid for sim in sims], args.window_s)
        readers.proc.wait(60)
        said = readers.log.read_text(errors="replace").splitlines()
        for child in procs.children:
            if child.kind != "client" and child.proc.poll() is not None:
                raise RuntimeError(f"{child.name} stopped (exit {child.proc.returncode}); see {child.log}")
    layout = f"1 process x {devices} devices" if one_process else f"{devices} processes x 1 device"
    return f"  {layout:28s} {cpu:6.2f} % {wakes:8.0f} /s   (raw hosts' {said[-1] if len(said) > 1 else '?'})"


def in_workdir(run):
    """``run(workdir)`` in a temporary directory; on failure the log the error names is shown before it goes."""
    with tempfile.TemporaryDirectory(prefix="sim-cost-") as tmp:
        try:
            return run(Path(tmp))
        except RuntimeError as error:
            log = Path(str(error).rsplit("see ", 1)[-1])
            raise SystemExit(f"{error}\n{log.read_text(errors='replace')[-3000:] if log.is_file() else ''}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sim", action="append", help="a rehap-sim binary (repeatable; default $REHAP_SIM or build/)")
    parser.add_argument("--warmup-s", type=float, default=3.0)
    parser.add_argument("--window-s", type=float, default=10.0)
    parser.add_argument("--round-trips", type=int, default=300)
    parser.add_argument("--fleet", type=int, metavar="N",
                        help="compare 1 rehap-sim --devices N with N one-device processes (the first --sim)")
    args = parser.parse_args()
    binaries = args.sim or [find_sim()]
    print(f"rehap-sim cost, {args.window_s:g} s windows, {os.cpu_count()} CPUs, load {os.getloadavg()[0]:.2f} at start")
    if args.fleet:
        print(f"\n{binaries[0]}: {args.fleet} devices, device 1 with a gateway, the others raw hosts reading")
        print(f"  {'layout':28s} {'CPU core':>8s} {'wake-ups':>10s}  (summed over the sim processes)")
        for one_process in (True, False):
            print(in_workdir(lambda workdir: run_fleet(binaries[0], args.fleet, one_process, args, workdir)), flush=True)
        print(f"\nload {os.getloadavg()[0]:.2f} at the end")
        return 0
    for binary in binaries:
        rows = in_workdir(lambda workdir: run_binary(binary, args, workdir))
        print(f"\n{binary}")
        print(f"  {'situation':28s} {'CPU core':>8s} {'wake-ups':>10s}")
        for what, figures in rows.items():
            print(f"  {what:28s} {figures}")
    print(f"\nload {os.getloadavg()[0]:.2f} at the end")
    return 0


if __name__ == "__main__":
    sys.exit(main())
