"""Stopping the child processes a test or a benchmark started.

One place for the polite-then-firm stop: SIGTERM, a wait, SIGKILL if it
did not go, and a last wait so no zombie or orphan is left behind.
"""

from __future__ import annotations

import subprocess
from typing import Iterable

__all__ = ["stop_process", "stop_processes"]


def stop_process(proc: subprocess.Popen, timeout_s: float = 10.0) -> int | None:
    """SIGTERM ``proc`` if it still runs, SIGKILL it after ``timeout_s``; its exit code
    (None only if it outlived SIGKILL by 5 s, which the kernel does not let happen)."""
    if proc.poll() is None:
        proc.terminate()
        try:
            proc.wait(timeout_s)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(5)
    return proc.returncode


def stop_processes(procs: Iterable[subprocess.Popen], timeout_s: float = 10.0) -> None:
    """:func:`stop_process` each one, in the order given (pass them reversed to stop
    the last started first), closing the pipes the test opened to them."""
    for proc in procs:
        stop_process(proc, timeout_s)
        for pipe in (proc.stdin, proc.stdout, proc.stderr):
            if pipe is not None:
                pipe.close()
