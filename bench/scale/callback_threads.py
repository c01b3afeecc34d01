"""What many Zenoh subscriptions cost a Python process that also runs an event loop (the webapp's case).

The webapp subscribes to each device's state, event and job keys twice (the live hub and the
recorder's follow()): 6 subscribers per device, each with a Python callback, which zenoh-python runs
on a thread of its own by default (``Callback(..., indirect=True)``). This benchmark puts N devices'
worth of traffic (state at 100 Hz, job at 10 Hz per device) through a router into one subscriber
process and measures, for each way of subscribing:

- the subscriber process's CPU (% of one core) and its threads;
- how late an asyncio ``sleep(0.01)`` wakes on its event loop (p50 / p99 / max), i.e. what a
  request or a WebSocket send waits for.

Ways: ``per-key`` (today: 6 subscribers per device, indirect callbacks), ``per-key-direct`` (the same
with ``indirect=False``: the callback runs on Zenoh's own thread), ``wildcard`` (3 subscribers in all,
``rehap/*/state`` etc., indirect).

    .venv/bin/python bench/scale/callback_threads.py [--devices 20] [--seconds 15]
"""

from __future__ import annotations

import argparse
import json
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "webapp"))
from stack import Processes, free_port, start_router  # noqa: E402

# N devices' publications from one process: state 100 Hz (≈ 600 B), job 10 Hz, as a gateway sends them.
PUBLISHER = """
import json, sys, time, zenoh
from rehap_gateway.api.zenoh_config import ZenohSettings, build_config
endpoint, devices = sys.argv[1], int(sys.argv[2])
with zenoh.open(build_config(ZenohSettings(mode="client", connect=[endpoint]))) as session:
    drop = zenoh.CongestionControl.DROP
    state = [session.declare_publisher(f"rehap/sim{i:02d}/state", congestion_control=drop) for i in range(devices)]
    job = [session.declare_publisher(f"rehap/sim{i:02d}/job", congestion_control=drop) for i in range(devices)]
    payload = json.dumps({"topic": "state", "pad": "x" * 560}).encode()
    progress = json.dumps({"topic": "job", "pad": "y" * 150}).encode()
    tick, n = time.monotonic(), 0
    while True:
        tick += 0.01
        time.sleep(max(0.0, tick - time.monotonic()))
        for p in state:
            p.put(payload)
        if n % 10 == 0:
            for p in job:
                p.put(progress)
        n += 1
"""

# The subscriber: subscribes one way, then measures its event loop's lateness and its own CPU.
SUBSCRIBER = """
import asyncio, json, os, sys, time, zenoh
from rehap_gateway.api.zenoh_config import ZenohSettings, build_config
endpoint, devices, way, seconds = sys.argv[1], int(sys.argv[2]), sys.argv[3], float(sys.argv[4])
received = [0]
def on_sample(sample):
    json.loads(sample.payload.to_bytes())  # what parse_record starts with
    received[0] += 1
def handler():
    return zenoh.handlers.Callback(on_sample, indirect=(way != "per-key-direct"))
def cpu():
    fields = open("/proc/self/stat").read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
async def lateness():
    late = []
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        t0 = time.monotonic()
        await asyncio.sleep(0.01)
        late.append((time.monotonic() - t0 - 0.01) * 1000)
    return sorted(late)
with zenoh.open(build_config(ZenohSettings(mode="client", connect=[endpoint]))) as session:
    subs = []
    topics = ("state", "event", "job")
    if way == "wildcard":
        subs += [session.declare_subscriber(f"rehap/*/{t}", handler()) for t in topics]
    else:
        subs += [session.declare_subscriber(f"rehap/sim{i:02d}/{t}", handler())
                 for i in range(devices) for t in topics for _copy in (0, 1)]
    time.sleep(2.0)
    received[0], c0, t0 = 0, cpu(), time.monotonic()
    late = asyncio.run(lateness())
    wall = time.monotonic() - t0
    threads = int(dict(l.split(":", 1) for l in open("/proc/self/status"))["Threads"])
    pick = lambda p: late[min(len(late) - 1, int(p / 100 * len(late)))]
    print(json.dumps({"way": way, "subscribers": len(subs), "threads": threads, "cpu": 100 * (cpu() - c0) / wall,
                      "rate": received[0] / wall, "p50": pick(50), "p99": pick(99), "max": late[-1]}), flush=True)
"""


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--devices", type=int, default=20)
    parser.add_argument("--seconds", type=float, default=15.0)
    args = parser.parse_args()
    workdir = Path(tempfile.mkdtemp(prefix="rehap-bench-callbacks-"))
    endpoint = f"tcp/127.0.0.1:{free_port()}"
    rows = []
    with Processes(workdir) as procs:
        if start_router(procs, endpoint).first_line(60) != "ready":
            raise SystemExit(f"the router did not start; see {workdir}")
        procs.spawn("publisher", "publisher", [sys.executable, "-c", PUBLISHER, endpoint, str(args.devices)])
        for way in ("per-key", "per-key-direct", "wildcard"):
            sub = procs.spawn("subscriber", f"subscriber-{way}",
                              [sys.executable, "-c", SUBSCRIBER, endpoint, str(args.devices), way, str(args.seconds)])
            sub.proc.wait(args.seconds + 120)
            said = [line for line in sub.log.read_text().splitlines() if line.startswith("{")]
            if not said:
                raise SystemExit(f"the {way} subscriber said nothing; see {sub.log}")
            rows.append(said[-1])
    print(f"{args.devices} devices' traffic (state 100 Hz + job 10 Hz each) into one subscriber process, "
          f"{args.seconds:g} s per way")
    print(f"  {'way':16s} {'subscribers':>11s} {'threads':>7s} {'CPU % core':>10s} {'msgs/s':>7s} "
          f"{'loop late p50':>13s} {'p99':>7s} {'max':>7s}")
    for row in map(json.loads, rows):
        print(f"  {row['way']:16s} {row['subscribers']:11d} {row['threads']:7d} {row['cpu']:10.1f} {row['rate']:7.0f} "
              f"{row['p50']:10.2f} ms {row['p99']:5.1f} ms {row['max']:5.1f} ms")


if __name__ == "__main__":
    main()
