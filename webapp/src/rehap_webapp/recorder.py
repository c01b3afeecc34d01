"""Stores every run from the gateway's Zenoh stream, with no gap.

Per device, one ``GatewayClient.follow()`` feed: gap-free and in ``seq``
order, holes in the live stream (and a stream gone silent) refilled from
the gateway's ``history``. It is the webapp's only subscription to the
device: each live record, parsed once (``records.py``), also goes to the
device hub (``tap``). Records whose ``job_id`` is one of our runs go to
``run_records`` with their payload as the gateway published it, in one
transaction every ~100 ms, together with the run's progress and final
state; nothing else is kept.

After a restart (even a SIGKILL) the runs that were not finished are
loaded, and each device's feed starts after the last record stored for
them, so the part the webapp missed is backfilled from the gateway's
recording before going live. Records already stored (``seq`` ≤ the run's
last) are skipped. What the gateway can no longer give (pruned by its
retention) is stored on the run as a gap, never silently skipped.
"""

from __future__ import annotations

import json
import logging
import threading
import time
from dataclasses import dataclass, field
from functools import lru_cache
from typing import Any, Callable

from sqlalchemy import and_, bindparam, func, or_, select, update

from rehap_gateway.api.client import GatewayClient
from rehap_gateway.api.models import TERMINAL_JOB_STATES, HistoryQuery, JobProgress

from .db.engine import Database
from .db.models import Run, RunRecord
from .records import GatewayRecord, from_history, parse_live

__all__ = ["RunRecorder"]

log = logging.getLogger(__name__)
BATCH_S = 0.1
HISTORY_TRIES = 3  # asking for a job's first record, before following from the start of the recording


@dataclass
class _Job:
    device_id: str
    run_id: int
    last_seq: int = 0  # 0: none of the run's records stored yet
    created_s: float | None = None  # the run's (with its id, what names it to the reports)


@dataclass
class _Starting:
    """A device whose start command is under way: the job id is the gateway's,
    known only from its reply, so the device's records of unknown jobs wait."""

    count: int = 0
    held: list[Any] = field(default_factory=list)


_NO_LINK = {"reference_deg": None, "position_deg": None, "velocity_deg_s": None}
# Core statements on the transaction's connection, one executemany each: through the ORM session
# every batch paid its bulk-insert path and, per run, an ORM update (~1 ms each)
_RECORDS, _RUNS = RunRecord.__table__, Run.__table__
_INSERT_RECORDS = _RECORDS.insert()


_FINAL = or_(*(_RUNS.c.state == s for s in sorted(TERMINAL_JOB_STATES)))  # plain binds: no IN list to expand per batch
_NOT_FINAL = and_(*(_RUNS.c.state != s for s in sorted(TERMINAL_JOB_STATES)))
#: a run already in a final state keeps it: only a later reason is taken
_SET_FINAL_REASON = update(_RUNS).where(_RUNS.c.id == bindparam("run_key"), _FINAL).values(reason=bindparam("new_reason"))


@lru_cache(maxsize=None)
def _update_unfinished_runs(columns: tuple[str, ...]) -> Any:
    """UPDATE runs SET these columns WHERE id = :run_key and it is not final, for an executemany."""
    return (update(_RUNS).where(_RUNS.c.id == bindparam("run_key"), _NOT_FINAL)
            .values({c: bindparam(f"new_{c}") for c in columns}))


def _row(run_id: int, record: GatewayRecord) -> dict[str, Any]:
    """Every column, for every topic (one executemany takes its columns from the first row)."""
    data = record.data
    state = data["topic"] == "state"
    femur, tibia = (data["femur"], data["tibia"]) if state else (_NO_LINK, _NO_LINK)
    return {
        "run_id": run_id, "seq": data["seq"], "topic": data["topic"], "kind": data.get("kind"),
        "gateway_time_s": data["gateway_time_s"], "device_time_us": data.get("device_time_us"),
        "device_state": data["state"] if state else None,
        "femur_reference_deg": femur["reference_deg"], "femur_position_deg": femur["position_deg"],
        "femur_velocity_deg_s": femur["velocity_deg_s"],
        "tibia_reference_deg": tibia["reference_deg"], "tibia_position_deg": tibia["position_deg"],
        "tibia_velocity_deg_s": tibia["velocity_deg_s"],
        "payload": record.payload,
    }


class _Inbox:
    """What the feeds hand the writer: appended without waking it (it drains every ``BATCH_S``)."""

    def __init__(self) -> None:
        self._lock = threading.Lock()
        self._items: list[Any] = []

    def put(self, item: Any) -> None:
        with self._lock:
            self._items.append(item)

    def take(self, busy: threading.Event) -> list[Any]:
        """Everything queued; ``busy`` is set in the same step, so :meth:`RunRecorder.idle` never sees neither."""
        with self._lock:
            items, self._items = self._items, []
            if items:
                busy.set()
            return items

    def empty(self) -> bool:
        with self._lock:
            return not self._items


class RunRecorder:
    def __init__(self, db: Database, tap: Callable[[str], Callable[[GatewayRecord], None]] | None = None) -> None:
        self.db = db
        # Its own connection: a webapp busy answering requests (every pool
        # connection taken) must not stop it storing the runs.
        self._writes = db.dedicated()
        #: tap(device_id): where that device's live records go as well (the device hub), or None
        self.tap = tap
        self._jobs: dict[tuple[str, str], _Job] = {}  # (device_id, job_id)
        self._starting: dict[str, _Starting] = {}
        self._lock = threading.Lock()
        self._inbox = _Inbox()
        self._stop = threading.Event()
        self._busy = threading.Event()
        self._thread = threading.Thread(target=self._writer, name="rehap-web-recorder", daemon=True)
        self.written = 0
        self._last_batch: list[Any] = []
        #: per device, the latest job seen live that no run of ours is for (flagged in /api/devices)
        self.unknown_jobs: dict[str, str] = {}
        #: on_stored(run_id, created_s, rows, first): each run's records once committed, in seq order, and
        #: whether they are the first of the run stored (the reports' tallies)
        self.on_stored: Callable[[int, float | None, list[dict[str, Any]], bool], None] | None = None
        self.reconcile_min_age_s = 30.0  # younger runs are left to their start command

    def start(self) -> None:
        """Loads the runs that were not finished, then starts writing."""
        with self.db.sessions() as session:
            unfinished = session.execute(
                select(Run.id, Run.job_id, Run.device_id, func.max(RunRecord.seq), Run.created_s)
                .outerjoin(RunRecord, RunRecord.run_id == Run.id)
                .where(Run.state.not_in(TERMINAL_JOB_STATES)).group_by(Run.id)
            ).all()
        with self._lock:
            for run_id, job_id, device_id, last_seq, created_s in unfinished:
                self._jobs[(device_id, job_id)] = _Job(device_id, run_id, last_seq or 0, created_s)
        self._thread.start()

    def close(self) -> None:
        self._stop.set()
        if self._thread.is_alive():
            self._thread.join(timeout=10)
        if self._writes is not self.db:
            self._writes.close()

    # ------------------------------------------------------------------ runs

    def expect(self, device_id: str) -> None:
        """Before a start command: hold the device's records of jobs not yet known."""
        with self._lock:
            self._starting.setdefault(device_id, _Starting()).count += 1

    def bind(self, device_id: str, job_id: str, run_id: int, created_s: float | None = None) -> None:
        """The run row is committed: the job's records (those held too) are written."""
        with self._lock:
            self._jobs[(device_id, job_id)] = _Job(device_id, run_id, created_s=created_s)
            held = self._done_starting(device_id)
        self._inbox.put(held)

    def unbind(self, device_id: str, job_id: str) -> None:
        """The run of ``job_id`` was removed (its start was refused)."""
        with self._lock:
            self._jobs.pop((device_id, job_id), None)

    def forget(self, device_id: str) -> None:
        """The start was refused (or failed)."""
        with self._lock:
            self._done_starting(device_id)

    def _done_starting(self, device_id: str) -> list[Any]:
        starting = self._starting.get(device_id)
        if starting is None:
            return []
        starting.count -= 1
        held = starting.held
        if starting.count <= 0:
            del self._starting[device_id]
        else:
            starting.held = list(held)
        return held

    def idle(self, timeout_s: float = 5.0) -> bool:
        """True once every record received so far is written (tests, shutdown)."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            if self._inbox.empty() and not self._busy.is_set():
                return True
            time.sleep(0.01)
        return False

    # ------------------------------------------------------------------ feeds

    def reconcile_soon(self, client: GatewayClient) -> None:
        """:meth:`reconcile` on a thread of its own (the hub's worker must not wait for the gateway)."""

        def run() -> None:
            try:
                self.reconcile(client)
            except Exception:
                log.exception("reconciling the runs of %s failed", client.device_id)

        threading.Thread(target=run, name=f"rehap-web-reconcile-{client.device_id}", daemon=True).start()

    def attach(self, client: GatewayClient) -> None:
        """Follows a device: from after the last stored record of its unfinished runs, else live."""
        with self._lock:
            mine = [(key[1], job) for key, job in self._jobs.items() if job.device_id == client.device_id]
        starts = []
        for job_id, job in mine:
            if job.last_seq:
                starts.append(job.last_seq)
                continue
            # killed before its first record was stored: from the job's first record
            reply = client.history(HistoryQuery(job_id=job_id, limit=1))
            for _ in range(HISTORY_TRIES - 1):
                if not reply.error:
                    break
                time.sleep(0.5)
                reply = client.history(HistoryQuery(job_id=job_id, limit=1))
            if reply.error:  # never live only: from the start of the recording (what it cannot give is a gap)
                log.warning("history of %s %s: %s; following from the start of its recording",
                            client.device_id, job_id, reply.error)
                starts.append(0)
            elif reply.records:
                starts.append(reply.records[0].seq - 1)
        after = min(starts) if starts else None
        log.info("recording %s from %s", client.device_id, "live" if after is None else f"seq {after}")
        client.follow(self._received, after_seq=after,
                      on_gap=lambda first, last: self._inbox.put(("gap", client.device_id, first, last)),
                      parse=parse_live, from_history=from_history,
                      tap=self.tap(client.device_id) if self.tap is not None else None)

    def _received(self, record: GatewayRecord, live: bool) -> None:
        job_id = record.job_id
        if live and job_id:
            with self._lock:
                known = (record.device_id, job_id) in self._jobs or record.device_id in self._starting
                flagged = self.unknown_jobs.get(record.device_id) == job_id
                if not known and not flagged:
                    self.unknown_jobs[record.device_id] = job_id
            if not known and not flagged:
                log.warning("device %s runs job %s, which no run of this webapp is for (started elsewhere, "
                            "or a start whose answer was lost)", record.device_id, job_id)
        self._inbox.put(record)

    # ------------------------------------------------------------------ reconciling

    def reconcile(self, client: GatewayClient, *, min_age_s: float | None = None) -> list[int]:
        """The device is (again) present: its runs not finished whose job its gateway no longer
        runs, and whose end its recording does not have, are marked ``interrupted`` (nothing is
        ever restarted). Runs still ``starting`` and younger than ``min_age_s`` are left to their
        start command; a run past ``starting`` had its answer, so it is judged at once (a gateway
        back within ``min_age_s`` of a start must not leave its run "running" for good). The ids marked."""
        device_id = client.device_id
        min_age_s = self.reconcile_min_age_s if min_age_s is None else min_age_s
        with self.db.sessions() as session:
            runs = session.execute(select(Run.id, Run.job_id, func.max(RunRecord.seq))
                                   .outerjoin(RunRecord, RunRecord.run_id == Run.id)
                                   .where(Run.device_id == device_id, Run.state.not_in(TERMINAL_JOB_STATES),
                                          or_(Run.state != "starting", Run.created_s < time.time() - min_age_s))
                                   .group_by(Run.id)).all()
        if not runs:
            return []
        status = client.job_status(timeout_s=5.0)
        if not status.accepted:  # an older gateway, or no answer: never guess
            log.warning("cannot reconcile the runs of %s: %s", device_id, status.reason)
            return []
        marked = []
        for run_id, job_id, last_seq in runs:
            if job_id == status.job_id:
                continue  # it still runs it
            known = (client.job_status(job_id, timeout_s=5.0).detail or {}).get("job")
            if known and known.get("state") in TERMINAL_JOB_STATES:
                continue  # it ended while we did not look: the feed brings its end
            if self._recorded_end(client, job_id, last_seq or 0):
                continue
            reason = (f"interrupted: the gateway of {device_id} no longer runs job {job_id} (it was restarted, "
                      "or lost the job); nothing was restarted")
            with self.db.transaction() as session:
                done = session.execute(update(Run).where(Run.id == run_id, Run.state.not_in(TERMINAL_JOB_STATES))
                                       .values(state="interrupted", reason=reason, ended_s=time.time())).rowcount
            if done:
                log.warning("run %s: %s", run_id, reason)
                marked.append(run_id)
        return marked

    @staticmethod
    def _recorded_end(client: GatewayClient, job_id: str, after_seq: int) -> bool:
        """Does the gateway's recording have the job's final progress (after ``after_seq``)?"""
        last = None
        try:
            for record in client.iter_history(after_seq, job_id=job_id, topics=["job"]):
                last = record
        except RuntimeError:
            return False
        return isinstance(last, JobProgress) and last.state in TERMINAL_JOB_STATES

    # ------------------------------------------------------------------ writer

    def _writer(self) -> None:
        """Every ``BATCH_S``, what arrived in one transaction; after close(), a last one."""
        retry: list[Any] = []
        stopping = False
        while not stopping:
            stopping = self._stop.wait(BATCH_S)
            batch = retry + self._inbox.take(self._busy)
            if not batch:
                continue
            self._busy.set()
            try:
                self._write(self._flatten(batch))
                retry = []
            except Exception:
                log.exception("writing run records failed; the batch is retried")
                retry = list(self._last_batch)
                self._stop.wait(0.5)
            finally:
                self._busy.clear()

    @staticmethod
    def _flatten(batch: list[Any]) -> list[Any]:
        items: list[Any] = []
        for item in batch:
            if isinstance(item, list):
                items.extend(item)
            else:
                items.append(item)
        return items

    def _write(self, batch: list[Any]) -> None:
        """One transaction; the in-memory cursors move only once it committed."""
        self._last_batch = batch  # what a failed transaction must retry
        rows: list[dict[str, Any]] = []
        changes: dict[int, dict[str, Any]] = {}  # run id -> its columns to set
        gaps: list[tuple[str, int, int]] = []
        last_seq: dict[tuple[str, str], int] = {}
        seen: set[tuple[tuple[str, str], int]] = set()
        runs: dict[int, tuple[float | None, bool]] = {}  # run id -> created_s, and whether none was stored before
        with self._lock:
            for item in sorted(batch, key=lambda i: (0, 0) if isinstance(i, tuple) else (1, i.seq)):
                if isinstance(item, tuple):
                    gaps.append(item[1:])
                    continue
                key = (item.device_id, item.job_id)  # a gateway's job ids are its own: unique per device
                job = self._jobs.get(key) if item.job_id else None
                if job is None:
                    starting = self._starting.get(item.device_id)
                    if starting is not None and item.job_id and len(starting.held) < 100_000:
                        starting.held.append(item)
                    continue
                if item.seq <= last_seq.get(key, job.last_seq) or (key, item.seq) in seen:
                    continue
                seen.add((key, item.seq))
                runs.setdefault(job.run_id, (job.created_s, key not in last_seq and job.last_seq == 0))
                last_seq[key] = item.seq
                rows.append(_row(job.run_id, item))
                data = item.data
                if data["topic"] == "job":
                    change = changes.setdefault(job.run_id, {})
                    change.update(progress=data["progress"], state=data["state"])
                    if data["state"] in TERMINAL_JOB_STATES and data.get("reason"):
                        change["reason"] = data["reason"]
                elif data.get("kind") == "job_transition":  # the reason of the latest transition
                    change = changes.setdefault(job.run_id, {})
                    change.update(state=data["current"], reason=data.get("reason"))
                else:
                    continue
                if change.get("state") in TERMINAL_JOB_STATES:
                    change.setdefault("ended_s", data["gateway_time_s"])
                if change.get("state") == "completed":
                    change["progress"] = 1.0  # whichever of the final transition and progress comes first
            gap_runs = [(job.run_id, first, last) for device_id, first, last in gaps
                        for job in self._jobs.values() if job.device_id == device_id]
        if rows or gap_runs:
            with self._writes.transaction() as session:
                connection = session.connection()
                if rows:
                    connection.execute(_INSERT_RECORDS, rows)
                by_columns: dict[tuple[str, ...], list[dict[str, Any]]] = {}
                for run_id, change in changes.items():
                    by_columns.setdefault(tuple(sorted(change)), []).append(
                        {"run_key": run_id, **{f"new_{c}": v for c, v in change.items()}})
                reasons = [{"run_key": run_id, "new_reason": change["reason"]}
                           for run_id, change in changes.items() if "reason" in change]
                if reasons:  # before the final state is set below: only runs that were final already
                    connection.execute(_SET_FINAL_REASON, reasons)
                for columns, params in by_columns.items():
                    connection.execute(_update_unfinished_runs(columns), params)
                for run_id, first, last in gap_runs:
                    run = session.get(Run, run_id)
                    if run is not None and run.state not in TERMINAL_JOB_STATES:
                        run.gaps = [*run.gaps, [first, last]]
        with self._lock:
            for key, seq in last_seq.items():
                if key in self._jobs:
                    self._jobs[key].last_seq = seq
        self.written += len(rows)
        if self.on_stored is not None and rows:
            by_run: dict[int, list[dict[str, Any]]] = {}
            for row in rows:  # in seq order, as sorted above
                by_run.setdefault(row["run_id"], []).append(row)
            for run_id, stored in by_run.items():
                created_s, first = runs[run_id]
                try:
                    self.on_stored(run_id, created_s, stored, first)
                except Exception:  # committed: not the batch's failure (its retry would only repeat the gaps)
                    log.exception("after storing run %s's records: on_stored failed", run_id)
        if gap_runs:
            log.warning("the gateway could no longer give records %s", json.dumps(gap_runs))
