"""Does a 100 Hz publication reach a subscriber with Zenoh's QoS on and off?

A router session (the gateway's config, with ``transport/unicast/qos`` on
or off) puts a 600-byte payload every 10 ms from a plain thread, reliable,
congestion drop, like the gateway's state publisher; a client in another
process joins while the puts already run (as a monitor joins a gateway)
and counts what arrives per second. Prints, for the window, how many
arrived of how many were put and the seconds in which fewer than 95 of 100
did, plus the publishing process's CPU per put (all its threads). Why it
exists: a measurement that did not check delivery made QoS off look about
100 us per put cheaper (no wake-up of Zenoh's tx thread); with delivery
checked it is not (bench/gateway/README.md). Loopback only, scouting off.

    .venv/bin/python bench/gateway/qos_delivery.py {on,off} [--express] [--seconds 30]
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_zenoh import _free_port, stop_processes  # noqa: E402

_KEY = "rehap/qos-bench/state"


def count(port: int, seconds: float) -> None:
    """The subscriber: per-second arrival counts as one line of text."""
    from rehap_gateway.api.client import open_session
    from rehap_gateway.api.zenoh_config import ZenohSettings

    session = open_session(ZenohSettings.for_client([f"tcp/127.0.0.1:{port}"]), connect_timeout_s=20)
    counts: dict[int, int] = {}
    t0 = time.monotonic()

    def on_sample(_sample) -> None:
        second = int(time.monotonic() - t0)
        counts[second] = counts.get(second, 0) + 1

    subscriber = session.declare_subscriber(_KEY, on_sample)
    print("ready", flush=True)
    time.sleep(seconds + 1.0)
    subscriber.undeclare()
    session.close()
    print(" ".join(f"{k}:{v}" for k, v in sorted(counts.items())), flush=True)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("qos", choices=("on", "off", "count"))
    parser.add_argument("--express", action="store_true")
    parser.add_argument("--seconds", type=float, default=30.0)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.qos == "count":
        count(args.port, args.seconds)
        return 0
    import zenoh

    from rehap_gateway.api.zenoh_config import ZenohSettings, build_config

    port = _free_port()
    # the subscriber first: nothing is forked once this process has a session
    subscriber = subprocess.Popen([sys.executable, __file__, "count", "--port", str(port), "--seconds", str(args.seconds)],
                                  stdout=subprocess.PIPE, text=True)
    config = build_config(ZenohSettings.for_gateway(listen=[f"tcp/127.0.0.1:{port}"]))
    config.insert_json5("transport/unicast/qos/enabled", "true" if args.qos == "on" else "false")
    session = zenoh.open(config)
    try:
        publisher = session.declare_publisher(_KEY, reliability=zenoh.Reliability.RELIABLE, express=args.express,
                                              congestion_control=zenoh.CongestionControl.DROP)
        ready = threading.Event()  # the subscriber joins while the puts already run, as at a gateway
        threading.Thread(target=lambda: subscriber.stdout.readline().strip() == "ready" and ready.set(),
                         daemon=True).start()
        payload = b"x" * 600
        start, n, put_from = time.monotonic(), 0, None
        while put_from is None or n - put_from < args.seconds * 100:
            n += 1
            delay = start + n * 0.01 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            publisher.put(payload)
            if put_from is None and ready.is_set():
                put_from, cpu0 = n, time.process_time()
            if put_from is None and n > 3000:
                raise SystemExit("the subscriber did not start")
        cpu = time.process_time() - cpu0
        n -= put_from
        line = subscriber.stdout.readline()
        subscriber.wait(30)
        publisher.undeclare()
    finally:
        session.close()
        stop_processes([subscriber])
    counts = {int(k): int(v) for k, v in (item.split(":") for item in line.split())}
    whole = range(1, int(args.seconds) - 1)  # whole seconds inside the window
    short = {s: counts.get(s, 0) for s in whole if counts.get(s, 0) < 95}
    print(f"QoS {args.qos}, express {'on' if args.express else 'off'}: {sum(counts.values())} of {n} puts arrived; "
          f"{len(short)} of {len(whole)} whole seconds short (< 95)"
          + (f", e.g. {dict(list(short.items())[:6])}" if short else "")
          + f"; publisher CPU {cpu / n * 1e6:.0f} us per put, load {Path('/proc/loadavg').read_text().split()[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
