"""CPU and memory of the benchmark's processes, from /proc, grouped by kind (sim, gateway, router, webapp).

``mark()`` at the start and at the end of the measured window; ``sample()`` in between (RSS, the
load average). CPU is user + system time of every thread of the process over the window, in % of
one core; RSS is the resident set at the end of the window, peak the largest sampled; threads
(OS threads, Zenoh's included) at the end of the window.
"""

from __future__ import annotations

import os
import statistics
from dataclasses import dataclass, field

TICKS = os.sysconf("SC_CLK_TCK")
KINDS = ("sim", "gateway", "router", "webapp")


def cpu_ticks(pid: int | str) -> int:
    fields = open(f"/proc/{pid}/stat").read().rsplit(")", 1)[1].split()
    return int(fields[11]) + int(fields[12])  # utime, stime (fields 14 and 15 of stat(5))


def status(pid: int | str) -> tuple[int, int]:
    """(VmRSS in KiB, threads) from /proc/PID/status."""
    fields = dict(line.split(":", 1) for line in open(f"/proc/{pid}/status") if ":" in line)
    return int(fields.get("VmRSS", "0 kB").split()[0]), int(fields["Threads"])


def machine_ticks() -> tuple[int, int]:
    """(busy, total) jiffies of all cores: everything on the machine, not only ours."""
    values = [int(v) for v in open("/proc/stat").readline().split()[1:]]
    idle = values[3] + values[4]  # idle, iowait
    return sum(values) - idle, sum(values)


@dataclass
class ProcSampler:
    children: list  # stack.Child: kind, name, proc
    marks: list[tuple[float, dict[str, int], tuple[int, int]]] = field(default_factory=list)
    rss: dict[str, int] = field(default_factory=dict)  # name -> at the last sample
    threads: dict[str, int] = field(default_factory=dict)  # name -> at the last sample
    peak: dict[str, int] = field(default_factory=dict)
    load: list[float] = field(default_factory=list)

    def _pids(self) -> dict[str, tuple[str, int | str]]:
        return {**{c.name: (c.kind, c.proc.pid) for c in self.children}, "bench": ("bench (load)", "self")}

    def mark(self) -> None:
        self.sample()
        ticks = {name: cpu_ticks(pid) for name, (_, pid) in self._pids().items()}
        self.marks.append((os.times().elapsed, ticks, machine_ticks()))

    def sample(self) -> None:
        for name, (_, pid) in self._pids().items():
            self.rss[name], self.threads[name] = status(pid)
            self.peak[name] = max(self.peak.get(name, 0), self.rss[name])
        self.load.append(os.getloadavg()[0])

    def table(self) -> list[str]:
        (t0, start, m0), (t1, end, m1) = self.marks[0], self.marks[-1]
        seconds = t1 - t0
        kinds: dict[str, list[str]] = {}
        for name, (kind, _) in self._pids().items():
            kinds.setdefault(kind, []).append(name)
        lines = [f"  {'kind':14s} {'n':>3s} {'CPU % core':>11s} {'per proc':>9s} {'RSS MiB':>9s} {'per proc':>9s} "
                 f"{'peak MiB':>9s} {'threads':>8s}"]
        total_cpu = total_rss = total_peak = 0.0
        for kind in (*KINDS, "bench (load)"):
            names = kinds.get(kind, [])
            if not names:
                continue
            cpu = [100 * (end[n] - start[n]) / TICKS / seconds for n in names]
            rss = [self.rss[n] / 1024 for n in names]
            peak = sum(self.peak[n] for n in names) / 1024
            threads = sum(self.threads[n] for n in names)
            lines.append(f"  {kind:14s} {len(names):3d} {sum(cpu):11.1f} {statistics.mean(cpu):9.2f} {sum(rss):9.1f} "
                         f"{statistics.mean(rss):9.1f} {peak:9.1f} {threads:8d}")
            if kind in KINDS:
                total_cpu, total_rss, total_peak = total_cpu + sum(cpu), total_rss + sum(rss), total_peak + peak
        lines.append(f"  {'Rehap total':14s} {'':3s} {total_cpu:11.1f} {'':9s} {total_rss:9.1f} {'':9s} {total_peak:9.1f}"
                     "   (sim + gateway + router + webapp)")
        busy = 100 * os.cpu_count() * (m1[0] - m0[0]) / max(1, m1[1] - m0[1])
        lines.append(f"  machine: {busy:.0f} % of a core busy over the window (of {100 * os.cpu_count()} %, every "
                     f"process on the host); load average (1 min) min {min(self.load):.1f}, "
                     f"mean {statistics.mean(self.load):.1f}, max {max(self.load):.1f}")
        return lines
