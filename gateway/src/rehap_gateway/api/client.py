"""The small client of the gateway's Zenoh API (the webapp and the monitor use it).

>>> with GatewayClient.open("rig-1") as gateway:            # doctest: +SKIP
...     reply = gateway.command(Hold(issued_by="me"), timeout_s=2.0)
...     sub = gateway.on_state(lambda state: print(state.femur.position_deg))

Callbacks run on Zenoh's threads: keep them short (hand work to a queue or
``loop.call_soon_threadsafe``). Every payload is parsed into the models of
``models.py``; one that does not parse is logged and skipped.

:meth:`GatewayClient.follow` is the gap-free feed a late joiner wants: it
subscribes to state, event and job, backfills what came before from the
``history`` queryable, puts everything in ``seq`` order and refills any
hole the live stream leaves (state is sent with congestion drop; topics may
arrive slightly out of order) from history again, and asks history when
the live stream falls silent (a hole no later record reveals). What can no
longer be fetched (pruned by retention) is reported through ``on_gap``,
never silently skipped.
"""

from __future__ import annotations

import asyncio
import logging
import threading
import time
from dataclasses import dataclass
from typing import Any, Callable, Iterator

import zenoh
from pydantic import ValidationError

from .keys import ALL_ALIVE, DeviceKeys, device_id_from_key
from .state_batch import split_states
from .models import (
    Command,
    CommandReply,
    HistoryQuery,
    HistoryReply,
    JobProgress,
    JobStatus,
    SetPosition,
    State,
    parse_event,
    parse_record,
)
from .zenoh_config import ZenohSettings, build_config

__all__ = ["Follower", "GatewayClient", "Subscription", "list_devices", "open_session", "watch_presence"]

log = logging.getLogger(__name__)
_JSON = zenoh.Encoding.APPLICATION_JSON
_STOPS = frozenset({"estop", "hold", "discomfort", "cancel"})


class Subscription:
    """Undeclares its Zenoh subscribers on :meth:`close` (or leaving ``with``)."""

    def __init__(self, subscribers: list[Any]) -> None:
        self._subscribers = subscribers

    def close(self) -> None:
        for subscriber in self._subscribers:
            try:
                subscriber.undeclare()
            except Exception:
                log.debug("undeclare failed", exc_info=True)
        self._subscribers = []

    def __enter__(self) -> "Subscription":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def _parser(parse: Callable[[bytes], Any], callback: Callable[[Any], None]) -> Callable[[zenoh.Sample], None]:
    def on_sample(sample: zenoh.Sample) -> None:
        try:
            message = parse(sample.payload.to_bytes())
        except ValueError as error:  # pydantic's ValidationError and json's JSONDecodeError are ValueErrors
            log.warning("skipped a payload on %s that does not parse: %s", sample.key_expr, error)
            return
        try:
            callback(message)
        except Exception:
            log.exception("callback for %s failed", sample.key_expr)

    return on_sample


class GatewayClient:
    """One device's gateway, seen through a Zenoh session."""

    def __init__(self, session: zenoh.Session, device_id: str, *, own_session: bool = False) -> None:
        self.session = session
        self.device_id = device_id
        self.keys = DeviceKeys(device_id)
        self._own_session = own_session
        self._closeables: list[Any] = []

    @classmethod
    def open(cls, device_id: str, settings: ZenohSettings | None = None, *, connect_timeout_s: float = 10.0) -> "GatewayClient":
        """A client with its own session (default: client mode to the local gateway)."""
        return cls(open_session(settings or ZenohSettings.for_client(), connect_timeout_s), device_id, own_session=True)

    def close(self) -> None:
        for closeable in reversed(self._closeables):
            closeable.close()
        self._closeables.clear()
        if self._own_session:
            self.session.close()

    def __enter__(self) -> "GatewayClient":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    # ------------------------------------------------------------------ live

    def _subscribe(self, keys: list[str], parse: Callable[[bytes], Any], callback: Callable[[Any], None]) -> Subscription:
        subscription = Subscription([self.session.declare_subscriber(k, _parser(parse, callback)) for k in keys])
        self._closeables.append(subscription)
        return subscription

    def on_state(self, callback: Callable[[State], None]) -> Subscription:
        return self._subscribe([self.keys.state], State.model_validate_json, callback)

    def on_event(self, callback: Callable[[Any], None]) -> Subscription:
        return self._subscribe([self.keys.event], parse_event, callback)

    def on_job(self, callback: Callable[[JobProgress], None]) -> Subscription:
        return self._subscribe([self.keys.job], JobProgress.model_validate_json, callback)

    def on_any(self, callback: Callable[[Any], None]) -> Subscription:
        """State, events and job progress, as they come (not re-ordered; see follow)."""
        return self._subscribe([self.keys.state, self.keys.event, self.keys.job], parse_record, callback)

    # ------------------------------------------------------------------ commands

    def command(self, request: Command, *, timeout_s: float = 5.0) -> CommandReply:
        """Send ``request`` (reliable, congestion block) and wait for the typed
        reply; a refusal with ``refusal="timeout"`` if none came in time."""
        priority = zenoh.Priority.REAL_TIME if request.command in _STOPS else zenoh.Priority.INTERACTIVE_HIGH
        started = time.monotonic()
        replies = self.session.get(
            self.keys.cmd,
            payload=request.model_dump_json().encode(),
            encoding=_JSON,
            target=zenoh.QueryTarget.BEST_MATCHING,
            congestion_control=zenoh.CongestionControl.BLOCK,
            priority=priority,
            timeout=timeout_s,
        )
        problem = None
        for reply in replies:
            if reply.ok is not None:
                try:
                    return CommandReply.model_validate_json(reply.ok.payload.to_bytes())
                except ValidationError as error:
                    problem = f"the gateway's reply does not parse: {error}"
            else:
                problem = f"the gateway answered with an error: {reply.err.payload.to_string()}"
        waited = time.monotonic() - started
        reason = problem or (
            f"no gateway for device {self.device_id!r} answered {request.command}"
            + (f" within {timeout_s:g} s" if waited >= timeout_s * 0.9 else " (none is present)")
        )
        return CommandReply.refuse(request, "timeout" if problem is None else "internal_error", reason, device_id=self.device_id)

    async def acommand(self, request: Command, *, timeout_s: float = 5.0) -> CommandReply:
        """:meth:`command` for asyncio code (it waits in a worker thread)."""
        return await asyncio.to_thread(self.command, request, timeout_s=timeout_s)

    def set_position(self, femur_deg: float, tibia_deg: float, *, issued_by: str | None = None,
                     request_id: str | None = None, timeout_s: float = 5.0) -> CommandReply:
        """Re-reference the joint angles after a position loss: the therapist
        confirmed the leg is at these angles now (``State.position_valid`` is
        False until then, and jobs are refused with ``position_unknown``).
        Accepted only with no job, the device LOCKED, inside the envelope;
        the reply's ``detail`` has the angles after and before."""
        request = SetPosition(femur_deg=femur_deg, tibia_deg=tibia_deg, issued_by=issued_by, request_id=request_id)
        return self.command(request, timeout_s=timeout_s)

    def job_status(self, job_id: str | None = None, *, timeout_s: float = 5.0) -> CommandReply:
        """Read-only: ``reply.job_id`` is the job the gateway runs now (None:
        none); ``reply.detail["job"]`` what this gateway process knows of
        ``job_id`` (None: it never ran it, or was restarted since)."""
        return self.command(JobStatus(job_id=job_id), timeout_s=timeout_s)

    # ------------------------------------------------------------------ history

    def history(self, query: HistoryQuery | None = None, *, timeout_s: float = 5.0, **fields: Any) -> HistoryReply:
        """One page of recorded records (``HistoryQuery`` fields as keywords)."""
        query = query or HistoryQuery(**fields)
        for reply in self.session.get(
            self.keys.history, payload=query.model_dump_json().encode(), encoding=_JSON, timeout=timeout_s,
            congestion_control=zenoh.CongestionControl.BLOCK,
        ):
            if reply.ok is not None:
                return HistoryReply.model_validate_json(reply.ok.payload.to_bytes())
            return HistoryReply(device_id=self.device_id, error=reply.err.payload.to_string())
        return HistoryReply(device_id=self.device_id, error=f"no gateway for device {self.device_id!r} answered")

    def iter_history(
        self, after_seq: int = 0, *, until_seq: int | None = None, page: int = 2000, **fields: Any
    ) -> Iterator[Any]:
        """Every record after ``after_seq`` (to ``until_seq``), page by page.
        Raises RuntimeError if the gateway answers with an error."""
        while True:
            reply = self.history(HistoryQuery(after_seq=after_seq, until_seq=until_seq, limit=page, **fields))
            if reply.error:
                raise RuntimeError(reply.error)
            yield from reply.records
            if not reply.more or not reply.records:
                return
            after_seq = reply.records[-1].seq

    # ------------------------------------------------------------------ presence

    def present(self, *, timeout_s: float = 1.0) -> bool:
        return self.device_id in list_devices(self.session, timeout_s=timeout_s)

    def follow(
        self,
        callback: Callable[[Any, bool], None],
        *,
        after_seq: int | None = None,
        from_job_start: bool = False,
        on_gap: Callable[[int, int], None] | None = None,
        gap_timeout_s: float = 0.25,
        first_message_timeout_s: float = 5.0,
        silence_s: float = 2.0,
        parse: Callable[[bytes], Any] = parse_record,
        from_history: Callable[[Any], Any] | None = None,
        tap: Callable[[Any], None] | None = None,
    ) -> "Follower":
        """Gap-free, seq-ordered feed: ``callback(record, live)``, on the follower's thread.

        Backfill: ``after_seq`` (records after it), or ``from_job_start``
        (from the first record of the job the first live message belongs
        to), or neither (live only, from the first message seen). A stream
        silent for ``silence_s`` is asked of history after the last record
        delivered, and again every ``silence_s`` while it stays silent.

        ``parse`` turns a live payload into a record (anything with ``seq``
        and ``job_id``; a ValueError skips the payload), ``from_history``
        turns a history record (a model of ``models.py``) into the same
        kind; ``tap(record)`` sees each live record as it is taken (at most
        ``Follower.POLL_S`` late), unordered, on the follower's thread: one
        subscription for a live view and the feed."""
        follower = Follower(self, callback, after_seq=after_seq, from_job_start=from_job_start, on_gap=on_gap,
                            gap_timeout_s=gap_timeout_s, first_message_timeout_s=first_message_timeout_s,
                            silence_s=silence_s, parse=parse, from_history=from_history, tap=tap)
        self._closeables.append(follower)
        follower.start()
        return follower


@dataclass
class _Pending:
    record: Any
    arrived: float


class Follower:
    """See :meth:`GatewayClient.follow`. One worker thread; close() stops it.

    The subscribers queue samples in Zenoh's ring channels (no Python
    callback thread per sample); the worker wakes every ``POLL_S``, takes
    what arrived and orders it. A ring that overflowed (the worker stalled
    for ``RING`` samples) dropped its oldest: a hole in ``seq``, refilled
    from history like any other."""

    POLL_S = 0.05  # a tap's live view (the console plots at 20 Hz) is at most this late
    RING = 8192  # samples per key: over a minute of state at 100 Hz

    def __init__(self, client: GatewayClient, callback: Callable[[Any, bool], None], *, after_seq: int | None,
                 from_job_start: bool, on_gap: Callable[[int, int], None] | None, gap_timeout_s: float,
                 first_message_timeout_s: float, silence_s: float = 2.0,
                 parse: Callable[[bytes], Any] = parse_record, from_history: Callable[[Any], Any] | None = None,
                 tap: Callable[[Any], None] | None = None) -> None:
        self.client = client
        self.callback = callback
        self.after_seq = after_seq
        self.from_job_start = from_job_start
        self.on_gap = on_gap
        self.gap_timeout_s = gap_timeout_s
        self.first_message_timeout_s = first_message_timeout_s
        self.silence_s = silence_s
        self.parse = parse
        self.from_history = from_history
        self.tap = tap
        self.next_seq: int | None = None
        self.delivered = 0
        self.backfilled = 0
        self.refilled = 0
        self.silences = 0  # times the live stream was silent for silence_s and history was asked
        self.gaps: list[tuple[int, int]] = []
        self._subscribers: list[tuple[Any, bool]] = []  # (ring subscriber, its payloads are `states` batches)
        self._pending: dict[int, _Pending] = {}  # live records taken, by seq, not yet delivered
        self._collected = 0.0  # when _collect last ran
        self._heard = 0.0  # when anything last arrived, or history was asked in a silence
        self._stop = threading.Event()
        self._subscription: Subscription | None = None
        self._thread = threading.Thread(target=self._run, name=f"rehap-follow-{client.device_id}", daemon=True)

    def start(self) -> None:
        keys = self.client.keys
        # `states` (the state payloads batched, ~10 a second) rather than
        # `state` (100 a second): the same records, a tenth of the messages.
        self._subscribers = [
            (self.client.session.declare_subscriber(key, zenoh.handlers.RingChannel(self.RING)), batched)
            for key, batched in ((keys.states, True), (keys.event, False), (keys.job, False))
        ]
        self._subscription = Subscription([subscriber for subscriber, _ in self._subscribers])
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._subscription is not None:
            self._subscription.close()
        if self._thread.is_alive() and threading.current_thread() is not self._thread:
            self._thread.join(timeout=5.0)

    def _take(self) -> list[Any]:
        """What arrived since the last call, parsed (and shown to the tap)."""
        taken = []
        for subscriber, batched in self._subscribers:
            while (sample := subscriber.try_recv()) is not None:
                data = sample.payload.to_bytes()
                for payload in (split_states(data) if batched else (data,)):
                    try:
                        taken.append(self.parse(payload))
                    except ValueError as error:
                        log.warning("skipped a payload on %s that does not parse: %s", sample.key_expr, error)
        if self.tap is not None:
            for record in taken:
                try:
                    self.tap(record)
                except Exception:
                    log.exception("follow tap failed")
        return taken

    def _collect(self) -> bool:
        """Takes what arrived into the pending records; True if anything did. Also called between
        history records, so a long backfill neither freezes the tap's live view nor overflows a ring."""
        self._collected = now = time.monotonic()
        arrived = self._take()
        for record in arrived:
            self._pending.setdefault(record.seq, _Pending(record, now))
        if arrived:
            self._heard = now
        return bool(arrived)

    # ------------------------------------------------------------------ worker

    def _deliver(self, record: Any, live: bool) -> None:
        self.next_seq = record.seq + 1
        self.delivered += 1
        try:
            self.callback(record, live)
        except Exception:
            log.exception("follow callback failed")

    def _fetch(self, after_seq: int, until_seq: int | None, **fields: Any) -> int:
        """Deliver recorded records after_seq < seq <= until_seq; how many."""
        count = 0
        try:
            for record in self.client.iter_history(after_seq, until_seq=until_seq, **fields):
                if self._stop.is_set():
                    break
                if time.monotonic() - self._collected >= self.POLL_S:
                    self._collect()
                if self.next_seq is not None and record.seq < self.next_seq:
                    continue
                if self.next_seq is not None and record.seq > self.next_seq:
                    self._gap(self.next_seq, record.seq - 1)
                self._deliver(record if self.from_history is None else self.from_history(record), False)
                count += 1
        except RuntimeError as error:
            log.warning("history for %s: %s", self.client.device_id, error)
        return count

    def _gap(self, first: int, last: int) -> None:
        self.gaps.append((first, last))
        if self.on_gap is not None:
            self.on_gap(first, last)

    def _run(self) -> None:
        pending = self._pending
        first = None
        deadline = time.monotonic() + self.first_message_timeout_s
        while not self._stop.is_set():
            if self._collect():
                first = pending.pop(min(pending)).record  # the oldest: what came before it is backfilled
                break
            if time.monotonic() >= deadline:
                break
            self._stop.wait(self.POLL_S)
        if self._stop.is_set():
            return
        if first is None and self.after_seq is not None:
            # Nothing live yet (an idle device, a gateway still connecting):
            # what was recorded after after_seq is backfilled all the same.
            self.next_seq = self.after_seq + 1
            self.backfilled += self._fetch(self.after_seq, None)
        if first is not None:
            pending.setdefault(first.seq, _Pending(first, time.monotonic()))
            start_after: int | None = None
            if self.after_seq is not None:
                start_after = self.after_seq
            elif self.from_job_start and first.job_id is not None:
                start_after = self._job_start(first.job_id)
            if start_after is not None and start_after < first.seq - 1:
                self.next_seq = start_after + 1
                self.backfilled += self._fetch(start_after, first.seq - 1)
                if self.next_seq is not None and self.next_seq < first.seq:
                    self._gap(self.next_seq, first.seq - 1)
            self.next_seq = first.seq if self.next_seq is None or self.next_seq < first.seq else self.next_seq
        self._heard = time.monotonic()
        while not self._stop.wait(self.POLL_S):
            self._collect()
            now = time.monotonic()
            if self.next_seq is None and pending:
                self.next_seq = min(pending)
            if self.next_seq is None:
                continue
            for seq in [s for s in pending if s < self.next_seq]:
                del pending[seq]  # duplicates of what history already gave
            while self.next_seq in pending:
                self._deliver(pending.pop(self.next_seq).record, True)
            if pending:
                oldest = min(pending)
                if now - pending[oldest].arrived >= self.gap_timeout_s:
                    self.refilled += self._fetch(self.next_seq - 1, oldest - 1)
                    if self.next_seq < oldest:
                        self._gap(self.next_seq, oldest - 1)
                        self.next_seq = oldest
            elif now - self._heard >= self.silence_s:
                # Silent while the gateway is present: its publications may have stopped reaching
                # us (no later record will ever show the hole), so ask what it recorded since.
                self._heard = now
                self.silences += 1
                self.refilled += self._fetch(self.next_seq - 1, None)

    def _job_start(self, job_id: str) -> int | None:
        reply = self.client.history(HistoryQuery(job_id=job_id, limit=1))
        if reply.error or not reply.records:
            return None
        return reply.records[0].seq - 1


# --------------------------------------------------------------------------
# sessions and presence


def open_session(settings: ZenohSettings, connect_timeout_s: float = 10.0) -> zenoh.Session:
    """``zenoh.open`` that keeps trying for ``connect_timeout_s``: a client-mode
    session cannot open until the router it names is up (the webapp or a
    monitor may start before the gateway). ConnectionError after that."""
    config = build_config(settings)
    deadline = time.monotonic() + connect_timeout_s
    delay = 0.05
    while True:
        try:
            return zenoh.open(config)
        except zenoh.ZError as error:
            if time.monotonic() + delay > deadline:
                endpoints = ", ".join(settings.connect) or "the configured endpoints"
                raise ConnectionError(f"no Zenoh router reachable at {endpoints} within {connect_timeout_s:g} s ({error})") from error
            time.sleep(delay)
            delay = min(delay * 2, 1.0)
            config = build_config(settings)  # zenoh.open consumes the config


def list_devices(session: zenoh.Session, *, timeout_s: float = 1.0) -> list[str]:
    """Device ids whose gateway holds its ``alive`` token now."""
    found = set()
    for reply in session.liveliness().get(ALL_ALIVE, timeout=timeout_s):
        if reply.ok is not None:
            device_id = device_id_from_key(str(reply.ok.key_expr))
            if device_id:
                found.add(device_id)
    return sorted(found)


def watch_presence(session: zenoh.Session, callback: Callable[[str, bool], None]) -> Subscription:
    """``callback(device_id, alive)`` for every gateway that appears or goes
    (those present now are reported at once)."""

    def on_sample(sample: zenoh.Sample) -> None:
        device_id = device_id_from_key(str(sample.key_expr))
        if device_id:
            callback(device_id, sample.kind == zenoh.SampleKind.PUT)

    return Subscription([session.liveliness().declare_subscriber(ALL_ALIVE, on_sample, history=True)])
