"""What one wake-up costs on this machine: a peer process writes 95 bytes
over loopback TCP every 10 ms (a state report's size and rate), and this
process receives them one of two ways — ``asyncio`` (``add_reader`` and a
loop turn per message) or ``thread`` (a thread blocked in ``recv``) —
optionally with one Zenoh put per message to a subscriber in another
process (``--zenoh``: a router session, express, congestion drop, like the
gateway's state publisher). Prints the process's CPU per message (all its
threads, from schedstat) and, per thread, CPU and voluntary wake-ups per
message. Loopback only, scouting off.

    .venv/bin/python bench/gateway/wakeup_cost.py {asyncio,thread} [--zenoh] [--seconds 10]

``timers`` compares the two ways an asyncio loop can sleep until a
deadline, at 100 wake-ups a second: a task waiting on an ``asyncio.Event``
under ``asyncio.timeout`` (the link's poll loop before fc42153) and a plain
``loop.call_later`` callback (after); CPU per wake-up.
"""

from __future__ import annotations

import argparse
import asyncio
import os
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from bench_zenoh import _free_port, stop_processes  # noqa: E402


def threads() -> dict[str, tuple[str, int, int]]:
    """tid -> (name, CPU ns, voluntary context switches)."""
    out = {}
    for tid in os.listdir("/proc/self/task"):
        try:
            base = f"/proc/self/task/{tid}"
            status = Path(f"{base}/status").read_text()
            voluntary = int(status.split("\nvoluntary_ctxt_switches:")[1].split()[0])
            out[tid] = (Path(f"{base}/comm").read_text().strip(), int(Path(f"{base}/schedstat").read_text().split()[0]),
                        voluntary)
        except (OSError, IndexError):
            pass
    return out


def peer(port: int) -> None:
    sock = socket.create_connection(("127.0.0.1", port))
    sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
    start, n = time.monotonic(), 0
    while True:
        n += 1
        delay = start + n * 0.01 - time.monotonic()
        if delay > 0:
            time.sleep(delay)
        try:
            sock.sendall(b"x" * 95)
        except OSError:
            return


def timers(seconds: float) -> None:
    wakes = max(10, int(seconds * 100))

    async def task_with_timeout() -> None:
        event = asyncio.Event()
        for _ in range(wakes):
            event.clear()
            try:
                async with asyncio.timeout(0.01):
                    await event.wait()
            except TimeoutError:
                pass

    async def call_later() -> None:
        loop = asyncio.get_running_loop()
        done, count = loop.create_future(), [0]

        def step() -> None:
            count[0] += 1
            if count[0] >= wakes:
                done.set_result(None)
            else:
                loop.call_later(0.01, step)

        loop.call_later(0.01, step)
        await done

    for name, run in (("task + Event + asyncio.timeout", task_with_timeout), ("loop.call_later callback", call_later)) * 2:
        cpu0 = time.process_time()
        asyncio.run(run())
        print(f"{name:32s} {(time.process_time() - cpu0) / wakes * 1e6:6.1f} us CPU per wake-up "
              f"({wakes} wake-ups), load {os.getloadavg()[0]:.2f}")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("mode", choices=("asyncio", "thread", "timers", "peer"))
    parser.add_argument("--zenoh", action="store_true")
    parser.add_argument("--zenoh-set", action="append", default=[], metavar="KEY=JSON5",
                        help="a Zenoh config setting of the publishing session (repeatable), e.g. "
                             "transport/link/tx/queue/batching/time_limit=0")
    parser.add_argument("--no-express", action="store_true", help="publish without express (the gateway's way)")
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--port", type=int, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.mode == "peer":
        peer(args.port)
        return 0
    if args.mode == "timers":
        timers(args.seconds)
        return 0
    server = socket.socket()
    server.bind(("127.0.0.1", 0))
    server.listen(1)
    procs = []
    zenoh_port = _free_port()
    if args.zenoh:  # the subscriber first: nothing is forked once this process has a session
        procs.append(subprocess.Popen([sys.executable, str(Path(__file__).parent / "bench_zenoh.py"), "--role", "subscriber",
                                       "--zenoh-port", str(zenoh_port), "--warmup-s", "0",
                                       "--duration-s", str(args.seconds + 30)],
                                      stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL))
    procs.append(subprocess.Popen([sys.executable, __file__, "peer", "--port", str(server.getsockname()[1])]))
    conn, _ = server.accept()
    session = publisher = None
    put = lambda data: None  # noqa: E731
    if args.zenoh:
        import zenoh

        from rehap_gateway.api.zenoh_config import ZenohSettings, build_config

        config = build_config(ZenohSettings.for_gateway(listen=[f"tcp/127.0.0.1:{zenoh_port}"]))
        for setting in args.zenoh_set:
            key, _, value = setting.partition("=")
            config.insert_json5(key, value)
        session = zenoh.open(config)
        publisher = session.declare_publisher("rehap/bench/state", express=not args.no_express,
                                              congestion_control=zenoh.CongestionControl.DROP)
        put = publisher.put
        time.sleep(2)
    count = [0]
    stopping = threading.Event()
    runner = None
    try:
        if args.mode == "asyncio":
            async def run() -> None:
                conn.setblocking(False)

                def readable() -> None:
                    data = conn.recv(4096)
                    count[0] += 1
                    if not stopping.is_set():
                        put(data)

                asyncio.get_running_loop().add_reader(conn.fileno(), readable)
                while not stopping.is_set():
                    await asyncio.sleep(0.2)

            runner = threading.Thread(target=asyncio.run, args=(run(),), name="asyncio", daemon=True)
        else:
            def read() -> None:
                while not stopping.is_set() and (data := conn.recv(4096)):
                    count[0] += 1
                    put(data)

            runner = threading.Thread(target=read, name="reader", daemon=True)
        runner.start()
        time.sleep(1.0)
        before, n0 = threads(), count[0]
        time.sleep(args.seconds)
        after, n = threads(), count[0] - n0
    finally:
        stopping.set()
        stop_processes(procs)
        if runner is not None:
            runner.join(5)
        if publisher is not None:
            publisher.undeclare()
        if session is not None:
            session.close()
    total = sum(ns - before[tid][1] for tid, (_, ns, _) in after.items() if tid in before)
    print(f"{args.mode}{' + zenoh put' if args.zenoh else ''}: {total / 1e3 / max(1, n):.1f} us CPU per message "
          f"({n} messages, {100 * total / 1e9 / args.seconds:.2f} % of a core), load {os.getloadavg()[0]:.2f}")
    for tid, (name, ns, voluntary) in sorted(after.items(), key=lambda kv: -kv[1][1]):
        if tid in before and ns - before[tid][1] > 1e6:
            print(f"  {name:12s} {(ns - before[tid][1]) / 1e3 / max(1, n):6.1f} us, "
                  f"{(voluntary - before[tid][2]) / max(1, n):.2f} wake-ups per message")
    return 0


if __name__ == "__main__":
    sys.exit(main())
