"""Benchmark: `rehap routine check` on a 10,000-line routine (goal < 0.2 s).

Prints the in-process processing time (decode + parse + validate + compile,
best and median of several runs) and the wall time of the real command,
interpreter start included. Run: make bench  (or .venv/bin/python bench/routine_check.py)
"""

from __future__ import annotations

import random
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from rehap_routines import check

LINES = 10_000
RUNS = 7


def make_routine(lines: int, seed: int = 7) -> str:
    """A realistic mix: t moves (both / one link), a/b moves, waits, comments, repeats."""
    rng = random.Random(seed)

    def step(angle: int, top: int) -> int:  # small moves, so the speed limits hold
        return min(top, max(0, angle + rng.randint(-20, 20)))

    out = ["; benchmark routine"]
    femur = tibia = 0
    while len(out) < lines:
        kind = rng.random()
        if kind < 0.5:
            femur, tibia = step(femur, 90), step(tibia, 120)
            out.append(f"t6a{femur}b{tibia}  ; both")
        elif kind < 0.65:
            tibia = step(tibia, 120)
            out.append(f"t6.5b{tibia}")
        elif kind < 0.75:
            femur = step(femur, 90)
            out.append(f"a{femur}")
        elif kind < 0.9:
            out.append(f"d{rng.randint(1, 4) / 4:g}")
        elif len(out) < lines - 4:
            out += [f"repeat {rng.randint(2, 3)}", f"  t6a{step(femur, 90)}", f"  t6a{femur}", "end"]
    return "\n".join(out) + "\n"


def main() -> None:
    text = make_routine(LINES)
    data = text.encode()
    line_count = text.count("\n")
    timings = []
    for _ in range(RUNS):
        begin = time.perf_counter()
        compiled = check(data, "bench.rehap")
        timings.append(time.perf_counter() - begin)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "bench.rehap"
        path.write_bytes(data)
        rehap = shutil.which("rehap", path=str(Path(sys.executable).parent))
        walls = []
        for _ in range(3):
            begin = time.perf_counter()
            subprocess.run([rehap, "routine", "check", "-q", str(path)], check=True)
            walls.append(time.perf_counter() - begin)
    print(f"routine: {line_count} lines, {len(compiled.segments)} segments, {compiled.duration_s / 3600:.1f} h")
    print(f"processing (decode+parse+compile): best {min(timings) * 1000:.1f} ms, median {statistics.median(timings) * 1000:.1f} ms over {RUNS} runs")
    print(f"rehap routine check (whole command, interpreter start included): median {statistics.median(walls) * 1000:.0f} ms")
    verdict = "PASS" if statistics.median(timings) < 0.2 else "FAIL"
    print(f"goal: processing < 200 ms -> {verdict}")


if __name__ == "__main__":
    main()
