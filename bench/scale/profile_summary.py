"""Where a Rehap process's samples go, from py-spy's raw output (`py-spy record -f raw`).

Each sample (one stack of one thread) is put in the first part whose frame it contains (PARTS, in
order), else "other"; a sample whose innermost frame is a wait is "waiting" (py-spy counts a thread
as busy while it waits for the GIL, and a few waits slip through its idle filter).

    .venv/bin/python bench/scale/profile_summary.py web.raw [gateway.raw ...]
"""

from __future__ import annotations

import collections
import sys
from pathlib import Path

PARTS = [
    ("recorder: database writes", ("RunRecorder._writer",)),
    ("recorder: follow() take and parse", ("Follower._take", "parse_live")),
    ("recorder: follow() ordering and backfill", ("Follower._run",)),
    ("live push: /api/live sends", ("send_loop", "_fan_out", "LiveHub")),
    ("REST endpoints (threads)", ("_run_sync_endpoint", "run_endpoint_function", "WorkerThread.run")),
    ("HTTP/ASGI on the event loop", ("run_asgi", "RequestResponseCycle", "h11_impl", "websockets_sansio")),
    ("gateway: link reader and decode", ("SerialTransport", "DeviceLink", "decode_frame", "FrameDecoder")),
    ("gateway: recording", ("Recorder.", "recording.py", "_Transaction")),
    ("gateway: publish", ("GatewayServer.publish",)),
    ("asyncio loop", ("_run_once",)),
]
WAITS = ("Condition.wait", "EpollSelector.select", "sleep", "Queue.get", "select (")


def summarize(path: Path) -> list[str]:
    parts: collections.Counter[str] = collections.Counter()
    total = 0
    pending = ""  # a frame's text can hold a newline (py-spy prints it as is): such a stack spans lines
    for line in path.read_text().splitlines():
        stack, _, count = (pending + line).rpartition(" ")
        if not count.isdigit():
            pending += line + "\n"
            continue
        pending = ""
        n = int(count)
        total += n
        frames = stack.split(";")
        if any(wait in frames[-1] for wait in WAITS):
            parts["waiting"] += n
            continue
        if frames[-1].startswith("Thread.run "):  # a thread with no Python frame above: zenoh-python's callback threads
            parts["zenoh-python callback threads (in native code)"] += n
            continue
        part = next((name for name, marks in PARTS if any(m in f for f in frames for m in marks)), "other")
        parts[part] += n
    lines = [f"  {path.name}: {total} samples"]
    lines += [f"    {100 * n / max(1, total):5.1f} %  {name}" for name, n in parts.most_common()]
    return lines


if __name__ == "__main__":
    for name in sys.argv[1:]:
        print("\n".join(summarize(Path(name))))
