"""Where a sync endpoint's body runs, and how many hand-offs it costs.

FastAPI runs a sync endpoint on AnyIO's worker threads (the shared pool), and then
checks its answer against ``response_model`` on that pool again: two hand-offs from
the event loop to a thread and back per request. Under load each one waits for the
GIL and for a core (bench/scale, docs/SCALE.md). The decorators here make the
endpoint ``async`` for FastAPI, run its sync body on a thread and let FastAPI check
the answer on the event loop, where it costs microseconds: one hand-off.

- :func:`on_worker_thread`: the body on the shared pool (reads, edits).
- :data:`STOPS` (``@STOPS.run``, sign-in ``STOPS.require(...)``): hold, cancel and
  the patient's discomfort, on threads of their own and not counted at the
  admission door (admission.py), like the e-stop (which has its own again,
  :data:`ESTOP`): a stop never queues behind reads or other commands.
- :data:`COMMANDS`: the other commands (start, resume, jog and its keepalive). A
  command waits up to ``command_timeout_s`` for its gateway: gateways that do not
  answer must not hold the reads behind them.

A sign-in that is not cached is read on the same threads as the body
(:class:`~rehap_webapp.auth.RequireOnOwnThreads`). A decorated body keeps its
signature (FastAPI reads the parameters through ``__wrapped__``), is called with
keyword arguments, as FastAPI calls an endpoint, and sees the request's context
variables (tracing, logging).
"""

from __future__ import annotations

import asyncio
import contextvars
import functools
from concurrent.futures import ThreadPoolExecutor
from typing import Any, Awaitable, Callable, TypeVar

from sqlalchemy.orm import Session
from starlette.concurrency import run_in_threadpool

from .auth import RequireOnOwnThreads

__all__ = ["COMMANDS", "ESTOP", "STOPS", "OwnThreads", "on_worker_thread"]

T = TypeVar("T")


def on_worker_thread(body: Callable[..., T]) -> Callable[..., Awaitable[T]]:
    @functools.wraps(body)
    async def endpoint(**kwargs: Any) -> T:
        return await run_in_threadpool(body, **kwargs)

    return endpoint


class OwnThreads:
    """A pool of threads for endpoints that must not wait for the shared one. Each thread may
    hold a database connection; those that the admission door does not count are reserved there."""

    def __init__(self, name: str, count: int) -> None:
        self.count = count
        self.executor = ThreadPoolExecutor(max_workers=count, thread_name_prefix=name)

    async def call(self, function: Callable[..., T], /, *args: Any, **kwargs: Any) -> T:
        """``function(*args, **kwargs)`` on these threads, with the request's context variables."""
        context = contextvars.copy_context()
        return await asyncio.get_running_loop().run_in_executor(
            self.executor, context.run, functools.partial(function, *args, **kwargs))

    def run(self, body: Callable[..., T]) -> Callable[..., Awaitable[T]]:
        """The endpoint ``body`` (sync), run on these threads."""

        def on_thread(**kwargs: Any) -> T:
            try:
                return body(**kwargs)
            finally:  # its connection back here, not once the event loop gets to it: the stops' are not counted
                for value in kwargs.values():
                    if isinstance(value, Session):
                        value.close()

        @functools.wraps(body)
        async def endpoint(**kwargs: Any) -> T:
            return await self.call(on_thread, **kwargs)

        return endpoint

    def require(self, *roles: str) -> RequireOnOwnThreads:
        """The sign-in check of such an endpoint: one that is not cached is read on these threads."""
        return RequireOnOwnThreads(self.executor, *roles)


# A command beyond these waits here without a connection (a session connects at its first query).
COMMANDS = OwnThreads("rehap-command", 16)
STOPS = OwnThreads("rehap-stop", 8)
ESTOP = OwnThreads("rehap-estop", 8)  # the e-stop's alone (routers/devices.py): async, it calls them itself
