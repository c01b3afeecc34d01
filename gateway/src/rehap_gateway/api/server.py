"""Serves one device's gateway service on Zenoh (the keys of ``keys.py``).

- every message the service emits (State, an event, JobProgress) is stamped
  and recorded by the :class:`~rehap_gateway.recording.Recorder`, then put on
  ``state`` / ``event`` / ``job``, reliable, with congestion *drop*: the
  puts run on the device loop, and a slow or stuck subscriber must never
  stall it (heartbeats, supervision). Nothing is lost for all that: it is
  recorded first, a drop shows as a jump in ``seq``, and the client refills
  it from history. The publishers are not ``express``: through a separate
  router (the compose deployment: the gateway a client of it) express puts
  with congestion drop stopped reaching every subscriber for good after
  10-40 s at 100 Hz on a loaded machine (zenoh 1.10.2; tests/faults,
  test_router_restart and the rest), while commands still worked, so the
  webapp saw a run stuck "running". Events go at a higher priority than state (QoS stays
  on: turning it off saved no CPU once delivery was checked,
  bench/gateway/qos_delivery.py);
- while anyone subscribes to ``states`` (Zenoh's matching status), the
  state payloads also go there in batches (``state_batch.py``); nobody
  subscribed, it costs nothing. Likewise a ``state`` nobody subscribes to
  is recorded but not put (``unheard_states`` counts them): the webapp
  follows ``states``, and a put is a third of a report's cost in the gateway;
- the ``cmd`` queryable parses a :class:`~.models.Command`, awaits the
  service's ``command()`` on the service's event loop and replies with a
  :class:`~.models.CommandReply` (a payload that is not a command is refused
  with ``invalid_request``; the service taking longer than
  ``command_timeout_s`` with ``internal_error``). Every command and its
  answer is recorded as a ``command`` event;
- the ``history`` queryable answers a :class:`~.models.HistoryQuery` with a
  :class:`~.models.HistoryReply` from the recording;
- the liveliness token ``alive`` is held from :meth:`start` to :meth:`close`.

The server runs inside the service's asyncio loop: call :meth:`start` from
a coroutine. Zenoh calls the queryables on its own threads; they never
touch the service directly, only through ``run_coroutine_threadsafe``.
"""

from __future__ import annotations

import asyncio
import inspect
import json
import logging
import threading
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any, AsyncIterator, Callable, Protocol
from urllib.parse import parse_qsl

import zenoh
from pydantic import ValidationError

from ..jobs.model import CommandRefused
from ..recording import Recorder
from .keys import DeviceKeys
from .state_batch import PERIOD_S as STATES_PERIOD_S
from .state_batch import StateBatcher
from .models import (
    CommandEvent,
    CommandReply,
    HistoryQuery,
    HistoryReply,
    parse_command,
)
from .zenoh_config import ZenohSettings, build_config

__all__ = ["DeviceService", "GatewayServer", "serve"]

log = logging.getLogger(__name__)
_JSON = zenoh.Encoding.APPLICATION_JSON
_NDJSON = zenoh.Encoding("application/x-ndjson")


class DeviceService(Protocol):
    """What the server needs of the device side (``service.GatewayService``)."""

    async def command(self, request: Any) -> CommandReply: ...

    def subscribe(self, listener: Callable[[Any], Any]) -> Any: ...


class _Counter:
    """Stamps seq when the server runs without a recording (tests, tools)."""

    def __init__(self, device_id: str) -> None:
        self.device_id = device_id
        self.last_seq = 0
        self._lock = threading.Lock()

    def record(self, message: Any) -> tuple[Any, bytes]:
        with self._lock:
            self.last_seq += 1
            message.seq, message.device_id = self.last_seq, self.device_id
        return message, message.to_json_bytes()


class GatewayServer:
    def __init__(
        self,
        service: DeviceService,
        session: zenoh.Session,
        device_id: str,
        *,
        recorder: Recorder | None = None,
        command_timeout_s: float = 5.0,
    ) -> None:
        self.service = service
        self.session = session
        self.keys = DeviceKeys(device_id)
        self.device_id = device_id
        self.recorder = recorder
        self._stamp = recorder if recorder is not None else _Counter(device_id)
        self.command_timeout_s = command_timeout_s
        self._loop: asyncio.AbstractEventLoop | None = None
        self._declared: list[Any] = []
        self._unsubscribe: Any = None
        self._publishers: dict[str, zenoh.Publisher] = {}
        self._states: zenoh.Publisher | None = None
        self._states_wanted = False  # someone subscribes to `states` (set by Zenoh's matching listener)
        self._state_heard = False  # and to `state` (likewise)
        self.unheard_states = 0  # state messages recorded but not put: nobody subscribed
        self._batcher = StateBatcher()
        self._states_timer: asyncio.TimerHandle | None = None
        self.published = 0
        self._published_lock = threading.Lock()  # publish runs on the loop and on the link's reader thread
        self.closed = False

    # ------------------------------------------------------------------ lifecycle

    async def start(self) -> "GatewayServer":
        self._loop = asyncio.get_running_loop()
        reliable = zenoh.Reliability.RELIABLE
        self._publishers = {
            "state": self.session.declare_publisher(
                self.keys.state, encoding=_JSON, reliability=reliable,
                congestion_control=zenoh.CongestionControl.DROP,
            ),
            "event": self.session.declare_publisher(
                self.keys.event, encoding=_JSON, reliability=reliable,
                congestion_control=zenoh.CongestionControl.DROP,
                priority=zenoh.Priority.INTERACTIVE_HIGH,
            ),
            "job": self.session.declare_publisher(
                self.keys.job, encoding=_JSON, reliability=reliable,
                congestion_control=zenoh.CongestionControl.DROP,
            ),
        }
        self._declared.extend(self._publishers.values())
        state = self._publishers["state"]
        self._declared.append(state.declare_matching_listener(self._on_state_matching))
        self._state_heard = state.matching_status.matching
        self._states = self.session.declare_publisher(
            self.keys.states, encoding=_NDJSON, reliability=reliable, congestion_control=zenoh.CongestionControl.DROP,
        )
        self._declared.append(self._states)
        self._declared.append(self._states.declare_matching_listener(self._on_states_matching))
        if self._states.matching_status.matching:
            self._want_states()
        self._declared.append(self.session.declare_queryable(self.keys.cmd, self._on_cmd_query, complete=True))
        self._declared.append(self.session.declare_queryable(self.keys.history, self._on_history_query, complete=True))
        unsubscribe = self.service.subscribe(self.publish)
        if inspect.isawaitable(unsubscribe):
            unsubscribe = await unsubscribe
        self._unsubscribe = unsubscribe
        # the token last: presence means "ready to answer"
        self._declared.append(self.session.liveliness().declare_token(self.keys.alive))
        return self

    async def close(self) -> None:
        if self.closed:
            return
        self.closed = True
        if self._states_timer is not None:
            self._states_timer.cancel()
            self._states_timer = None
        self._put_states(self._batcher.take())
        unsubscribe = self._unsubscribe
        if callable(unsubscribe):
            result = unsubscribe()
            if inspect.isawaitable(result):
                await result
        elif unsubscribe is not None and hasattr(unsubscribe, "close"):
            unsubscribe.close()
        for entity in reversed(self._declared):  # token first: absent before deaf
            try:
                entity.undeclare()
            except Exception:  # the session may already be closed
                log.debug("undeclare failed", exc_info=True)
        self._declared.clear()

    # ------------------------------------------------------------------ publishing

    def publish(self, message: Any) -> None:
        """The service's listener: record, then put on the message's topic.
        Thread-safe (the recorder locks, Zenoh's put is thread-safe): state
        comes from the link's reader thread, the rest from the loop."""
        if self.closed:
            return
        topic = getattr(message, "topic", None)
        publisher = self._publishers.get(topic)  # type: ignore[arg-type]
        if publisher is None:
            log.warning("not published: %r has no known topic", type(message).__name__)
            return
        if topic != "state":
            self._put_states(self._batcher.take())  # the states before it go first
        _, payload = self._stamp.record(message)
        if topic != "state":
            publisher.put(payload)
        else:
            if self._state_heard:
                publisher.put(payload)
            else:
                self.unheard_states += 1
            if self._states_wanted:
                self._put_states(self._batcher.add(payload))
        with self._published_lock:
            self.published += 1

    def _put_states(self, batch: bytes | None) -> None:
        if batch is not None and self._states is not None:
            self._states.put(batch)

    def _on_state_matching(self, status: Any) -> None:
        """On Zenoh's thread: a first subscriber to ``state`` came, or the last went."""
        self._state_heard = status.matching

    def _on_states_matching(self, status: Any) -> None:
        """On Zenoh's thread: a first subscriber to ``states`` came, or the last went."""
        if not status.matching:
            self._states_wanted = False  # the timer stops at its next turn
            return
        loop = self._loop
        if loop is not None and not loop.is_closed():
            try:
                loop.call_soon_threadsafe(self._want_states)
            except RuntimeError:  # closing
                pass

    def _want_states(self) -> None:
        """On the loop: batch the states, and check every PERIOD_S for a
        batch a stream that stopped left behind (reports that flow send
        their batches themselves: this timer finds nothing to do then)."""
        self._states_wanted = True
        if self._states_timer is None and not self.closed:
            self._states_timer = self._loop.call_later(STATES_PERIOD_S, self._states_tick)

    def _states_tick(self) -> None:
        self._states_timer = None
        if self.closed:
            return
        self._put_states(self._batcher.take_stale())
        if self._states_wanted:
            self._states_timer = self._loop.call_later(STATES_PERIOD_S, self._states_tick)
        else:
            self._put_states(self._batcher.take())

    # ------------------------------------------------------------------ cmd

    def _on_cmd_query(self, query: zenoh.Query) -> None:
        raw = query.payload.to_bytes() if query.payload is not None else b""
        try:
            request = parse_command(raw)
        except ValidationError as error:
            self._reply(query, CommandReply.refuse(_name_of(raw), "invalid_request", _short_error(error)))
            return
        loop = self._loop
        if loop is None or loop.is_closed() or self.closed:
            self._reply(query, CommandReply.refuse(request, "internal_error", "the gateway is shutting down"))
            return
        try:
            asyncio.run_coroutine_threadsafe(self._run_command(query, request), loop)
        except RuntimeError:
            self._reply(query, CommandReply.refuse(request, "internal_error", "the gateway is shutting down"))

    async def _dispatch(self, request: Any) -> CommandReply:
        """``job_status`` is answered here; a hold / resume / cancel naming a
        job that is not the one running is refused here, in the same step of
        the loop as the service's own checks; the rest goes to the service."""
        runner = getattr(self.service, "runner", None)
        if request.command == "job_status":
            return _job_status(request, runner)
        commands = getattr(self.service, "commands", None)
        if request.command in _NAMES_A_JOB and request.job_id is not None and commands is not None:
            try:
                commands.require_job_id(request.job_id, cancel=request.command == "cancel")
            except CommandRefused as refused:
                current = runner.job.job_id if runner is not None and runner.active else None
                return CommandReply.refuse(request, refused.code, refused.reason, job_id=current)  # type: ignore[arg-type]
        return await self.service.command(request)

    async def _run_command(self, query: zenoh.Query, request: Any) -> None:
        try:
            reply = await asyncio.wait_for(self._dispatch(request), self.command_timeout_s)
            if not isinstance(reply, CommandReply):
                reply = CommandReply.model_validate(reply)
        except asyncio.TimeoutError:
            reply = CommandReply.refuse(
                request, "internal_error", f"the gateway did not finish {request.command} in {self.command_timeout_s:g} s"
            )
        except Exception as error:  # a bug in the service must still answer, and say so
            log.exception("command %s failed", request.command)
            reply = CommandReply.refuse(request, "internal_error", f"{type(error).__name__}: {error}")
        if reply.request_id is None and request.request_id is not None:
            reply = reply.model_copy(update={"request_id": request.request_id})
        reply = reply.model_copy(update={"device_id": self.device_id})
        # The reply travels with the query's QoS (reliable, block): send it
        # off the device loop so a congested requester cannot stall it.
        asyncio.get_running_loop().run_in_executor(None, self._reply, query, reply)
        if request.command == "job_status":
            return  # a read: not recorded
        self.publish(
            CommandEvent(
                command=request.command, status=reply.status, refusal=reply.refusal, reason=reply.reason,
                request_id=reply.request_id, issued_by=request.issued_by, job_id=reply.job_id,
                message=f"{request.command} {reply.status}" + (f": {reply.reason}" if reply.reason else ""),
            )
        )

    def _reply(self, query: zenoh.Query, reply: CommandReply) -> None:
        if not reply.device_id:
            reply = reply.model_copy(update={"device_id": self.device_id})
        try:
            query.reply(self.keys.cmd, reply.model_dump_json().encode(), encoding=_JSON)
        except Exception:
            log.warning("could not reply to %s", reply.command, exc_info=True)
        finally:
            query.drop()  # sends the final answer now, not when Python collects it

    # ------------------------------------------------------------------ history

    def _on_history_query(self, query: zenoh.Query) -> None:
        try:
            try:
                request = _history_query(query)
            except (ValidationError, ValueError) as error:
                reply = HistoryReply(device_id=self.device_id, error=_short_error(error))
                query.reply(self.keys.history, reply.model_dump_json().encode(), encoding=_JSON)
                return
            query.reply(self.keys.history, self.history_json(request), encoding=_JSON)
        except Exception:
            log.warning("history query failed", exc_info=True)
        finally:
            query.drop()

    def history_json(self, request: HistoryQuery) -> bytes:
        """The HistoryReply's JSON, records spliced in as recorded (no re-parse)."""
        if self.recorder is None:
            reply = HistoryReply(device_id=self.device_id, error="this gateway keeps no recording (--db)")
            return reply.model_dump_json().encode()
        page = self.recorder.read(
            request.after_seq, until_seq=request.until_seq, limit=request.limit,
            topics=request.topics, job_id=request.job_id,
        )
        head = HistoryReply(device_id=self.device_id, first_seq=page.first_seq, last_seq=page.last_seq, more=page.more)
        text = head.model_dump_json()
        marker = '"records":[]'
        assert marker in text
        return text.replace(marker, '"records":[' + ",".join(page.payloads) + "]", 1).encode()


_NAMES_A_JOB = frozenset({"hold", "resume", "cancel"})


def _job_status(request: Any, runner: Any) -> CommandReply:
    if runner is None:
        return CommandReply.refuse(request, "internal_error", "this gateway runs no jobs")
    active = runner.job if runner.active else None
    known = None
    if request.job_id is not None:
        for job in runner.history:
            if job.job_id == request.job_id:
                known = {"job_id": job.job_id, "state": job.state.value, "reason": job.reason}
    return CommandReply.accept(request, job_id=active.job_id if active else None,
                               detail={"job": known, "running": active.job_id if active else None})


def _history_query(query: zenoh.Query) -> HistoryQuery:
    if query.payload is not None and len(query.payload.to_bytes()) > 0:
        return HistoryQuery.model_validate_json(query.payload.to_bytes())
    params = dict(parse_qsl(str(query.parameters).replace(";", "&")))
    if "topics" in params:
        params["topics"] = params["topics"].split(",")  # type: ignore[assignment]
    return HistoryQuery.model_validate(params, strict=False)


def _name_of(raw: bytes) -> Any:
    class _Named:
        command = "unknown"
        request_id = None

    named = _Named()
    try:
        data = json.loads(raw)
        if isinstance(data, dict):
            named.command = str(data.get("command", "unknown"))
            named.request_id = data.get("request_id") if isinstance(data.get("request_id"), str) else None
    except ValueError:
        pass
    return named


def _short_error(error: Exception) -> str:
    if isinstance(error, ValidationError):
        parts = []
        for item in error.errors()[:5]:
            where = ".".join(str(x) for x in item.get("loc", ())) or "payload"
            parts.append(f"{where}: {item.get('msg')}")
        return "; ".join(parts)
    return str(error)


@asynccontextmanager
async def serve(
    service: DeviceService,
    device_id: str,
    *,
    settings: ZenohSettings | None = None,
    db_path: str | Path | None = None,
    recorder: Recorder | None = None,
) -> AsyncIterator[GatewayServer]:
    """Open a session (from ``settings``), a recording (at ``db_path``) and
    serve ``service`` until the block exits; everything is closed after."""
    own_recorder = recorder is None and db_path is not None
    if own_recorder:
        recorder = Recorder(db_path, device_id=device_id)  # type: ignore[arg-type]
    session = zenoh.open(build_config(settings))
    server = GatewayServer(service, session, device_id, recorder=recorder)
    try:
        await server.start()
        yield server
    finally:
        await server.close()
        session.close()
        if own_recorder and recorder is not None:
            recorder.close()
