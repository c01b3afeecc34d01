"""Where a sync endpoint's body runs, and how many hand-offs it costs.

FastAPI runs a sync endpoint on AnyIO's worker threads (the shared pool), and then
checks its answer against ``response_model`` on that pool again: two hand-offs from
the event loop to a thread and back per request. Under load each one waits for the
GIL and for a core (bench/scale, docs/SCALE.md). The decorators here make the
endpoint ``async`` for FastAPI, run its sync body on a thread and let FastAPI check
the answer on the event loop, where it costs microseconds: one hand-off.

- :func:`on_worker_thread`: the body on the shared pool (reads, edits).
- :func:`on_command_thread`: the body on the command threads, for the endpoints that
  send a device a command (start, hold, resume, cancel, discomfort, jog). A command
  waits up to ``command_timeout_s`` for its gateway: a patient's "stop, it hurts"
  must not queue behind the reads, and a few gateways that do not answer must not
  hold every read behind them. Such an endpoint checks its sign-in with
  :func:`commander` (a sign-in not cached is read on the command threads too).
  The e-stop has threads of its own again (routers/devices.py).

A decorated body keeps its signature (FastAPI reads the parameters through
``__wrapped__``) and is called with keyword arguments, as FastAPI calls an endpoint.
"""

from __future__ import annotations

import asyncio
import functools
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Awaitable, Callable, TypeVar

from starlette.concurrency import run_in_threadpool

from .auth import RequireOnOwnThreads

__all__ = ["COMMAND_THREADS", "commander", "on_command_thread", "on_worker_thread"]

# Each may hold a pool connection only for a request the admission door let in; a command beyond
# them waits here without one (a database session connects at its first query, on the thread).
COMMAND_THREADS = 16
_COMMAND_THREADS = ThreadPoolExecutor(max_workers=COMMAND_THREADS, thread_name_prefix="rehap-command")
T = TypeVar("T")


def on_worker_thread(body: Callable[..., T]) -> Callable[..., Awaitable[T]]:
    @functools.wraps(body)
    async def endpoint(**kwargs: Any) -> T:
        return await run_in_threadpool(body, **kwargs)

    return endpoint


def on_command_thread(body: Callable[..., T]) -> Callable[..., Awaitable[T]]:
    @functools.wraps(body)
    async def endpoint(**kwargs: Any) -> T:
        return await asyncio.get_running_loop().run_in_executor(_COMMAND_THREADS, functools.partial(body, **kwargs))

    return endpoint


def commander(*roles: str) -> RequireOnOwnThreads:
    """The sign-in check of a command endpoint: one that is not cached is read on the command threads."""
    return RequireOnOwnThreads(_COMMAND_THREADS, *roles)
