"""Profile the real gateway's per-report path against rehap-sim.

rehap-sim (``--tcp``, 100 Hz state reports) → the real ``GatewayService``
(serial read, frame decode, sender bookkeeping, decode, DeviceControl, the
job runner's and the service's listeners, ``State``) → ``GatewayServer``
(Recorder stamp + JSON + SQLite batch, Zenoh put) with a Zenoh subscriber
in another process. Everything on 127.0.0.1, scouting off.

Prints the gateway process's CPU time per report (µs; ``time.process_time``
over the window ÷ reports: every thread of the process — the link reader,
Zenoh's, the recorder's flusher — so it is the whole cost, and it does not
depend on the machine's load the way wall-clock latency does) and, with
``--profile``, the top functions of the event-loop thread by cumulative time
(cProfile; it slows what it measures, so read it for proportions).

    .venv/bin/python bench/gateway/profile_report_path.py [--seconds 10] [--profile] [--job]
"""

from __future__ import annotations

import argparse
import asyncio
import cProfile
import io
import os
import pstats
import select
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
BENCH = Path(__file__).resolve().parent / "bench_zenoh.py"
sys.path.insert(0, str(BENCH.parent))
from bench_zenoh import _free_port, stop_processes  # noqa: E402


def thread_cpu_s() -> dict[str, float]:
    """CPU seconds of every thread of this process, by name (Python's names
    where it knows the thread, the kernel's otherwise; same names summed)."""
    import threading

    names = {t.native_id: t.name for t in threading.enumerate()}
    ticks = os.sysconf("SC_CLK_TCK")
    out: dict[str, float] = {}
    for task in Path("/proc/self/task").iterdir():
        try:
            stat = (task / "stat").read_text()
        except OSError:
            continue
        comm = stat[stat.index("(") + 1:stat.rindex(")")]
        fields = stat.rsplit(")", 1)[1].split()
        name = names.get(int(task.name), comm)
        name = name.split(" ")[0] if name.startswith("rehap-") else name
        out[name] = out.get(name, 0.0) + (int(fields[11]) + int(fields[12])) / ticks
    return out


def start_sim(binary: str) -> tuple[subprocess.Popen, str]:
    proc = subprocess.Popen([binary, "--tcp", "127.0.0.1:0"], stdout=subprocess.PIPE, stderr=subprocess.DEVNULL)
    ready, _, _ = select.select([proc.stdout], [], [], 5)
    if not ready:
        proc.kill()
        raise SystemExit("rehap-sim printed no address")
    kind, address = proc.stdout.readline().decode().split()
    return proc, f"socket://{address}"


async def measure(url: str, zenoh_port: int, seconds: float, warmup_s: float, profile: bool, job: bool,
                  db: str) -> dict:
    from rehap_gateway.api.models import StartJob
    from rehap_gateway.api.server import serve
    from rehap_gateway.api.zenoh_config import ZenohSettings
    from rehap_gateway.service import GatewayService
    from rehap_routines import DEFAULT_LIMITS

    from rehap_gateway import link as link_module

    # CPU inside the per-chunk read path (decode, listeners, record, publish;
    # on the link's reader thread, or on the loop for what goes there) vs.
    # the rest (waiting, loop turns, timers, the poll loop, supervision).
    in_path = [0.0]
    original = link_module.DeviceLink._on_data

    def timed(self, data):
        t0 = time.thread_time()
        try:
            return original(self, data)
        finally:
            in_path[0] += time.thread_time() - t0

    link_module.DeviceLink._on_data = timed
    # And inside it, the protocol's receive path: frame decode + message decode.
    in_decode = [0.0]

    def timed_decode(function):
        def wrapper(*args):
            t0 = time.thread_time()
            try:
                return function(*args)
            finally:
                in_decode[0] += time.thread_time() - t0
        return wrapper

    link_module.decode_frame = timed_decode(link_module.decode_frame)
    link_module.FrameDecoder.feed = timed_decode(link_module.FrameDecoder.feed)
    service = GatewayService(url, device_id="bench")
    reports = [0]
    count = lambda report: reports.__setitem__(0, reports[0] + 1)  # noqa: E731
    service.control.on_report(count, off_loop=count)  # (without off_loop every report would go through the loop)
    settings = ZenohSettings.for_gateway(listen=[f"tcp/127.0.0.1:{zenoh_port}"])
    async with serve(service, "bench", settings=settings, db_path=db) as server:
        put_s = [0.0]  # CPU of the calling thread inside Zenoh's put (a part of the read path)

        class _TimedPublisher:
            def __init__(self, publisher):
                self._publisher = publisher

            def put(self, payload):
                t0 = time.thread_time()
                try:
                    return self._publisher.put(payload)
                finally:
                    put_s[0] += time.thread_time() - t0

        server._publishers = {topic: _TimedPublisher(p) for topic, p in server._publishers.items()}
        await service.start()
        await service.connection.wait_connected(5)
        if job:  # a long slow job: the reports it takes on the loop, its progress and streaming are in the figure
            routine = "t20a10b10\nt20a0b0\n" * 3
            reply = await service.command(StartJob(routine=routine, limits=DEFAULT_LIMITS, controller="rehap",
                                                   resistance_sensitivity=0.0))
            if not reply.accepted:
                raise SystemExit(f"job refused: {reply.reason}")
        await asyncio.sleep(warmup_s)
        profiler = cProfile.Profile() if profile else None
        r0, cpu0, wall0, pub0 = reports[0], time.process_time(), time.monotonic(), server.published
        load0 = os.getloadavg()
        threads0 = thread_cpu_s()
        path0, put0, decode0 = in_path[0], put_s[0], in_decode[0]
        if profiler:
            profiler.enable()
        await asyncio.sleep(seconds)
        if profiler:
            profiler.disable()
        r1, cpu1, wall1, pub1 = reports[0], time.process_time(), time.monotonic(), server.published
        threads1 = thread_cpu_s()
        path1, put1, decode1 = in_path[0], put_s[0], in_decode[0]
        load1 = os.getloadavg()
        ran = service.runner.job
        job_state = None if ran is None else f"{ran.state.value} at {ran.progress:.0%}" + (f" ({ran.reason})" if ran.reason else "")
        await service.stop()
    n = r1 - r0
    result = {
        "reports": n, "window_s": wall1 - wall0, "rate_hz": n / (wall1 - wall0), "published": pub1 - pub0,
        "cpu_us_per_report": (cpu1 - cpu0) / max(1, n) * 1e6,
        "cpu_percent_of_core": 100 * (cpu1 - cpu0) / (wall1 - wall0),
        "read_path_us_per_report": (path1 - path0) / max(1, n) * 1e6,
        "put_us_per_report": (put1 - put0) / max(1, n) * 1e6,
        "decode_us_per_report": (decode1 - decode0) / max(1, n) * 1e6,
        "loadavg_1m": (load0[0] + load1[0]) / 2, "job_state_at_end": job_state,
        "threads_us_per_report": {name: (threads1[name] - threads0.get(name, 0.0)) / max(1, n) * 1e6
                                  for name in threads1 if threads1[name] - threads0.get(name, 0.0) > 0},
    }
    if profiler:
        out = io.StringIO()
        stats = pstats.Stats(profiler, stream=out)
        stats.sort_stats("cumulative").print_stats(35)
        stats.sort_stats("tottime").print_stats(25)
        result["profile"] = out.getvalue()
    return result


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sim", default=os.environ.get("REHAP_SIM", str(ROOT / "build/device/rehap-sim")))
    parser.add_argument("--seconds", type=float, default=10.0)
    parser.add_argument("--warmup-s", type=float, default=1.5)
    parser.add_argument("--profile", action="store_true", help="cProfile the event-loop thread over the window")
    parser.add_argument("--job", action="store_true", help="run a job during the window (runner's per-report path)")
    args = parser.parse_args()
    zenoh_port = _free_port()
    sim, url = start_sim(args.sim)
    # The subscriber first: nothing is forked once this process has a Zenoh session.
    subscriber = subprocess.Popen([sys.executable, str(BENCH), "--role", "subscriber", "--zenoh-port", str(zenoh_port),
                                   "--warmup-s", str(args.warmup_s + 1.0), "--duration-s", str(args.seconds)],
                                  stdout=subprocess.PIPE, text=True)
    try:
        with tempfile.TemporaryDirectory() as tmp:
            result = asyncio.run(measure(url, zenoh_port, args.seconds, args.warmup_s + 1.0, args.profile, args.job,
                                         str(Path(tmp) / "profile.db")))
        subscriber.wait(20)
    finally:
        stop_processes((subscriber, sim))
    if "profile" in result:
        print(result.pop("profile"))
    print(f"reports {result['reports']} in {result['window_s']:.1f} s ({result['rate_hz']:.1f} Hz), "
          f"published {result['published']}, job {result['job_state_at_end']}")
    print(f"gateway CPU per report: {result['cpu_us_per_report']:.0f} us (all threads)   "
          f"= {result['cpu_percent_of_core']:.2f} % of one core   goal <= 5 %")
    print(f"  of which the read path (serial bytes -> decode -> listeners -> record -> put; reader thread or loop): "
          f"{result['read_path_us_per_report']:.0f} us, Zenoh's put in it {result['put_us_per_report']:.0f} us, "
          f"frame + message decode in it {result['decode_us_per_report']:.0f} us")
    by_thread = sorted(result["threads_us_per_report"].items(), key=lambda kv: -kv[1])
    print("  by thread (us per report, 10 ms clock ticks): " + ", ".join(f"{k} {v:.0f}" for k, v in by_thread))
    print(f"machine: {os.cpu_count()} CPUs, load average (1 min) {result['loadavg_1m']:.2f} while measuring"
          + ("   (profiled: slower than unprofiled)" if args.profile else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
