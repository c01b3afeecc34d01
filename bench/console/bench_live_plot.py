"""The console's main thread during a run's live plot at 20 Hz.

Starts the real stack (rehap-sim + gateway + webapp on 127.0.0.1, as the
browser tests do: tests/console/console_harness.py), signs in with Debian's
chromium, runs a routine of about 15 s with the "paper" controller from the
editor page, and reports what the page's main thread went through while the
live plot drew: the longest task (PerformanceObserver "longtask": any task
over 50 ms is one), the largest gap between animation frames, how many
states arrived and how many redraws they cost. Goal: no task over 50 ms.

    make bench        # or: tools/loopback-only .venv/bin/python bench/console/bench_live_plot.py
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]
sys.path[:0] = [str(ROOT / "tests/console"), str(ROOT / "tests")]  # the harness, and the shared tests/support

import console_harness as harness  # noqa: E402  (the browser tests' stack and helpers)

ROUTINE = "; bench: 15 s of small slow moves\nrepeat 3\n  t2a2b3\n  d0.5\n  t2a0.5b0.5\n  d0.5\nend\n"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--size", choices=sorted(harness.SIZES), default="desktop")
    parser.add_argument("--json", action="store_true", help="print the figures as JSON")
    args = parser.parse_args()
    chromium = harness.chromium_path()
    if chromium is None or harness.webapp_fixtures.find_sim() is None or not harness.BUNDLE.is_file():
        print("bench/console: needs chromium, a built rehap-sim and the console bundle (make device console)")
        return 0
    from playwright.sync_api import sync_playwright

    console = harness.Console(Path(tempfile.mkdtemp(prefix="bench-console-")))
    try:
        with sync_playwright() as p:
            browser = p.chromium.launch(executable_path=chromium, headless=True,
                                        args=["--no-sandbox", "--disable-gpu", "--disable-dev-shm-usage"])
            page = harness.new_page(browser, console, args.size)
            page.goto(console.url + "/#/editor")
            page.wait_for_selector(".cm-content")
            page.select_option("#patient-select", str(console.patient_id))
            page.fill("#routine-name", f"bench {time.time():.0f}")
            page.evaluate("text => { const v = window.__rehapEditor; v.dispatch({changes: {from: 0, to: v.state.doc.length, insert: text}}); }",
                          ROUTINE)
            page.wait_for_selector("#editor-status:has-text('no errors')")
            page.click("#save-routine")
            page.wait_for_selector("#editor-status:has-text('version 1')")
            page.select_option("#run-controller", "paper")
            page.fill("#run-sensitivity", "0")
            page.evaluate("window.__rehapPerf.reset()")
            started = time.monotonic()
            page.click("#run-start")
            page.wait_for_selector("#run-state[data-state='completed']", timeout=90_000)
            elapsed = time.monotonic() - started
            perf = page.evaluate("({...window.__rehapPerf})")
            browser.close()
    finally:
        console.close()
    tasks = [t["duration"] for t in perf["longTasks"]]
    figures = {"run_s": round(elapsed, 1), "live_states": perf["liveStates"],
               "states_per_s": round(perf["liveStates"] / elapsed, 1), "plot_draws": perf["plotDraws"],
               "long_tasks": len(tasks), "longest_task_ms": round(max(tasks, default=0.0), 1),
               "max_frame_gap_ms": round(perf["maxFrameGapMs"], 1), "goal_ms": 50,
               "plot_draw_ms_max": round(perf["plotDrawMsMax"], 1),
               "plot_draw_ms_mean": round(perf["plotDrawMsTotal"] / max(1, perf["plotDraws"]), 2),
               "load_average_1min": round(os.getloadavg()[0], 1)}
    if args.json:
        print(json.dumps(figures))
    else:
        print(f"  run {figures['run_s']} s at {args.size}: {figures['live_states']} states ({figures['states_per_s']}/s), "
              f"{figures['plot_draws']} redraws")
        print(f"  long tasks (> 50 ms): {figures['long_tasks']}; longest {figures['longest_task_ms']} ms; "
              f"largest gap between frames {figures['max_frame_gap_ms']} ms (goal: no task > 50 ms)")
        print(f"  the plot's own redraws: longest {figures['plot_draw_ms_max']} ms, mean {figures['plot_draw_ms_mean']} ms; "
              f"machine load average {figures['load_average_1min']} on {os.cpu_count()} cores (a task waiting for a core is "
              "counted as long too)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
