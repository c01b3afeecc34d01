"""The gateway's own record of every message it publishes, in SQLite.

Every state report, event and job-progress message the gateway serves on
Zenoh is first stamped here with the device's next ``seq`` (one counter for
all three topics, +1 per message, continued across restarts) and kept, so
nothing is lost while the webapp is away and a monitor that joins late can
fetch what it missed by sequence number (the ``history`` queryable).

Durability: SQLite in WAL mode, ``synchronous=FULL``; messages are written
in transactions of up to ``flush_records`` or ``flush_interval_s`` (500 ms)
worth, and an event (a fault, a job transition, a command...) is committed
at once with everything queued before it. So a crash or power cut loses at
most the last 500 ms of state and job progress, never an event whose
commit had time to finish (a few ms), and never leaves half a record or a
broken database. (Each commit costs ~0.7 ms of CPU cold, whatever its
size: at 100 ms it was 0.7 % of a core, bench/gateway/README.md.) A reader
always sees the pending batch too (:meth:`Recorder.read` flushes first), so
a backfill never has a hole between what is on disk and what is live.

Numbering never goes back, even across a crash: a message is published
as soon as it is stamped, before its batch is committed, so a crash can
lose seqs that subscribers (the webapp) have already seen and stored. The
recorder therefore reserves seqs durably ahead of use (``seq_reserved`` in
``meta``: a commit that finds less than half of ``reserve_seqs`` left
reserves ``reserve_seqs`` past the newest, so most commits write records
only; a stamp beyond the reservation waits for one to be committed), and a restarted
recorder numbers on after the reservation. A crash leaves a hole of at most
``reserve_seqs`` in the numbering (what a follower reports as a gap: the
last batch may have been lost), never two messages with one seq.

Retention is bounded by count and by age (:class:`Retention`); the oldest
records go first; the reservation (never below the newest ``seq``) stays
in ``meta``, so numbering never restarts even if everything was pruned. The ``runs`` table indexes each
job's first and last ``seq``, its start and end and its final state.
"""

from __future__ import annotations

import logging
import sqlite3
import threading
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Iterable

log = logging.getLogger(__name__)

__all__ = ["Recorder", "RecordedRun", "Retention", "RecordingError", "Page"]

_SCHEMA = """
CREATE TABLE IF NOT EXISTS meta (key TEXT PRIMARY KEY, value TEXT NOT NULL);
CREATE TABLE IF NOT EXISTS records (
    seq INTEGER PRIMARY KEY,
    topic TEXT NOT NULL,
    kind TEXT,
    job_id TEXT,
    gateway_time_s REAL NOT NULL,
    payload TEXT NOT NULL
);
CREATE INDEX IF NOT EXISTS records_by_job ON records (job_id, seq) WHERE job_id IS NOT NULL;
CREATE INDEX IF NOT EXISTS records_by_time ON records (gateway_time_s);
CREATE TABLE IF NOT EXISTS runs (
    job_id TEXT PRIMARY KEY,
    first_seq INTEGER NOT NULL,
    last_seq INTEGER NOT NULL,
    started_s REAL NOT NULL,
    ended_s REAL,
    state TEXT
);
"""
_TERMINAL = {"completed", "cancelled", "failed", "interrupted"}


def _kind(message: Any) -> str | None:
    """An event's ``kind``; None for state and job progress. (A plain
    ``getattr`` default costs a pydantic ``__getattr__`` miss per report.)"""
    fields = getattr(message, "__dict__", None)
    return fields.get("kind") if fields is not None else getattr(message, "kind", None)


class RecordingError(RuntimeError):
    """The recording cannot be opened or used (wrong device, unreadable file)."""


@dataclass(frozen=True)
class Retention:
    max_records: int = 5_000_000  # ~14 h of 100 Hz state (~2-3 GB)
    max_age_s: float = 14 * 24 * 3600.0
    prune_every_s: float = 30.0


@dataclass(frozen=True)
class RecordedRun:
    job_id: str
    first_seq: int
    last_seq: int
    started_s: float
    ended_s: float | None
    state: str | None


@dataclass(frozen=True)
class Page:
    """One answer of :meth:`Recorder.read`: payloads are the JSON as published."""

    payloads: list[str]
    first_seq: int  # oldest retained (0 = none)
    last_seq: int  # newest recorded
    more: bool  # the limit cut it


class Recorder:
    """Stamps, stores and reads back one device's messages. Thread-safe.

    :meth:`record` only stamps and queues (a short lock, no I/O), so the
    publishing path never waits on the disk; a background thread commits
    the queue every ``flush_interval_s``, sooner once ``flush_records`` are
    waiting, and at once after a message on a topic of
    :attr:`commit_at_once` (events)."""

    commit_at_once = frozenset({"event"})

    def __init__(
        self,
        path: str | Path,
        *,
        device_id: str,
        retention: Retention = Retention(),
        flush_interval_s: float = 0.5,
        flush_records: int = 200,
        reserve_seqs: int = 400,
        synchronous: str = "FULL",
        background_flush: bool = True,
    ) -> None:
        self.path = Path(path)
        self.device_id = device_id
        self.retention = retention
        self.flush_interval_s = flush_interval_s
        self.flush_records = flush_records
        if reserve_seqs < 1:
            raise ValueError(f"reserve_seqs must be at least 1, not {reserve_seqs}")
        self.reserve_seqs = reserve_seqs
        self._queue_lock = threading.Lock()  # guards _pending, _runs, _last_seq, _reserved: held for microseconds
        self._db_lock = threading.RLock()  # guards the connection
        self._pending: list[tuple[int, str, str | None, str | None, float, str]] = []
        self._runs: dict[str, list[Any]] = {}  # job_id -> [first, last, started, ended, state] since the last commit
        self._closed = False
        if synchronous.upper() not in ("OFF", "NORMAL", "FULL", "EXTRA"):
            raise ValueError(f"synchronous must be OFF, NORMAL, FULL or EXTRA, not {synchronous!r}")
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._db = sqlite3.connect(str(self.path), check_same_thread=False, isolation_level=None)
            self._db.execute("PRAGMA journal_mode=WAL")
            self._db.execute(f"PRAGMA synchronous={synchronous.upper()}")
            self._db.execute("PRAGMA busy_timeout=5000")
            with self._transaction():
                for statement in filter(str.strip, _SCHEMA.split(";")):
                    self._db.execute(statement)
                stored = self._meta("device_id")
                if stored is None:
                    self._set_meta("device_id", device_id)
                elif stored != device_id:
                    raise RecordingError(f"{self.path} records device {stored!r}, not {device_id!r}: use another --db")
            row = self._db.execute("SELECT MAX(seq) FROM records").fetchone()
            # numbering goes on after every seq a previous run may have handed out
            # (meta last_seq: what recordings before the reservation-only commits kept)
            self._last_seq = max(int(row[0] or 0), int(self._meta("last_seq") or 0),
                                 int(self._meta("seq_reserved") or 0))
            self._reserved = self._last_seq
            self._reserve_failed = False
            self._reserve()
        except sqlite3.Error as error:
            raise RecordingError(f"cannot open the recording {self.path}: {error}") from error
        self._last_prune = 0.0
        self._wake = threading.Event()
        self._stop = threading.Event()
        self._flusher: threading.Thread | None = None
        if background_flush:
            self._flusher = threading.Thread(target=self._flush_loop, name="rehap-recorder", daemon=True)
            self._flusher.start()

    # ------------------------------------------------------------------ writing

    @property
    def last_seq(self) -> int:
        return self._last_seq

    def record(self, message: Any) -> tuple[Any, bytes]:
        """Stamp ``message`` (an api model, or a :class:`~.api.live_state.LiveState`:
        anything with ``topic``, ``job_id``, ``gateway_time_s``, settable ``seq``
        and ``device_id`` and ``to_json_bytes()``) with the next seq and this device's
        id, in place (whoever else holds it sees the same seq), and queue it
        for the next transaction; returns it and its JSON, which is exactly
        what the server publishes and stores. A message already stamped
        (seq != 0) is refused: it would be recorded twice."""
        if message.seq:
            raise RecordingError(f"{message.topic} seq {message.seq} was already recorded")
        while True:
            with self._queue_lock:
                if self._closed:
                    raise RecordingError("the recorder is closed")
                if self._last_seq < self._reserved:
                    seq = self._last_seq + 1
                    stamped = message
                    stamped.seq = seq
                    stamped.device_id = self.device_id
                    data = stamped.to_json_bytes()  # = model_dump_json(), as bytes: encoded once
                    payload = data.decode()
                    self._last_seq = seq
                    self._pending.append(
                        (seq, stamped.topic, _kind(stamped), stamped.job_id, stamped.gateway_time_s, payload)
                    )
                    if stamped.job_id is not None:
                        self._note_run(stamped, seq)
                    urgent = len(self._pending) >= self.flush_records or stamped.topic in self.commit_at_once
                    break
            # the flusher fell behind by reserve_seqs (rare): no seq is handed out unreserved
            self._reserve_now()
        if urgent:
            self._wake.set()
        return stamped, data

    def _note_run(self, message: Any, seq: int) -> None:
        run = self._runs.setdefault(message.job_id, [seq, seq, message.gateway_time_s, None, None])
        run[1] = seq
        if message.topic == "job":
            run[4] = message.state
        elif _kind(message) == "job_transition":
            run[4] = message.current
        else:
            return
        if run[4] in _TERMINAL:
            run[3] = message.gateway_time_s

    def flush(self) -> None:
        """Commit whatever is queued now (readers call it; so does close)."""
        with self._db_lock:
            with self._queue_lock:
                batch, self._pending = self._pending, []
                runs, self._runs = self._runs, {}
                last_seq = self._last_seq
            if not batch and not runs:
                return
            try:
                with self._transaction():
                    self._db.executemany(
                        "INSERT INTO records (seq, topic, kind, job_id, gateway_time_s, payload)"
                        " VALUES (?, ?, ?, ?, ?, ?)",
                        batch,
                    )
                    for job_id, (first, last, started, ended, state) in runs.items():
                        self._db.execute(
                            "INSERT INTO runs (job_id, first_seq, last_seq, started_s, ended_s, state)"
                            " VALUES (?, ?, ?, ?, ?, ?) ON CONFLICT(job_id) DO UPDATE SET"
                            " last_seq = excluded.last_seq, ended_s = COALESCE(excluded.ended_s, runs.ended_s),"
                            " state = COALESCE(excluded.state, runs.state)",
                            (job_id, first, last, started, ended, state),
                        )
                    # the reservation already covers last_seq; renewed when half used
                    low = self._reserved - last_seq < max(1, self.reserve_seqs // 2)
                    reserved = self._reserve_in_transaction(last_seq) if low else None
            except BaseException:
                with self._queue_lock:  # nothing was written: put it back, in order, for the next try
                    self._pending[:0] = batch
                    for job_id, run in runs.items():
                        newer = self._runs.get(job_id)
                        if newer is None:
                            self._runs[job_id] = run
                        else:
                            newer[0], newer[2] = run[0], run[2]
                            newer[4] = newer[4] or run[4]
                            newer[3] = newer[3] or run[3]
                raise
            if reserved is not None:
                self._note_reserved(reserved)
            if time.monotonic() - self._last_prune >= self.retention.prune_every_s:
                self._prune_locked()

    def prune(self) -> int:
        """Apply the retention now; returns how many records went."""
        with self._db_lock:
            self.flush()
            return self._prune_locked()

    def _prune_locked(self) -> int:
        self._last_prune = time.monotonic()
        keep_after = self._last_seq - self.retention.max_records
        oldest_time = time.time() - self.retention.max_age_s
        with self._transaction():
            removed = self._db.execute(
                "DELETE FROM records WHERE seq <= ? OR gateway_time_s < ?", (keep_after, oldest_time)
            ).rowcount
            self._db.execute(
                "DELETE FROM runs WHERE last_seq < COALESCE((SELECT MIN(seq) FROM records), ?)", (self._last_seq + 1,)
            )
        return removed

    # ------------------------------------------------------------------ reading

    def read(
        self,
        after_seq: int = 0,
        *,
        until_seq: int | None = None,
        limit: int = 2000,
        topics: Iterable[str] | None = None,
        job_id: str | None = None,
    ) -> Page:
        """Records with after_seq < seq <= until_seq, oldest first, at most limit."""
        where = ["seq > ?"]
        params: list[Any] = [after_seq]
        if until_seq is not None:
            where.append("seq <= ?")
            params.append(until_seq)
        if topics is not None:
            topics = list(topics)
            where.append(f"topic IN ({', '.join('?' * len(topics))})")
            params.extend(topics)
        if job_id is not None:
            where.append("job_id = ?")
            params.append(job_id)
        with self._db_lock:
            self.flush()
            rows = self._db.execute(
                f"SELECT payload FROM records WHERE {' AND '.join(where)} ORDER BY seq LIMIT ?", (*params, limit + 1)
            ).fetchall()
            first = self._db.execute("SELECT MIN(seq) FROM records").fetchone()[0] or 0
            last = self._last_seq
        more = len(rows) > limit
        return Page(payloads=[r[0] for r in rows[:limit]], first_seq=int(first), last_seq=last, more=more)

    def runs(self, limit: int = 100) -> list[RecordedRun]:
        """The most recent runs first."""
        with self._db_lock:
            self.flush()
            rows = self._db.execute(
                "SELECT job_id, first_seq, last_seq, started_s, ended_s, state FROM runs"
                " ORDER BY first_seq DESC LIMIT ?",
                (limit,),
            ).fetchall()
        return [RecordedRun(*row) for row in rows]

    def count(self) -> int:
        with self._db_lock:
            self.flush()
            return int(self._db.execute("SELECT COUNT(*) FROM records").fetchone()[0])

    # ------------------------------------------------------------------ lifecycle

    def close(self) -> None:
        with self._queue_lock:
            if self._closed:
                return
            self._closed = True  # no more records
        self._stop.set()
        self._wake.set()
        if self._flusher is not None:
            self._flusher.join(timeout=5.0)
        with self._db_lock:
            try:
                self.flush()
                with self._transaction():  # every seq handed out is on disk: a clean restart numbers on without a hole
                    self._set_meta("seq_reserved", str(self._last_seq))
            finally:
                self._db.close()

    def __enter__(self) -> "Recorder":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def _flush_loop(self) -> None:
        while not self._stop.is_set():
            self._wake.wait(self.flush_interval_s)
            self._wake.clear()
            if self._stop.is_set():
                return
            try:
                self.flush()
            except sqlite3.Error:
                time.sleep(self.flush_interval_s)  # kept queued; retried at the next tick

    # ------------------------------------------------------------------ helpers

    def _reserve_in_transaction(self, last_seq: int) -> int:
        reserved = last_seq + self.reserve_seqs
        self._set_meta("seq_reserved", str(reserved))
        return reserved

    def _note_reserved(self, reserved: int) -> None:
        with self._queue_lock:
            self._reserved = max(self._reserved, reserved)

    def _reserve(self) -> None:
        """Commit a reservation past the newest seq handed out (db lock held or not needed)."""
        with self._queue_lock:
            last_seq = self._last_seq
        with self._transaction():
            reserved = self._reserve_in_transaction(last_seq)
        self._note_reserved(reserved)

    def _reserve_now(self) -> None:
        """A reservation now, on the publishing thread. If the disk refuses it
        the numbering goes on unreserved (the publishing path must not fail:
        it carries the device's supervision), said once in the log; only a
        crash while the disk fails can then repeat a seq."""
        with self._db_lock:
            try:
                self._reserve()
            except sqlite3.Error as error:
                if not self._reserve_failed:
                    log.error("cannot reserve sequence numbers in %s (%s): numbering goes on unreserved", self.path, error)
                self._reserve_failed = True
                with self._queue_lock:
                    self._reserved = max(self._reserved, self._last_seq + self.reserve_seqs)
            else:
                self._reserve_failed = False

    def _transaction(self) -> "_Transaction":
        return _Transaction(self._db)

    def _meta(self, key: str) -> str | None:
        row = self._db.execute("SELECT value FROM meta WHERE key = ?", (key,)).fetchone()
        return None if row is None else row[0]

    def _set_meta(self, key: str, value: str) -> None:
        self._db.execute(
            "INSERT INTO meta (key, value) VALUES (?, ?) ON CONFLICT(key) DO UPDATE SET value = excluded.value",
            (key, value),
        )


class _Transaction:
    """BEGIN IMMEDIATE ... COMMIT, or ROLLBACK on any error: all or nothing."""

    def __init__(self, db: sqlite3.Connection) -> None:
        self._db = db

    def __enter__(self) -> None:
        self._db.execute("BEGIN IMMEDIATE")

    def __exit__(self, exc_type: object, exc: object, tb: object) -> None:
        if exc_type is None:
            self._db.execute("COMMIT")
        else:
            self._db.execute("ROLLBACK")
